"""Planners: policies from the env's ``Dict`` observation to an acceleration (a registry).

Every planner is a gymnasium-style policy: ``reset()`` at the start of an episode
and ``act(obs) -> action`` (``Box(1,)`` acceleration, m/s^2), reading only the
observation (ego frame), so the same planner runs on SUMO and on highway-env.

* ``idm`` (:class:`IdmPlanner`): prediction-blind Intelligent Driver Model along
  the route. Its leader is the nearest agent whose centre lies within
  :data:`LANE_HALF_WIDTH_M` of the path ahead and that moves along it; a red (or
  yellow) signal ahead is a standing leader at the stop line. It does not look at
  crossing traffic, so it does not yield.
* ``prediction`` (:class:`PredictionAwarePlanner`): scores jerk-limited speed
  profiles (targets ``-4 .. +2 m/s^2``) over 2.5 s against every weighted sample
  the predictor returns: a profile's risk is the probability, under the sample
  weights, that some agent comes within the safety margin of the ego; it takes
  the fastest profile with risk <= ``max_risk``, capped by the ACC model (IDM with
  the constant-acceleration heuristic: it follows its leader and stops at red
  lights without IDM's over-reaction to cut-ins) and by a curve speed that keeps
  lateral acceleration and yaw rate comfortable; emergency braking only for
  conflicts within a second; it creeps out of standoffs. The full algorithm is in
  the class docstring and ``docs/planners.md``.
* ``policy`` (:class:`ModelPolicy`): a trained model with ``predict(obs,
  deterministic=True)`` (stable-baselines3), e.g. PPO trained on the env.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, fields, replace

import numpy as np

from envs import fastgeom
from envs.geometry import box_distance2, clip_number
from envs.observations import AGENT_FEATURES, EGO_FEATURES
from sim.conventions import DT_S

_E = {k: i for i, k in enumerate(EGO_FEATURES)}
_A = {k: i for i, k in enumerate(AGENT_FEATURES)}
LANE_HALF_WIDTH_M = 1.8
"""An agent this close to the path ahead (laterally) is in the ego's lane (m)."""
SAME_DIRECTION_COS = math.cos(math.radians(45.0))
"""Agents heading within 45 deg of the path's direction count as leaders."""
STANDING_SPEED_MPS = 0.3
"""Below this the prediction-aware planner counts the ego as standing (m/s)."""


# ---------------------------------------------------------------------- path helpers
def path_arclength(path: np.ndarray) -> np.ndarray:
    """``(M, 2)`` polyline -> ``(M,)`` arc length from its first point."""
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])


def along_path(path: np.ndarray, s: np.ndarray, s_m: np.ndarray) -> np.ndarray:
    """Points at arc lengths ``s_m`` (``(...)`` -> ``(..., 2)``), straight past the end."""
    i = np.clip(np.searchsorted(s, s_m, side="right") - 1, 0, len(s) - 2)
    seg = np.maximum(s[i + 1] - s[i], 1e-9)
    t = (s_m - s[i]) / seg
    return path[i] + t[..., None] * (path[i + 1] - path[i])


