"""Maneuver labels from the ground truth, for the breakdown tables of ``evaluate``.

Each target agent of a sample gets one of :data:`MANEUVERS`, computed from its
observed past and its ground-truth future only (never from a prediction), in
this order of precedence:

1. ``stationary``: slow at t0 and still slow at the end of the future, and the
   whole future stays within :data:`STATIONARY_RADIUS_M` of the t0 position.
2. ``starting``: slow at t0 (below :data:`SLOW_MPS`), then covers at least
   :data:`MOVE_M` over the future.
3. ``stopping``: moving at t0 (at least :data:`MOVING_MPS`) and slow over the
   last :data:`END_WINDOW_S` of the future.
4. ``left`` / ``right``: the heading turns by more than :data:`TURN_RAD` (CCW is
   left) between the t0 heading (last :data:`HEADING_WINDOW_S` of the past) and
   the heading at the end of the future (its last :data:`HEADING_WINDOW_S`).
5. ``straight``: everything else that moves.
6. ``unknown``: too little valid data to say (fewer than two past frames at t0,
   or no valid future frame).

Headings and speeds come from displacements over short windows, which is robust
to the 10 Hz jitter of tracked (real) positions.
"""

from __future__ import annotations

import numpy as np

from sim.conventions import DT_S

MANEUVERS: tuple[str, ...] = (
    "straight",
    "left",
    "right",
    "stationary",
    "starting",
    "stopping",
    "unknown",
)
"""Maneuver names, in table order."""

SLOW_MPS = 1.0
"""Below this speed (m/s) an agent counts as slow (at rest or creeping)."""
MOVING_MPS = 2.0
"""From this speed (m/s) an agent counts as moving."""
MOVE_M = 3.0
"""A starting agent covers at least this distance (m) over the future."""
STATIONARY_RADIUS_M = 1.0
"""A stationary agent's future stays within this distance (m) of its t0 position."""
TURN_RAD = np.deg2rad(30.0)
"""A heading change above this (rad) is a turn."""
HEADING_WINDOW_S = 0.5
"""Window (s) over which headings and speeds are measured."""
END_WINDOW_S = 1.0
"""Window (s) at the end of the future over which a stopping agent is slow."""


def _last_valid(valid: np.ndarray) -> np.ndarray:
    """``(N, T)`` bool -> ``(N,)`` index of the last True (-1 if none)."""
    t = np.arange(valid.shape[1])
    return np.where(valid, t, -1).max(axis=1)


def classify(
    past_xy_m: np.ndarray,
    past_valid: np.ndarray,
    future_xy_m: np.ndarray,
    future_valid: np.ndarray,
    dt_s: float = DT_S,
) -> np.ndarray:
    """One maneuver per agent.

    Args:
        past_xy_m: ``(N, tau, 2)`` observed positions, any fixed frame (t0 last).
        past_valid: ``(N, tau)`` bool.
        future_xy_m: ``(N, delta, 2)`` ground-truth positions, same frame.
        future_valid: ``(N, delta)`` bool.
        dt_s: frame step.

    Returns:
        ``(N,)`` array of maneuver names (``dtype=object``), from :data:`MANEUVERS`.
    """
    past = np.asarray(past_xy_m, np.float64)
    fut = np.asarray(future_xy_m, np.float64)
    pv = np.asarray(past_valid, bool)
    fv = np.asarray(future_valid, bool)
    n, tau = pv.shape
    out = np.full(n, "unknown", dtype=object)
    if n == 0:
        return out
    w = max(1, int(round(HEADING_WINDOW_S / dt_s)))
    # t0 velocity over the last valid past window ending at t0
    ok0 = pv[:, -1]
    back = np.zeros(n, np.int64)
    for k in range(1, min(w, tau - 1) + 1):  # furthest valid frame within the window
        back = np.where(pv[:, -1 - k] & (back == k - 1), k, back)
    ok0 &= back >= 1
    rows = np.arange(n)
    v0 = (past[:, -1] - past[rows, tau - 1 - back]) / np.maximum(back, 1)[:, None] / dt_s
    speed0 = np.linalg.norm(v0, axis=1)
    last = _last_valid(fv)
    ok = ok0 & (last >= 0)
    # end-of-future velocity over the last window (from t0 where the future is short)
    e = np.clip(last, 0, None)
    s = np.maximum(e - w, -1)
    start_xy = np.where((s >= 0)[:, None], fut[rows, np.clip(s, 0, None)], past[:, -1])
    steps = np.where(s >= 0, e - s, e + 1)
    end_xy = fut[rows, e]
    v_end = (end_xy - start_xy) / np.maximum(steps, 1)[:, None] / dt_s
    speed_end = np.linalg.norm(v_end, axis=1)
    # slowest over the last END_WINDOW_S (a stop held at the end)
    we = max(1, int(round(END_WINDOW_S / dt_s)))
    disp = np.linalg.norm(fut - past[:, -1][:, None], axis=-1)  # (N, delta)
    max_disp = np.where(fv, disp, 0.0).max(axis=1)
    travel = np.linalg.norm(end_xy - past[:, -1], axis=1)
    a = np.clip(e - we, 0, None)
    tail = np.linalg.norm(end_xy - fut[rows, a], axis=1) / np.maximum(e - a, 1) / dt_s
    slow_end = np.minimum(speed_end, np.where(e > a, tail, speed_end)) < SLOW_MPS
    h0 = np.arctan2(v0[:, 1], v0[:, 0])
    h1 = np.arctan2(v_end[:, 1], v_end[:, 0])
    turn = (h1 - h0 + np.pi) % (2 * np.pi) - np.pi
    slow0 = speed0 < SLOW_MPS
    stationary = slow0 & slow_end & (max_disp <= STATIONARY_RADIUS_M)
    starting = slow0 & ~stationary & (travel >= MOVE_M)
    stopping = (speed0 >= MOVING_MPS) & slow_end
    moving = ~(stationary | starting | stopping)
    label = np.where(turn > TURN_RAD, "left", np.where(turn < -TURN_RAD, "right", "straight"))
    out[ok & moving] = label[ok & moving]
    out[ok & stopping] = "stopping"
    out[ok & starting] = "starting"
    out[ok & stationary] = "stationary"
    # slow at t0 yet neither stationary nor starting (creeping a little): by its heading
    creep = ok & slow0 & ~stationary & ~starting
    out[creep] = np.where(speed_end[creep] >= SLOW_MPS, label[creep], "stationary")
    return out