def project_on_path(
    path: np.ndarray, s: np.ndarray, xy: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Project ``(A, 2)`` points: arc length ``(A,)``, lateral distance ``(A,)`` and the
    path's unit tangent there ``(A, 2)``."""
    a, d = path[:-1], np.diff(path, axis=0)  # (S, 2)
    ll = np.maximum(np.einsum("sk,sk->s", d, d), 1e-12)
    rel = xy[:, None, :] - a[None]  # (A, S, 2)
    t = np.clip(np.einsum("ask,sk->as", rel, d) / ll, 0.0, 1.0)
    foot = a[None] + t[..., None] * d[None]
    dist = np.linalg.norm(xy[:, None, :] - foot, axis=-1)  # (A, S)
    k = np.argmin(dist, axis=1)
    rows = np.arange(len(xy))
    tan = d[k] / np.sqrt(ll[k])[:, None]
    return s[k] + t[rows, k] * np.sqrt(ll[k]), dist[rows, k], tan


# ---------------------------------------------------------------------- IDM
@dataclass(frozen=True)
class IdmParams:
    """Intelligent Driver Model parameters.

    Attributes:
        accel_mps2: maximum acceleration a.
        comfort_decel_mps2: comfortable deceleration b.
        headway_s: desired time headway T.
        min_gap_m: jam distance s0 (bumper to bumper).
        delta: acceleration exponent.
        max_decel_mps2: the output is clipped to ``-max_decel_mps2``.
        speed_limit_factor: desired speed = factor x lane limit.
    """

    accel_mps2: float = 2.0
    comfort_decel_mps2: float = 3.0
    headway_s: float = 1.2
    min_gap_m: float = 2.5
    delta: float = 4.0
    max_decel_mps2: float = 8.0
    speed_limit_factor: float = 1.0


def with_overrides(params, overrides: dict, where: str):
    """``params`` (a frozen parameter dataclass) with the fields in ``overrides`` replaced.

    JSON lists become tuples where the field is a tuple. ``where`` names the planner in
    the error.

    Raises:
        ValueError: a key is not a field of ``params`` (the message lists the fields).
    """
    known = {f.name: f for f in fields(params)}
    unknown = sorted(set(overrides) - set(known))
    if unknown:
        raise ValueError(f"unknown parameter(s) {unknown} of {where}; known: {sorted(known)}")
    conv = {
        k: tuple(v) if isinstance(getattr(params, k), tuple) and isinstance(v, list) else v
        for k, v in overrides.items()
    }
    return replace(params, **conv)


def idm_accel(v: float, v0: float, gap_m: float | None, v_lead: float, p: IdmParams) -> float:
    """IDM acceleration for speed ``v``, desired speed ``v0``, a leader ``gap_m`` ahead
    (bumper to bumper; None = free road) driving at ``v_lead``."""
    free = 1.0 - (v / max(v0, 0.1)) ** p.delta
    if gap_m is None:
        return float(clip_number(p.accel_mps2 * free, -p.max_decel_mps2, p.accel_mps2))
    s_star = p.min_gap_m + max(
        0.0,
        v * p.headway_s + v * (v - v_lead) / (2 * math.sqrt(p.accel_mps2 * p.comfort_decel_mps2)),
    )
    a = p.accel_mps2 * (free - (s_star / max(gap_m, 0.1)) ** 2)
    return float(clip_number(a, -p.max_decel_mps2, p.accel_mps2))


def leader(obs: dict) -> tuple[float | None, float]:
    """The nearest in-lane agent ahead along the path: (gap m bumper to bumper, speed
    along the path m/s); (None, 0) for a free road. A red/yellow signal is a standing
    leader at its stop line."""
    ego, ag = obs["ego"], obs["agents"]
    gap, v_lead = None, 0.0
    # = the in-lane search of leader_reference, compiled
    j, g, tan = fastgeom.in_lane_leader(
        obs["path"], ag, ego[_E["length_m"]], LANE_HALF_WIDTH_M, SAME_DIRECTION_COS
    )
    if j >= 0:
        gap = g
        vel = ag[j, [_A["vx_mps"], _A["vy_mps"]]]
        v_lead = float(max(np.dot(vel, tan), 0.0))
    if ego[_E["signal_state"]] > 0.25:
        g = float(ego[_E["signal_dist_m"]]) - 0.5 * float(ego[_E["length_m"]])
        if g > -1.0 and (gap is None or g < gap):
            gap, v_lead = max(g, 0.1), 0.0
    return gap, v_lead


def leader_reference(obs: dict) -> tuple[float | None, float]:
    """NumPy reference of :func:`leader` (same result; the tests compare them)."""
    ego, ag, path = obs["ego"], obs["agents"], obs["path"].astype(np.float64)
    s = path_arclength(path)
    gap, v_lead = None, 0.0
    rows = np.flatnonzero(ag[:, _A["present"]] > 0.5)
    if rows.size:
        xy = ag[rows][:, [_A["x_m"], _A["y_m"]]].astype(np.float64)
        sa, lat, tan = project_on_path(path, s, xy)
        head = ag[rows][:, [_A["cos_h"], _A["sin_h"]]].astype(np.float64)
        along = np.einsum("ak,ak->a", head, tan)
        ok = (sa > 0.0) & (lat < LANE_HALF_WIDTH_M) & (along > SAME_DIRECTION_COS) & (sa < s[-1])
        if ok.any():
            j = np.flatnonzero(ok)[np.argmin(sa[ok])]
            half = 0.5 * (ego[_E["length_m"]] + ag[rows[j], _A["length_m"]])
            gap = float(sa[j] - half)
            vel = ag[rows[j], [_A["vx_mps"], _A["vy_mps"]]]
            v_lead = float(max(np.dot(vel, tan[j]), 0.0))
    if ego[_E["signal_state"]] > 0.25:
        g = float(ego[_E["signal_dist_m"]]) - 0.5 * float(ego[_E["length_m"]])
        if g > -1.0 and (gap is None or g < gap):
            gap, v_lead = max(g, 0.1), 0.0
    return gap, v_lead


class Planner:
    """Base class: ``reset()`` then ``act(obs) -> np.ndarray`` of shape (1,)."""

    name = ""
    needs_predictions = False

    def reset(self) -> None:
        pass

    def act(self, obs: dict) -> np.ndarray:
        raise NotImplementedError

    def __call__(self, obs: dict) -> np.ndarray:
        return self.act(obs)

    @classmethod
    def settings(cls, **kwargs) -> dict:
        """Every setting a planner built with ``kwargs`` drives with, defaults resolved
        (recorded in the suite's results so a run says what it ran)."""
        return dict(kwargs)


class IdmPlanner(Planner):
    """Prediction-blind IDM follower along the route (see the module docstring)."""

    name = "idm"

    def __init__(self, params: IdmParams | None = None, **overrides) -> None:
        """``overrides``: :class:`IdmParams` fields by name (e.g. from
        ``closed-loop --planner-config '{"idm": {"headway_s": 1.5}}'``)."""
        self.params = with_overrides(params or IdmParams(), overrides, "planner 'idm'")

    @classmethod
    def settings(cls, **kwargs) -> dict:
        return asdict(cls(**kwargs).params)

    def accel(self, obs: dict) -> float:
        ego = obs["ego"]
        v = float(ego[_E["speed_mps"]])
        v0 = self.params.speed_limit_factor * float(ego[_E["speed_limit_mps"]])
        gap, v_lead = leader(obs)
        return idm_accel(v, v0, gap, v_lead, self.params)

    def act(self, obs: dict) -> np.ndarray:
        return np.array([self.accel(obs)], np.float32)


# ---------------------------------------------------------------------- prediction-aware
@dataclass(frozen=True)
class PredictionPlannerParams:
    """Parameters of :class:`PredictionAwarePlanner`.

    Attributes:
        accels_mps2: comfortable target accelerations of the candidate profiles.
        emergency_accels_mps2: harder braking, tried only when no comfortable
            profile is safe; reached without the jerk limit.
        horizon_steps: 10 Hz steps scored (<= the prediction horizon).
        body: the body model of the risk test: ``"boxes"``, each body its ``L x W``
            rectangle and the margin a true distance between them (:func:`box_hits`,
            :func:`envs.geometry.box_distance2`), or ``"discs"``, three discs along
            each body (:func:`disc_hits`; they overstate a car's width by about 0.3 m
            a side and its length by about 0.4 m an end).
        safety_margin_m: extra clearance between the ego's and an agent's bodies.
        max_risk: highest acceptable collision probability of a profile.
        ignore_behind_m: agents this far behind the ego's centre that drive the
            same way (followers) are not scored.
        agent_turn_radius_m: a vehicle's body turns along its predicted path by at
            most the distance it travels over this radius (m) per step, from its
            heading now (:func:`_travel_dirs`): a passenger car turns on a circle of
            about 5 m radius, and the presets' SUMO turns have radii of 5.3 m or more
            over each turn. A kink in a predicted path (2 m heatmap cells, a sample's
            noise) then does not swing the box about its centre, its rear across the
            next lane. 0: each body faces each step's direction of travel. Pedestrians
            and cyclists are not bound.
        agent_rear_axle_frac: a vehicle's body turns about a rear axle this fraction of
            its length behind its centre, which rolls without slipping sideways
            (:func:`_travel_dirs`): its heading turns towards its centre's next point
            as seen from where the rear axle was, so a long vehicle's heading changes
            only as fast as its path bends over its length, and a bus that starts a turn
            does not swing its rear into the next lane (about 0.3 for a car, whose rear
            axle is some 1.4 m behind the centre of its 4.5 m; 0.2-0.25 for a bus or a
            truck). 0: no rear axle (the body turns towards each step's direction of
            travel, bounded by ``agent_turn_radius_m``). Pedestrians and cyclists have
            none.
        agent_heading: what a body turns towards at each step of a predicted path:
            ``"tangent"`` (the default), the path's tangent there (from the step
            before to the step after), or ``"step"``, the direction of the step that
            reached it, which lags the path by half a step, or ``"chord"``, the chord
            of its path from ``agent_chord_frac`` of its length behind its centre to as
            far ahead, as a body is aligned whose front and rear both stay on the path
            (:func:`_travel_dirs`; ``bench/body_heading_fit.py`` scores each against
            SUMO's own headings). Pedestrians and cyclists have no chord: under
            ``"chord"`` they turn towards the tangent.
        agent_chord_frac: with ``agent_heading="chord"``, half the chord's length as a
            fraction of the agent's length.
        jerk_up_mps3, jerk_down_mps3: how fast the commanded acceleration may rise
            and fall between steps (and in the candidate profiles).
        max_lat_accel_mps2, max_yaw_rate_radps: curve speed: the ego slows so that
            on the path ahead ``v^2 kappa`` and ``v kappa`` stay below these.
        curve_decel_mps2: deceleration assumed to reach a curve's speed.
        curve_tau_s: time constant of the curve speed controller.
        stop_tau_s: below ``stop_tau_s * |a|`` m/s comfortable braking eases off
            (``a >= -v / stop_tau_s``), so stopping ends without a jerk.
        yellow_decel_mps2: on yellow the ego stops only if this deceleration suffices.
        emergency_within_s: emergency braking is tried only if every comfortable
            profile conflicts within this time (or, with ``emergency_before_entry``,
            before the junction).
        emergency_before_entry: before the junction, when no comfortable profile is
            safe and the hardest comfortable braking (at the jerk limit) would not stop
            the ego before the junction's entry, the fastest emergency target that is
            safe is taken, however far off the conflict (one that stops the ego short of
            it, where comfortable braking would bring it slowly into the junction and the
            others' path); none safe: as without it.
        touch_tiebreak_inside: among equally risky profiles, prefer the one least likely
            to make the bodies touch inside the junction too, not only before it (an
            oncoming car that passes close in front of an ego waiting in the junction to
            turn is no reason to move on into its path); False: inside the junction
            the faster of them (how the planner drove before the option existed).
        creep_after_s, creep_accel_mps2: after standing this long with no safe
            profile that moves it on, the ego creeps on (targets up to
            ``creep_accel_mps2``) as long as the bodies would not touch within
            ``emergency_within_s``.
        dt_s: the decision period (one env step).
    """

    accels_mps2: tuple[float, ...] = (-4.0, -3.0, -2.0, -1.0, 0.0, 0.5, 1.0, 2.0)
    emergency_accels_mps2: tuple[float, ...] = (-6.0, -8.0)
    horizon_steps: int = 25
    body: str = "boxes"
    safety_margin_m: float = 0.5
    max_risk: float = 0.1
    ignore_behind_m: float = 2.0
    agent_turn_radius_m: float = 4.0
    agent_rear_axle_frac: float = 0.0
    agent_heading: str = "tangent"
    agent_chord_frac: float = 0.25
    jerk_up_mps3: float = 3.5
    jerk_down_mps3: float = 3.5
    max_lat_accel_mps2: float = 3.0
    max_yaw_rate_radps: float = 0.75
    curve_decel_mps2: float = 1.5
    curve_tau_s: float = 0.4
    stop_tau_s: float = 0.6
    yellow_decel_mps2: float = 3.0
    emergency_within_s: float = 1.0
    emergency_before_entry: bool = False
    touch_tiebreak_inside: bool = True
    creep_after_s: float = 3.0
    creep_accel_mps2: float = 0.5
    dt_s: float = DT_S

    def __post_init__(self) -> None:
        if self.body not in BODY_MODELS:
            raise ValueError(f"unknown body model {self.body!r}; known: {list(BODY_MODELS)}")
        if not self.agent_turn_radius_m >= 0.0:
            raise ValueError(
                f"agent_turn_radius_m={self.agent_turn_radius_m}: expected >= 0 (0: unbounded)"
            )
        if self.agent_heading not in AGENT_HEADINGS:
            raise ValueError(
                f"unknown agent_heading {self.agent_heading!r}; known: {list(AGENT_HEADINGS)}"
            )
        if not 0.0 < self.agent_chord_frac <= 1.0:
            raise ValueError(
                f"agent_chord_frac={self.agent_chord_frac}: expected in (0, 1] (half the"
                " chord's length as a fraction of the agent's length)"
            )
        if not 0.0 <= self.agent_rear_axle_frac < 0.5:
            raise ValueError(
                f"agent_rear_axle_frac={self.agent_rear_axle_frac}: expected in [0, 0.5) (a"
                " fraction of the vehicle's length behind its centre; 0: no rear axle)"
            )


BODY_MODELS = ("boxes", "discs")
"""Body models of the prediction-aware planner's risk test (``PredictionPlannerParams.body``)."""
AGENT_HEADINGS = ("step", "tangent", "chord")
"""What an agent's body turns towards along its path (``agent_heading``)."""

#: How a planner drove before a setting of it was recorded in the results: a result that
#: lacks one of these settings ran with this value, not with today's default (the other
#: settings a result lacks were added at the value that kept the planner as it was, their
#: default). ``envs.suite.merge_results`` reads a result's missing settings so.
SETTINGS_BEFORE_RECORDED: dict[str, dict[str, object]] = {
    "prediction": {"touch_tiebreak_inside": False, "agent_heading": "step"},
}


def _disc_offsets(length: np.ndarray) -> np.ndarray:
    return np.asarray(length, np.float64)[..., None] * np.array([-1 / 3, 0.0, 1 / 3])


def speed_profiles(
    v_mps: float,
    a0_mps2: float,
    targets_mps2: np.ndarray,
    jerk_down_mps3: float,
    jerk_up_mps3: float,
    limit_jerk: bool,
    v_max_mps: float,
    steps: int,
    dt_s: float,
) -> np.ndarray:
    """Arc lengths travelled by jerk-limited speed profiles (NumPy reference of
    :func:`envs.fastgeom.speed_profiles`).

    Each profile starts at speed ``v_mps`` and acceleration ``a0_mps2`` and moves the
    acceleration towards its target at the jerk limits (at once without
    ``limit_jerk``); the speed stays in ``[0, max(v_max_mps, v_mps)]``.

    Returns:
        ``(C, steps)`` arc lengths (m) at ``dt_s .. steps * dt_s``.
    """
    targets = np.asarray(targets_mps2, np.float64)
    a = np.full(len(targets), float(a0_mps2))
    vv = np.full(len(targets), float(v_mps))
    s = np.zeros(len(targets))
    out = np.empty((len(targets), steps))
    for i in range(steps):
        if limit_jerk:
            a = np.minimum(np.maximum(targets, a - jerk_down_mps3 * dt_s), a + jerk_up_mps3 * dt_s)
        else:
            a = targets
        v_new = np.minimum(np.maximum(vv + a * dt_s, 0.0), max(v_max_mps, v_mps))
        s = s + 0.5 * (vv + v_new) * dt_s
        vv = v_new
        out[:, i] = s
    return out


def _hits_and_soon(hit_t: np.ndarray, soon_steps: int) -> tuple[np.ndarray, np.ndarray]:
    """``(C, n, K, T)`` conflicts per step -> conflicts at any step, and those whose first
    step is before ``soon_steps``."""
    hit = hit_t.any(axis=3)
    return hit, hit & (np.argmax(hit_t, axis=3) < soon_steps)


def disc_hits(
    e_xy: np.ndarray,
    e_dir: np.ndarray,
    e_len_m: float,
    e_r_m: float,
    fut: np.ndarray,
    pos0: np.ndarray,
    h0: np.ndarray,
    a_len_m: np.ndarray,
    a_r_m: np.ndarray,
    margin_m: np.ndarray | float,
    soon_steps: int,
    turn_radius_m: np.ndarray | float = 0.0,
    rear_axle_m: np.ndarray | float = 0.0,
    tangent: bool = False,
    chord_m: np.ndarray | float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Which candidate profiles conflict with which predicted samples (NumPy
    reference of :func:`envs.fastgeom.disc_hits`).

    Ego and agents are three discs along their bodies (at -L/3, 0, +L/3, radius
    ``hypot(L/6, W/2)``); a conflict is any pair of discs closer than the sum of
    radii plus ``margin_m`` at the same step.

    Args:
        e_xy, e_dir: ``(C, T, 2)`` ego centres and unit headings per candidate.
        e_len_m, e_r_m: ego length and disc radius.
        fut: ``(n, K, T, 2)`` agent centres; pos0: ``(n, 2)`` their centres now.
        h0: ``(n, 2)`` unit headings now (used while an agent barely moves).
        a_len_m, a_r_m: ``(n,)`` agent lengths and disc radii.
        margin_m: ``(n,)`` (or one) clearance per agent, m.
        soon_steps: steps counted as "soon".
        turn_radius_m: ``(n,)`` (or one) turning radius per agent, m, that bounds how
            fast its body turns along its future (:func:`_travel_dirs`; 0: unbounded).
        rear_axle_m: ``(n,)`` (or one) distance per agent from its centre back to the
            rear axle its body turns about (:func:`_travel_dirs`; 0: none), m.
        tangent: a body turns towards its path's tangent, not its last step's
            direction (:func:`_travel_dirs`).
        chord_m: ``(n,)`` (or one) half the length of the chord of its path that
            aligns each agent's body (:func:`_travel_dirs`; 0: none), m.

    Returns:
        ``(C, n, K)`` bool conflicts at any step, and ``(C, n, K)`` bool conflicts
        whose first step is before ``soon_steps``.
    """
    # (n, K, T, 2)
    f_dir = _travel_dirs(fut, pos0, h0, turn_radius_m, rear_axle_m, tangent, chord_m)
    a_off = _disc_offsets(a_len_m)  # (n, 3)
    a_disc = (
        fut[..., None, :] + a_off[:, None, None, :, None] * f_dir[..., None, :]
    )  # (n, K, T, 3, 2)
    e_off = _disc_offsets(np.float64(e_len_m))  # (3,)
    e_disc = e_xy[:, :, None, :] + e_off[None, None, :, None] * e_dir[:, :, None, :]  # (C, T, 3, 2)
    diff = (
        a_disc[None, :, :, :, :, None, :] - e_disc[:, None, None, :, None, :, :]
    )  # (C, n, K, T, 3, 3, 2)
    d2 = np.einsum("...k,...k->...", diff, diff)
    lim = (a_r_m + e_r_m + np.broadcast_to(margin_m, np.shape(a_r_m))) ** 2  # (n,)
    hit_t = (d2 < lim[None, :, None, None, None, None]).any(axis=(4, 5))  # (C, n, K, T)
    return _hits_and_soon(hit_t, soon_steps)


def _travel_dirs(
    fut: np.ndarray,
    pos0: np.ndarray,
    h0: np.ndarray,
    turn_radius_m: np.ndarray | float = 0.0,
    rear_axle_m: np.ndarray | float = 0.0,
    tangent: bool = False,
    chord_m: np.ndarray | float = 0.0,
) -> np.ndarray:
    """``(n, K, T, 2)`` unit headings of the bodies of predicted futures.

    With ``turn_radius_m`` and ``rear_axle_m`` 0 (per agent, or one for all) a body
    faces its direction of travel from step to step, and its heading now ``h0`` while it
    barely moves. With a radius ``R > 0`` the heading starts at ``h0`` and turns towards
    each step's direction of travel by at most ``|step| / R`` (a vehicle's body cannot
    turn on a tighter circle than its turning radius); while the agent barely moves it
    keeps its heading. A kink in a predicted path (heatmap cells, a sample's noise) then
    no longer swings the box about its centre, its rear across the next lane.

    With ``rear_axle_m = d > 0`` the body has a rear axle ``d`` behind its centre that
    rolls without slipping sideways: the direction the heading turns towards is the one
    from where the rear axle was to the centre's next point, and the rear axle then lies
    ``d`` behind the centre along the new heading (the tractrix a trailer follows, as a
    car's rear axle follows its front). A long vehicle's heading then changes only as
    fast as its path bends over its length, and its rear follows its path instead of
    swinging out of its lane at the start of a turn. ``R`` still bounds the turn.

    With ``tangent`` the direction of travel at step t is the path's tangent there, from
    the centre at step t-1 to the one at step t+1 (the last step: from t-1 to t), rather
    than the direction of the step from t-1 to t, which lags the path by half a step;
    whether the agent barely moves is still judged by that step.

    With ``chord_m = c > 0`` (per agent, or one for all) the direction at step t is the
    chord of the path from the point ``c`` behind the centre to the point ``c`` ahead of
    it, by arc length along the centres (behind the centre now: back along ``h0``; past
    the last step: on along the last step that moved), as a body whose front and rear
    both stay on the path is aligned (:func:`_chord_dirs`). It replaces the step's
    direction and the tangent. The rear axle's direction replaces any of them.
    """
    n, k, t = fut.shape[:3]
    start = np.repeat(pos0[:, None, None], k, 1).astype(np.float64)  # (n, K, 1, 2)
    prev = np.concatenate([start, fut], axis=2)  # (n, K, T + 1, 2): centre before each step
    step = np.diff(prev, axis=2)
    norm = np.linalg.norm(step, axis=-1, keepdims=True)
    moving = norm > 0.05
    along = step / np.maximum(norm, 1e-9)
    if tangent and t > 1:
        ahead = np.concatenate([fut[:, :, 1:], fut[:, :, -1:]], axis=2) - prev[:, :, :-1]
        a_n = np.linalg.norm(ahead, axis=-1, keepdims=True)
        along = np.where(a_n > 1e-9, ahead / np.maximum(a_n, 1e-9), along)
    c = np.broadcast_to(np.asarray(chord_m, np.float64), (n,))
    if np.any(c > 0.0):
        chord, c_ok = _chord_dirs(fut, pos0, h0, c)
        along = np.where((c_ok & (c[:, None, None] > 0.0))[..., None], chord, along)
    raw = np.where(moving, along, h0[:, None, None])
    r = np.broadcast_to(np.asarray(turn_radius_m, np.float64), (n,))
    d = np.broadcast_to(np.asarray(rear_axle_m, np.float64), (n,))
    if not np.any(r > 0.0) and not np.any(d > 0.0):
        return raw
    out = raw.copy()
    bound = r[:, None] > 0.0  # (n, 1)
    trail = d[:, None] > 0.0  # (n, 1)
    follow = bound | trail  # rows whose heading is carried from step to step
    h = np.broadcast_to(h0[:, None], (n, k, 2)).astype(np.float64)  # heading so far
    rear = start[:, :, 0] - d[:, None, None] * h  # (n, K, 2) where the rear axle is
    for i in range(t):
        u = raw[:, :, i]
        to_c = fut[:, :, i] - rear
        to_n = np.linalg.norm(to_c, axis=-1, keepdims=True)
        u = np.where(trail[..., None] & (to_n > 1e-9), to_c / np.maximum(to_n, 1e-9), u)
        ang = np.arctan2(h[..., 0] * u[..., 1] - h[..., 1] * u[..., 0], (h * u).sum(-1))
        lim = np.where(bound, norm[:, :, i, 0] / np.where(bound, r[:, None], 1.0), np.inf)
        a = np.clip(ang, -lim, lim)
        ca, sa = np.cos(a), np.sin(a)
        turned = np.stack([ca * h[..., 0] - sa * h[..., 1], sa * h[..., 0] + ca * h[..., 1]], -1)
        mv = moving[:, :, i, 0]
        h = np.where((mv & follow)[..., None], turned, np.where(follow[..., None], h, u))
        rear = np.where(trail[..., None], fut[:, :, i] - d[:, None, None] * h, rear)
        out[:, :, i] = np.where(follow[..., None], h, u)
    return out


def _chord_dirs(
    fut: np.ndarray, pos0: np.ndarray, h0: np.ndarray, chord_m: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``(n, K, T, 2)`` unit chords of predicted paths, and ``(n, K, T)`` where they are
    defined (NumPy reference of the chord in :func:`envs.fastgeom._travel_dirs`).

    The path of a sample is its centre now followed by its centres at every step, with
    arc lengths ``S`` from the centre now. The chord at step t runs from the point at
    ``S_t - c`` to the one at ``S_t + c`` (``c = chord_m[i]``), each interpolated on the
    segment that holds it; before the start the path goes on backwards along ``h0``,
    after its end along its last segment of non-zero length (``h0`` if none).
    """
    n, k, t = fut.shape[:3]
    q = np.concatenate([np.repeat(pos0[:, None, None], k, 1).astype(np.float64), fut], axis=2)
    seg = np.diff(q, axis=2)  # (n, K, T, 2)
    seg_n = np.linalg.norm(seg, axis=-1)  # (n, K, T)
    s_cum = np.concatenate([np.zeros((n, k, 1)), np.cumsum(seg_n, axis=2)], axis=2)  # (.., T + 1)
    total = s_cum[..., -1:]  # (n, K, 1)
    # the last segment that moved: the direction the path goes on in past its end
    pos = seg_n > 0.0
    last = t - 1 - np.argmax(pos[..., ::-1], axis=2)  # (n, K)
    d_last = np.take_along_axis(seg, last[..., None, None], axis=2)[:, :, 0]
    n_last = np.take_along_axis(seg_n, last[..., None], axis=2)
    d_last = np.where(pos.any(axis=2)[..., None], d_last / np.maximum(n_last, 1e-300), h0[:, None])
    c = np.asarray(chord_m, np.float64)[:, None, None]

    def point(s: np.ndarray) -> np.ndarray:  # (n, K, T) arc lengths -> (n, K, T, 2)
        j = np.minimum((s_cum[:, :, None, 1:] < s[..., None]).sum(-1), t - 1)  # segment
        s0 = np.take_along_axis(s_cum, j, axis=2)
        s1 = np.take_along_axis(s_cum, j + 1, axis=2)
        q0 = np.take_along_axis(q, j[..., None], axis=2)
        q1 = np.take_along_axis(q, j[..., None] + 1, axis=2)
        ln = s1 - s0
        f = np.where(ln > 0.0, (s - s0) / np.where(ln > 0.0, ln, 1.0), 0.0)
        inside = q0 + f[..., None] * (q1 - q0)
        back = q[:, :, :1] + s[..., None] * h0[:, None, None]  # s < 0: before the start
        ahead = q[:, :, -1:] + (s - total)[..., None] * d_last[:, :, None]  # past the end
        return np.where((s < 0.0)[..., None], back, np.where((s > total)[..., None], ahead, inside))

    centre = s_cum[..., 1:]
    chord = point(centre + c) - point(centre - c)
    c_n = np.linalg.norm(chord, axis=-1)
    ok = c_n > 1e-9
    return chord / np.maximum(c_n, 1e-9)[..., None], ok


def box_hits(
    e_xy: np.ndarray,
    e_dir: np.ndarray,
    e_len_m: float,
    e_wid_m: float,
    fut: np.ndarray,
    pos0: np.ndarray,
    h0: np.ndarray,
    a_len_m: np.ndarray,
    a_wid_m: np.ndarray,
    margin_m: np.ndarray | float,
    soon_steps: int,
    turn_radius_m: np.ndarray | float = 0.0,
    rear_axle_m: np.ndarray | float = 0.0,
    tangent: bool = False,
    chord_m: np.ndarray | float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Which candidate profiles conflict with which predicted samples, the bodies as
    oriented boxes (NumPy reference of :func:`envs.fastgeom.box_hits`).

    Ego and agents are their ``L x W`` rectangles, the ego's along its path, an
    agent's along its direction of travel; a conflict is the two overlapping, or
    closer than ``margin_m`` (a true Euclidean distance between the rectangles), at
    the same step.

    Args:
        e_xy, e_dir: ``(C, T, 2)`` ego centres and unit headings per candidate.
        e_len_m, e_wid_m: ego length and width.
        fut: ``(n, K, T, 2)`` agent centres; pos0: ``(n, 2)`` their centres now.
        h0: ``(n, 2)`` unit headings now (used while an agent barely moves).
        a_len_m, a_wid_m: ``(n,)`` agent lengths and widths.
        margin_m: ``(n,)`` (or one) clearance per agent, m.
        soon_steps: steps counted as "soon".
        turn_radius_m: ``(n,)`` (or one) turning radius per agent, m, that bounds how
            fast its body turns along its future (:func:`_travel_dirs`; 0: unbounded).
        rear_axle_m: ``(n,)`` (or one) distance per agent from its centre back to the
            rear axle its body turns about (:func:`_travel_dirs`; 0: none), m.
        tangent: a body turns towards its path's tangent, not its last step's
            direction (:func:`_travel_dirs`).
        chord_m: ``(n,)`` (or one) half the length of the chord of its path that
            aligns each agent's body (:func:`_travel_dirs`; 0: none), m.

    Returns:
        as :func:`disc_hits`.
    """
    f_dir = _travel_dirs(fut, pos0, h0, turn_radius_m, rear_axle_m, tangent, chord_m)[None]
    a_hl = 0.5 * np.asarray(a_len_m, np.float64)[None, :, None, None]
    a_hw = 0.5 * np.asarray(a_wid_m, np.float64)[None, :, None, None]
    ex, ey = e_xy[:, None, None, :, 0], e_xy[:, None, None, :, 1]  # (C, 1, 1, T)
    eux, euy = e_dir[:, None, None, :, 0], e_dir[:, None, None, :, 1]
    g2 = box_distance2(
        ex,
        ey,
        eux,
        euy,
        0.5 * float(e_len_m),
        0.5 * float(e_wid_m),
        fut[None, ..., 0],
        fut[None, ..., 1],
        f_dir[..., 0],
        f_dir[..., 1],
        a_hl,
        a_hw,
    )  # (C, n, K, T)
    m = np.broadcast_to(np.asarray(margin_m, np.float64), np.shape(a_len_m))
    hit_t = g2 < (m * m)[None, :, None, None]
    return _hits_and_soon(hit_t, soon_steps)


def box_gaps_reference(
    pos0: np.ndarray, h0: np.ndarray, a_len_m, a_wid_m, e_len_m: float, e_wid_m: float
) -> np.ndarray:
    """NumPy reference of :func:`envs.fastgeom.box_gaps`: the distance (m, 0 where they
    overlap) between the ego's box (origin, heading +x) and each agent's box now."""
    g2 = box_distance2(
        0.0, 0.0, 1.0, 0.0, 0.5 * float(e_len_m), 0.5 * float(e_wid_m),
        pos0[:, 0], pos0[:, 1], h0[:, 0], h0[:, 1],
        0.5 * np.asarray(a_len_m, np.float64), 0.5 * np.asarray(a_wid_m, np.float64),
    )  # fmt: skip
    return np.sqrt(np.maximum(g2, 0.0))


def curve_speed_accel(obs: dict, v: float, p: PredictionPlannerParams) -> float:
    """Acceleration that keeps the ego within the curve speed of the path ahead.

    The path's curvature ``kappa`` (heading change between neighbouring segments) gives a speed
    ``v_i = min(sqrt(a_lat / kappa), w_max / kappa)`` at each point ``d_i`` ahead;
    the ego may drive ``sqrt(v_i^2 + 2 b d_i)`` now (``b`` = ``curve_decel_mps2``)
    and is steered towards the lowest such speed with a time constant ``curve_tau_s``:
    ``min_i (sqrt(v_i^2 + 2 b d_i) - v) / tau``; +inf when no bend binds.
    """
    v_allow = fastgeom.curve_speed(  # = curve_speed_accel_reference's, compiled
        obs["path"], p.max_lat_accel_mps2, p.max_yaw_rate_radps, p.curve_decel_mps2
    )
    return (v_allow - v) / p.curve_tau_s if v_allow < v + 2.0 else math.inf


def curve_speed_accel_reference(obs: dict, v: float, p: PredictionPlannerParams) -> float:
    """NumPy reference of :func:`curve_speed_accel` (same result; the tests compare them)."""
    path = obs["path"].astype(np.float64)
    d = np.diff(path, axis=0)
    seg = np.hypot(d[:, 0], d[:, 1])
    ok = seg > 1e-6
    if ok.sum() < 3:
        return math.inf
    d, seg = d[ok], seg[ok]
    h = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    s_mid = np.cumsum(seg) - 0.5 * seg
    kappa = np.maximum(np.abs(np.diff(h)) / np.maximum(np.diff(s_mid), 1e-6), 1e-9)
    v_c = np.minimum(np.sqrt(p.max_lat_accel_mps2 / kappa), p.max_yaw_rate_radps / kappa)
    dist = np.maximum(s_mid[:-1], 0.0)
    v_allow = float(np.min(np.sqrt(v_c**2 + 2.0 * p.curve_decel_mps2 * dist)))
    return (v_allow - v) / p.curve_tau_s if v_allow < v + 2.0 else math.inf


def acc_accel(v: float, v0: float, gap_m: float | None, v_lead: float, p: IdmParams) -> float:
    """The ACC model of Kesting, Treiber and Helbing (2010, "Enhanced intelligent
    driver model to access the impact of driving strategies on traffic capacity",
    Phil. Trans. R. Soc. A 368): IDM, blended with the constant-acceleration heuristic
    (CAH, the leader's acceleration taken as 0) where IDM over-reacts, e.g. to a car
    cutting in ahead at the ego's speed. Coolness ``c = 0.99``."""
    a_idm = idm_accel(v, v0, gap_m, v_lead, p)
    if gap_m is None:
        return a_idm
    s = max(gap_m, 0.1)
    a_cah = 0.0 if v <= v_lead else -((v - v_lead) ** 2) / (2.0 * s)
    if a_idm >= a_cah:
        return a_idm
    b, c = p.comfort_decel_mps2, 0.99
    a = (1 - c) * a_idm + c * (a_cah + b * math.tanh((a_idm - a_cah) / b))
    return float(clip_number(a, -p.max_decel_mps2, p.accel_mps2))


def agent_futures(obs: dict, t_n: int, p: PredictionPlannerParams) -> tuple[np.ndarray, ...]:
    """The agents the prediction-aware planner scores and their futures over ``t_n``
    steps (see :meth:`PredictionAwarePlanner._agent_futures`); the selection, the
    futures and the gaps now compiled (:func:`envs.fastgeom.agent_futures`)."""
    ego, ag = obs["ego"], obs["agents"]
    e_len, e_wid = float(ego[_E["length_m"]]), float(ego[_E["width_m"]])
    sel, fut, same, a_len, a_r, gap_now = fastgeom.agent_futures(
        ag, obs["pred_xy"], obs["pred_valid"], t_n, SAME_DIRECTION_COS, -p.ignore_behind_m,
        DT_S, e_len, math.hypot(e_len / 6.0, e_wid / 2.0),
    )  # fmt: skip
    a = ag[sel].astype(np.float64)
    pos0 = a[:, [_A["x_m"], _A["y_m"]]]
    h0 = a[:, [_A["cos_h"], _A["sin_h"]]]
    a_wid = a[:, _A["width_m"]]
    if p.body == "boxes":
        gap_now = fastgeom.box_gaps(pos0, h0, a_len, a_wid, e_len, e_wid)
    w = obs["pred_weights"][sel].astype(np.float64)
    if same:  # identical samples: score one
        fut, w = fut[:, :1], w.sum(axis=1, keepdims=True)
    return sel, fut, w, pos0, h0, a_len, a_wid, a_r, gap_now


def agent_futures_reference(
    obs: dict, t_n: int, p: PredictionPlannerParams
) -> tuple[np.ndarray, ...]:
    """NumPy reference of :func:`agent_futures` (same result; the tests compare them)."""
    ego, ag = obs["ego"], obs["agents"]
    present = ag[:, _A["present"]] > 0.5
    same_dir = ag[:, _A["cos_h"]] > SAME_DIRECTION_COS
    behind = ag[:, _A["x_m"]] < -p.ignore_behind_m
    sel = np.flatnonzero(present & ~(same_dir & behind))
    a = ag[sel].astype(np.float64)
    pos0 = a[:, [_A["x_m"], _A["y_m"]]]
    h0 = a[:, [_A["cos_h"], _A["sin_h"]]]
    times = DT_S * np.arange(1, t_n + 1)  # (T,)
    pred = obs["pred_xy"][sel, :, :t_n].astype(np.float64)  # (n, K, T, 2)
    pvalid = obs["pred_valid"][sel, :t_n] > 0.5  # (n, T)
    cv = pos0[:, None] + times[None, :, None] * a[:, None, [_A["vx_mps"], _A["vy_mps"]]]
    fut = np.where(pvalid[:, None, :, None], pred, cv[:, None])  # (n, K, T, 2)
    w = obs["pred_weights"][sel].astype(np.float64)
    if fut.shape[1] > 1 and np.all(np.ptp(fut, axis=1) < 1e-6):  # identical: score one
        fut, w = fut[:, :1], w.sum(axis=1, keepdims=True)
    a_len = a[:, _A["length_m"]]
    a_r = np.hypot(a_len / 6.0, a[:, _A["width_m"]] / 2.0)
    e_len, e_wid = float(ego[_E["length_m"]]), float(ego[_E["width_m"]])
    e_now = _disc_offsets(np.float64(e_len))[:, None] * np.array([1.0, 0.0])  # (3, 2)
    a_now = pos0[:, None] + _disc_offsets(a_len)[..., None] * h0[:, None]  # (n, 3, 2)
    d_now = np.sqrt(((a_now[:, :, None] - e_now[None, None]) ** 2).sum(-1).min(axis=(1, 2)))
    gap_now = d_now - (a_r + math.hypot(e_len / 6.0, e_wid / 2.0))
    a_wid = a[:, _A["width_m"]]
    if p.body == "boxes":
        gap_now = box_gaps_reference(pos0, h0, a_len, a_wid, e_len, e_wid)
    return sel, fut, w, pos0, h0, a_len, a_wid, a_r, gap_now


def near_rows_reference(e_xy: np.ndarray, fut: np.ndarray, reach: np.ndarray) -> np.ndarray:
    """NumPy reference of :func:`envs.fastgeom.near_rows` (the agents whose futures'
    bounding box comes within ``reach`` of the ego's candidates'; the tests compare them)."""
    lo, hi = e_xy.reshape(-1, 2).min(0), e_xy.reshape(-1, 2).max(0)
    f_lo, f_hi = fut.min(axis=(1, 2)), fut.max(axis=(1, 2))  # (n, 2)
    r = reach[:, None]
    return np.flatnonzero(np.all((f_lo <= hi + r) & (f_hi >= lo - r), axis=1))


@dataclass(frozen=True)
class AgentRisks:
    """Who makes the comfortable candidates of a decision risky: for each scored agent
    near the ego (``rows``: rows of ``obs["agents"]``) and each candidate target
    acceleration (``accels_mps2``), the weight of that agent's predicted samples that
    come within the margin (``p_agent``, ``(C, n)``); a candidate's risk is
    ``1 - prod_n (1 - p_agent[c, n])``. Set by :meth:`PredictionAwarePlanner.act`."""

    rows: np.ndarray
    accels_mps2: np.ndarray
    p_agent: np.ndarray

    @classmethod
    def none(cls) -> AgentRisks:
        """The empty record (one shared instance: the planner sets it at every decision)."""
        return _NO_AGENT_RISKS

    def for_accel(self, accel_mps2: float) -> dict[int, float]:
        """``row -> p`` for one candidate, the agents with ``p > 0`` only (``{}`` if the
        candidate was not scored)."""
        hit = np.flatnonzero(np.isclose(self.accels_mps2, accel_mps2))
        if hit.size == 0:
            return {}
        col = self.p_agent[hit[0]]
        return {int(r): float(v) for r, v in zip(self.rows, col, strict=True) if v > 0.0}

    def worst(self) -> dict[int, float]:
        """``row -> max over candidates of p``, the agents with ``p > 0`` only."""
        if self.p_agent.size == 0:
            return {}
        top = self.p_agent.max(axis=0)
        return {int(r): float(v) for r, v in zip(self.rows, top, strict=True) if v > 0.0}


_NO_AGENT_RISKS = AgentRisks(np.zeros(0, np.int64), np.zeros(0), np.zeros((0, 0)))


class PredictionAwarePlanner(Planner):
    """Jerk-limited speed profiles scored against every weighted predicted future.

    Algorithm, at every decision (10 Hz):

    1. **Cap.** ``a_cap = min(IDM, curve)``: IDM's acceleration towards the lane's
       limit behind the in-lane leader and in front of a red light (on yellow the
       light counts only if the ego can still stop at ``yellow_decel_mps2``), and
       :func:`curve_speed_accel`, which slows the ego before bends so that lateral
       acceleration and yaw rate stay within comfort.
    2. **Candidates.** For every target acceleration in ``accels_mps2`` a speed
       profile over ``horizon_steps`` that moves the acceleration from the last
       command to the target at ``jerk_up_mps3`` / ``jerk_down_mps3``, never
       reverses and never exceeds the lane's limit; the ego's centres along the
       route follow from it, its heading along the route.
    3. **Risk.** For each agent and each of its K predicted samples (agents
       without a valid prediction keep their velocity, and face their direction
       of travel): whether the agent's body comes within ``safety_margin_m`` of
       the ego's at the same time step. Bodies are their ``L x W`` rectangles and
       the margin a true distance between them (``body="boxes"``, the default),
       or three discs each (``body="discs"``). An agent's body faces its direction
       of travel, a vehicle's turning towards it by at most the distance travelled
       over ``agent_turn_radius_m`` per step (from its heading now), so a kink in a
       predicted path does not swing its rear across the next lane; with
       ``agent_rear_axle_frac`` it turns about a rear axle that follows its path, so a
       long vehicle's rear does not swing out as it starts a turn. An agent
       already nearer than the margin is scored with its gap now, less 0.1 m, as
       its margin. A profile's
       risk is ``1 - prod_agents (1 - sum_k w_k hit_k)``, the probability under the
       predictor's sample weights that some agent conflicts. Followers (behind, same direction) are not scored: braking for
       them would only invite a rear-end collision. Agents whose predicted
       swept box never nears the ego's are skipped.
    4. **Choice.** The fastest candidate with risk <= ``max_risk``, capped by
       ``a_cap``. If none is safe, the emergency targets are scored too (reached
       at once) if every comfortable profile conflicts within
       ``emergency_within_s``; with ``emergency_before_entry``, before a junction
       that comfortable braking no longer stops it short of, the fastest safe
       emergency target is taken however far off the conflict is (the ego stops
       short rather than brake comfortably into the junction and the others'
       path). The least risky profile is taken; on ties, the one least likely to
       make the bodies touch (the risk without the margin: an agent that passes
       close in front of a waiting ego is no reason to move off; with
       ``touch_tiebreak_inside=False``, only before the junction), then the faster
       (a profile that cannot avoid a conflict should at least clear it sooner;
       braking that only postpones it leaves the ego hesitating in the way).
       **Creeping:** after ``creep_after_s`` standing with no profile that moves
       it on safely although nothing (leader, light, stop line) holds it (a
       standoff: the others wait for the ego, the ego for them), the ego creeps
       on at up to ``creep_accel_mps2`` as long as the bodies would not touch
       within ``emergency_within_s``.
    5. **Command.** The chosen target is approached at the jerk limits, except
       emergency braking and a cap below ``-4 m/s^2`` that falls faster than twice
       the jerk limit, which apply at once; comfortable braking eases off near
       standstill (``a >= -v / stop_tau_s``).
    """

    name = "prediction"
    needs_predictions = True

    def __init__(
        self,
        params: PredictionPlannerParams | None = None,
        idm: IdmParams | None = None,
        **overrides,
    ) -> None:
        """``overrides``: :class:`PredictionPlannerParams` or :class:`IdmParams` fields
        by name (e.g. ``closed-loop --planner-config '{"prediction": {"max_risk": 0.2}}'``)."""
        own = {f.name for f in fields(PredictionPlannerParams)}
        idm_names = {f.name for f in fields(IdmParams)}
        unknown = sorted(set(overrides) - own - idm_names)
        if unknown:
            raise ValueError(
                f"unknown parameter(s) {unknown} of planner 'prediction' (PredictionPlannerParams"
                f" and IdmParams); known: {sorted(own | idm_names)}"
            )
        mine = {k: v for k, v in overrides.items() if k in own}
        self.params = with_overrides(
            params or PredictionPlannerParams(), mine, "planner 'prediction'"
        )
        self.idm = IdmPlanner(idm, **{k: v for k, v in overrides.items() if k not in own})
        self.last_risks: dict[float, float] = {}
        self.last_soon_risks: dict[float, float] = {}
        self.last_contact_risks: dict[float, float] = {}
        self.last_contact_soon_risks: dict[float, float] = {}
        self.last_agent_risks: AgentRisks = AgentRisks.none()
        self.last_accel_cap: float | None = None
        self._a_prev: float | None = None
        self._stand_s = 0.0
        self._agent_cache: tuple[dict, tuple] | None = None

    @classmethod
    def settings(cls, **kwargs) -> dict:
        planner = cls(**kwargs)
        return {**asdict(planner.params), "idm": asdict(planner.idm.params)}

    def reset(self) -> None:
        self._a_prev = None
        self._stand_s = 0.0
        self.last_risks = {}
        self.last_agent_risks, self.last_accel_cap = AgentRisks.none(), None

    # ------------------------------------------------------------------ pieces
    def accel_cap(self, obs: dict) -> float:
        """``min(IDM, curve speed)`` (step 1 of the algorithm)."""
        p, ego = self.params, obs["ego"]
        v = float(ego[_E["speed_mps"]])
        if 0.25 < float(ego[_E["signal_state"]]) < 0.75:  # yellow: stop only if comfortable
            d = float(ego[_E["signal_dist_m"]]) - 0.5 * float(ego[_E["length_m"]])
            if d <= 0.0 or v * v / (2.0 * max(d, 1e-3)) > p.yellow_decel_mps2:
                ego = ego.copy()
                ego[_E["signal_state"]] = 0.0
                obs = {**obs, "ego": ego}
        ip = self.idm.params
        v0 = ip.speed_limit_factor * float(ego[_E["speed_limit_mps"]])
        gap, v_lead = leader(obs)
        return min(acc_accel(v, v0, gap, v_lead, ip), curve_speed_accel(obs, v, p))

    def _agent_futures(self, obs: dict, t_n: int) -> tuple[np.ndarray, ...]:
        """The scored agents of ``obs`` (present, not followers) and their futures,
        computed once per observation.

        Returns:
            rows ``(n,)``; futures ``(n, K', T, 2)`` (K' = 1 when all K samples are
            the same; agents without a valid prediction keep their velocity);
            weights ``(n, K')``; centres now ``(n, 2)``; unit headings now ``(n, 2)``;
            lengths, widths and disc radii ``(n,)``; the gap between ego and agent
            bodies now under ``params.body`` ``(n,)`` (m).
        """
        if self._agent_cache is not None and self._agent_cache[0] is obs:
            return self._agent_cache[1]
        out = agent_futures(obs, t_n, self.params)
        self._agent_cache = (obs, out)
        return out

    def profile_risks(
        self, obs: dict, emergency: bool = False, contact: bool = False
    ) -> dict[float, float]:
        """Collision probability of every candidate target acceleration (steps 2-3);
        ``emergency``: of the emergency targets; ``contact``: bodies touching (no margin)."""
        p = self.params
        if "pred_xy" not in obs:
            raise KeyError(
                "the prediction planner needs predictions: wrap the env in PredictionObservation"
            )
        ego = obs["ego"]
        t_n = min(p.horizon_steps, obs["pred_xy"].shape[2])
        accs = np.asarray(p.emergency_accels_mps2 if emergency else p.accels_mps2, np.float64)
        risks = dict.fromkeys((float(a) for a in accs), 0.0)
        soon_risks = dict(risks)
        v = float(ego[_E["speed_mps"]])
        a0 = self._a_prev if self._a_prev is not None else 0.0
        v_max = self.idm.params.speed_limit_factor * float(ego[_E["speed_limit_mps"]])
        e_len, e_wid = float(ego[_E["length_m"]]), float(ego[_E["width_m"]])
        e_r = math.hypot(e_len / 6.0, e_wid / 2.0)
        # The ego's candidate centres along the path: (C, T) arc lengths, no reversing.
        st = fastgeom.speed_profiles(  # (C, T); = speed_profiles, compiled
            v, a0, accs, p.jerk_down_mps3, p.jerk_up_mps3, not emergency, v_max, t_n, 0.1
        )
        # (C, T, 2) centres along the path and unit headings towards 0.5 m further on
        # (= along_path at st and st + 0.5, normalized; compiled)
        e_xy, e_dir = fastgeom.ego_poses(obs["path"], st, 0.5)
        sel, fut, w, pos0, h0, a_len, a_wid, a_r, gap_now = self._agent_futures(obs, t_n)
        if sel.size:  # agents whose predicted swept box comes near the ego's candidates
            reach = 0.5 * (e_len + a_len) + 0.5 * e_wid + a_r + p.safety_margin_m
            near = fastgeom.near_rows(e_xy, fut, reach)  # = near_rows_reference, compiled
            if near.size < sel.size:
                sel, fut, w, pos0, h0 = sel[near], fut[near], w[near], pos0[near], h0[near]
                a_len, a_wid, a_r, gap_now = a_len[near], a_wid[near], a_r[near], gap_now[near]
        if sel.size == 0:
            if not contact and not emergency:
                self.last_agent_risks = AgentRisks(sel, accs, np.zeros((len(accs), 0)))
            if not contact:
                self.last_risks = {**self.last_risks, **risks}
                self.last_soon_risks = {**self.last_soon_risks, **soon_risks}
            else:
                self.last_contact_soon_risks = {**self.last_contact_soon_risks, **soon_risks}
            return risks
        margin = np.clip(gap_now - 0.1, 0.0, 0.0 if contact else p.safety_margin_m)
        soon = int(round(p.emergency_within_s / DT_S))
        vulnerable = obs["agents"][sel, _A["vulnerable"]] > 0.5
        turn_r = np.where(vulnerable, 0.0, p.agent_turn_radius_m)  # (n,)
        rear = np.where(vulnerable, 0.0, p.agent_rear_axle_frac * a_len)  # (n,)
        # A chord needs a body with a front and a rear on the path: pedestrians and
        # cyclists turn towards their path's tangent instead.
        tangent = p.agent_heading in ("tangent", "chord")
        chord = (
            np.where(vulnerable, 0.0, p.agent_chord_frac * a_len)  # (n,)
            if p.agent_heading == "chord"
            else 0.0
        )
        if p.body == "boxes":  # (C, n, K) each; = box_hits, compiled
            hit, hit_soon = fastgeom.box_hits(
                e_xy, e_dir, e_len, e_wid, fut, pos0, h0, a_len, a_wid, margin, soon, turn_r,
                rear, tangent, chord,
            )  # fmt: skip
        else:  # = disc_hits, compiled
            hit, hit_soon = fastgeom.disc_hits(
                e_xy, e_dir, e_len, e_r, fut, pos0, h0, a_len, a_r, margin, soon, turn_r,
                rear, tangent, chord,
            )  # fmt: skip
        for h, out in ((hit, risks), (hit_soon, soon_risks)):
            p_agent = np.clip(np.einsum("nk,cnk->cn", w, h.astype(np.float64)), 0.0, 1.0)
            risk = 1.0 - np.prod(1.0 - p_agent, axis=1)  # (C,)
            out.update(zip(accs.tolist(), risk.tolist(), strict=True))
            if h is hit and not contact and not emergency:
                self.last_agent_risks = AgentRisks(sel, accs, p_agent)
        if not contact:
            self.last_risks = {**self.last_risks, **risks}
            self.last_soon_risks = {**self.last_soon_risks, **soon_risks}
        else:
            self.last_contact_soon_risks = {**self.last_contact_soon_risks, **soon_risks}
        return risks

    def _stops_before_entry(self, obs: dict) -> bool:
        """Whether the hardest comfortable braking, at the jerk limit from the last
        command, stops the ego before the junction's entry."""
        p, ego = self.params, obs["ego"]
        v = float(ego[_E["speed_mps"]])
        a_min = min(p.accels_mps2)
        if a_min >= 0.0:
            return v <= 0.0
        a0 = self._a_prev if self._a_prev is not None else 0.0
        ramp = max(a0 - a_min, 0.0) / p.jerk_down_mps3 + v / -a_min + 1.0  # s, generous
        steps = int(math.ceil(ramp / p.dt_s))
        st = fastgeom.speed_profiles(
            v, a0, np.array([a_min]), p.jerk_down_mps3, p.jerk_up_mps3, True, max(v, 1.0),
            steps, p.dt_s,
        )  # fmt: skip
        return float(st[0, -1]) <= float(ego[_E["dist_to_entry_m"]])

    def act(self, obs: dict) -> np.ndarray:
        p = self.params
        self.last_agent_risks = AgentRisks.none()
        if self._a_prev is None:
            self._a_prev = float(np.clip(obs["ego"][_E["accel_mps2"]], -p.jerk_down_mps3, 2.0))
        a_cap = self.last_accel_cap = self.accel_cap(obs)
        self.last_risks, self.last_soon_risks, self.last_contact_soon_risks = {}, {}, {}
        risks = self.profile_risks(obs)
        safe = [a for a, r in risks.items() if r <= p.max_risk]
        hard = False
        touch: dict[float, float] = {}
        # the least risky; then (before the junction, or inside it with
        # touch_tiebreak_inside) the least likely to touch; then the faster
        outside = float(obs["ego"][_E["dist_to_entry_m"]]) > 0.0
        by_touch = outside or p.touch_tiebreak_inside
        worst = lambda x: (risks[x], touch.get(x, 0.0) if by_touch else 0.0, -x)  # noqa: E731
        if safe:
            target = min(max(safe), a_cap)
        elif min(self.last_soon_risks.values()) > p.max_risk:  # a conflict within the second
            risks = {**risks, **self.profile_risks(obs, emergency=True)}
            touch = {
                **self.profile_risks(obs, contact=True),
                **self.profile_risks(obs, emergency=True, contact=True),
            }
            best = min(risks, key=worst)
            hard = best in p.emergency_accels_mps2
            target = min(best, a_cap)
        else:
            hard_safe = []
            if p.emergency_before_entry and outside and not self._stops_before_entry(obs):
                hard_risks = self.profile_risks(obs, emergency=True)  # stop short, not in
                hard_safe = [a for a, r in hard_risks.items() if r <= p.max_risk]
            if hard_safe:
                hard = True
                target = min(max(hard_safe), a_cap)
            else:
                touch = self.profile_risks(obs, contact=True)
                target = min(min(risks, key=worst), a_cap)
        if self._stand_s >= p.creep_after_s and target <= 0.0 < a_cap:  # a standoff
            touch = touch or self.profile_risks(obs, contact=True)
            soon = self.last_contact_soon_risks
            creep = [a for a in soon if 0.0 < a <= p.creep_accel_mps2 and soon[a] <= p.max_risk]
            if creep:  # creep on while the bodies would not touch within the second
                target = min(max(creep), a_cap)
        self.last_contact_risks = touch
        a_prev = self._a_prev
        v = float(obs["ego"][_E["speed_mps"]])
        self._stand_s = self._stand_s + p.dt_s if v < STANDING_SPEED_MPS else 0.0
        if float(obs["ego"][_E["speed_mps"]]) < 0.05 and a_prev < 0.0:  # standing: no ramp back
            a_prev = 0.0
        if hard or (target < a_prev - 2.0 * p.jerk_down_mps3 * p.dt_s and target < -4.0):
            a = target
        else:  # after emergency braking, return to the comfortable range at once
            lo = a_prev - p.jerk_down_mps3 * p.dt_s
            hi = max(a_prev, min(p.accels_mps2)) + p.jerk_up_mps3 * p.dt_s
            a = float(clip_number(target, lo, hi))
            # ease off the brake while coming to a stop, as drivers do (no jerk at v = 0)
            a = max(a, -max(float(obs["ego"][_E["speed_mps"]]), 0.1) / p.stop_tau_s)
        self._a_prev = a
        return np.array([a], np.float32)


class ModelPolicy(Planner):
    """A trained policy with ``predict(obs, deterministic=True) -> (action, state)``,
    e.g. a stable-baselines3 model, or a path to a saved SB3 PPO ``.zip``."""

    name = "policy"

    def __init__(self, model=None, path: str | None = None) -> None:
        if model is None:
            if path is None:
                raise ValueError(
                    "ModelPolicy needs a model or path=PATH to a saved stable-baselines3 model"
                )
            from stable_baselines3 import PPO

            model = PPO.load(path, device="cpu")
        self.model = model

    def act(self, obs: dict) -> np.ndarray:
        a, _ = self.model.predict(obs, deterministic=True)
        return np.asarray(a, np.float32).reshape(-1)


PLANNERS: dict[str, Callable[..., Planner]] = {
    IdmPlanner.name: IdmPlanner,
    PredictionAwarePlanner.name: PredictionAwarePlanner,
    ModelPolicy.name: ModelPolicy,
}
"""name -> planner class; add your own with :func:`register_planner`."""


def register_planner(name: str, factory: Callable[..., Planner]) -> None:
    if name in PLANNERS:
        raise ValueError(f"planner {name!r} is already registered")
    PLANNERS[name] = factory


def make_planner(name: str, **kwargs) -> Planner:
    """Build a registered planner.

    Raises:
        KeyError: unknown name (the message lists the known ones).
    """
    if name not in PLANNERS:
        raise KeyError(f"unknown planner {name!r}; known: {sorted(PLANNERS)}")
    return PLANNERS[name](**kwargs)
