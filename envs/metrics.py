"""Closed-loop metrics, after nuPlan and Waymax (a registry: name -> function).

Each metric is one small function of an :class:`envs.episode.EpisodeLog`; its
thresholds are named constants with their units. :func:`episode_metrics` runs
all of them, :func:`aggregate` summarizes many episodes.

Definitions:

* ``collision``: the ego's box touched another agent's (SUMO's report or the
  env's box-overlap test).
* ``at_fault_collision``: a collision the ego is to blame for
  (:func:`ego_at_fault`): not when the ego was standing still; in a same-direction
  collision only when the other agent was in front (the ego rear-ended it); in a
  crossing/frontal collision when the ego entered the junction after the other
  agent (the one inside first had the right of way) or when the ego hit the other
  agent outside the junction while the other was not in it either.
* ``drivable_area_compliance``: 1 when no ego corner was ever more than
  :data:`DRIVABLE_TOLERANCE_M` outside the drivable area (nuPlan: 0.3 m).
* ``route_progress``: arc length driven along the route / route length, in [0, 1].
* ``route_completion``: 1 when the ego reached its goal.
* ``time_to_goal_s``: seconds from the start to arrival (None if it never arrived).
* ``min_ttc_s``: the smallest time to collision (:func:`time_to_collision_s`)
  over the episode; ``ttc_compliance`` is 1 when it stayed above
  :data:`TTC_THRESHOLD_S` (nuPlan: 0.95 s).
* ``comfort``: 1 when longitudinal acceleration and jerk, lateral acceleration
  and yaw rate stayed within nuPlan's bounds (constants below), computed from
  the 10 Hz track smoothed over :data:`COMFORT_SMOOTHING_STEPS` steps.
* ``speed_limit_compliance``: 1 - mean over-speed / :data:`OVERSPEED_SCALE_MPS`,
  clipped to [0, 1].
* ``score``: nuPlan-like: (no at-fault collision) x (drivable-area compliance) x
  (making progress: route_progress >= :data:`MIN_PROGRESS_RATIO`) x the weighted
  mean of ttc_compliance (5), route_progress (5), speed_limit_compliance (4) and
  comfort (2).
* ``red_light``, ``stop_sign``, ``junction_blocking``, ``wrong_way``,
  ``wrong_way_m``, ``infraction_penalty``: intersection infractions
  (:mod:`envs.infractions`).
* ``driving_score``: the CARLA Leaderboard's form, route_progress x
  infraction_penalty (collisions 0.50 pedestrian / 0.60 vehicle, red light 0.70,
  stop sign 0.80 per infraction), in [0, 1].

Every metric, with its units and thresholds, is defined on
``docs/closed_loop_metrics.md``.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from envs import infractions as I
from envs.episode import EpisodeLog
from envs.geometry import box_corners, boxes_overlap_pairs
from sim.conventions import DT_S

# ----------------------------------------------------------------------- thresholds
DRIVABLE_TOLERANCE_M = 0.3
"""A corner farther than this outside the drivable area is a violation (m)."""
TTC_THRESHOLD_S = 0.95
"""Time to collision below this fails ``ttc_compliance`` (s)."""
TTC_HORIZON_S = 3.0
"""Constant-velocity look-ahead of the time-to-collision test (s)."""
TTC_STEP_S = 0.1
"""Time step of that look-ahead (s)."""
STOPPED_SPEED_MPS = 0.5
"""Below this the ego counts as standing still (no fault, no TTC) (m/s)."""
SAME_DIRECTION_RAD = math.radians(45.0)
"""Headings closer than this make a collision a same-direction ("rear") one."""
MAX_LON_ACCEL_MPS2 = 2.40
MIN_LON_ACCEL_MPS2 = -4.05
MAX_ABS_LAT_ACCEL_MPS2 = 4.89
MAX_ABS_YAW_RATE_RADPS = 0.95
MAX_ABS_LON_JERK_MPS3 = 4.13
"""nuPlan's comfort bounds (m/s^2, rad/s, m/s^3)."""
COMFORT_SMOOTHING_STEPS = 5
"""Moving-average window (10 Hz steps) before differentiating for comfort."""
OVERSPEED_SCALE_MPS = 2.0
"""Mean over-speed at which speed-limit compliance reaches 0 (m/s)."""
MIN_PROGRESS_RATIO = 0.2
"""Below this route progress the score's 'making progress' factor is 0."""
SCORE_WEIGHTS = {
    "ttc_compliance": 5.0,
    "route_progress": 5.0,
    "speed_limit_compliance": 4.0,
    "comfort": 2.0,
}


# ----------------------------------------------------------------------- per-step tests
def time_to_collision_s(
    ego_xy_m: np.ndarray,
    ego_yaw_rad: float,
    ego_speed_mps: float,
    ego_size_m: tuple[float, float],
    xy_m: np.ndarray,
    yaw_rad: np.ndarray,
    speed_mps: np.ndarray,
    length_m: np.ndarray,
    width_m: np.ndarray,
    horizon_s: float = TTC_HORIZON_S,
    step_s: float = TTC_STEP_S,
) -> float:
    """Time until the ego and an agent would touch if all kept their velocity.

    The oriented boxes are moved on with constant velocity every ``step_s`` and
    tested for overlap. As in nuPlan, there is no TTC while the ego stands still,
    and agents behind the ego driving the same way (which would rear-end it) are
    ignored.

    Args:
        ego_xy_m: ``(2,)`` ego centre; ego_yaw_rad, ego_speed_mps: its heading and speed.
        ego_size_m: (length, width).
        xy_m: ``(A, 2)`` agent centres; yaw_rad, speed_mps, length_m, width_m: ``(A,)``.

    Returns:
        Seconds (0 if touching now), ``inf`` if no contact within ``horizon_s``.
    """
    if ego_speed_mps < STOPPED_SPEED_MPS or len(xy_m) == 0:
        return math.inf
    xy = np.asarray(xy_m, np.float64).reshape(-1, 2)
    v_all = np.asarray(speed_mps, np.float64)
    c, s = math.cos(ego_yaw_rad), math.sin(ego_yaw_rad)
    rx, ry = xy[:, 0] - ego_xy_m[0], xy[:, 1] - ego_xy_m[1]
    # Cheap bound first: nothing farther than both can drive in the horizon, plus sizes.
    reach = (
        (ego_speed_mps + v_all) * horizon_s
        + 0.5 * (ego_size_m[0] + np.asarray(length_m))
        + 0.5 * (ego_size_m[1] + np.asarray(width_m))
    )
    cand = np.flatnonzero(rx * rx + ry * ry <= reach * reach)
    if cand.size == 0:
        return math.inf
    yaw = np.asarray(yaw_rad, np.float64)
    keep = np.zeros(len(xy), bool)
    rxc, ryc, yc, vc = rx[cand], ry[cand], yaw[cand], v_all[cand]
    ahead = rxc * c + ryc * s
    dyaw = np.abs((yc - ego_yaw_rad + np.pi) % (2 * np.pi) - np.pi)
    # Closest approach of the centres within the horizon.
    wx, wy = vc * np.cos(yc) - ego_speed_mps * c, vc * np.sin(yc) - ego_speed_mps * s
    ww = np.maximum(wx * wx + wy * wy, 1e-12)
    tc = np.clip(-(rxc * wx + ryc * wy) / ww, 0.0, horizon_s)
    closest = np.hypot(rxc + wx * tc, ryc + wy * tc)
    ok = ~((ahead < 0) & (dyaw < SAME_DIRECTION_RAD))
    ok &= closest <= 0.5 * (ego_size_m[0] + np.asarray(length_m)[cand]) + 0.5 * (
        ego_size_m[1] + np.asarray(width_m)[cand]
    )
    keep[cand[ok]] = True
    if not keep.any():
        return math.inf
    xy, yaw = xy[keep], yaw[keep]
    v = v_all[keep]
    t = np.arange(0.0, horizon_s + 1e-9, step_s)  # (T,)
    ego_xy = np.asarray(ego_xy_m, np.float64) + t[:, None] * ego_speed_mps * np.array(
        [c, s]
    )  # (T, 2)
    ego_box = box_corners(
        ego_xy, np.full(len(t), ego_yaw_rad), ego_size_m[0], ego_size_m[1]
    )  # (T, 4, 2)
    d = np.stack([np.cos(yaw), np.sin(yaw)], -1)  # (A, 2)
    ag_xy = xy[:, None] + t[None, :, None] * (v[:, None] * d)[:, None]  # (A, T, 2)
    ag_box = box_corners(
        ag_xy,
        np.repeat(yaw[:, None], len(t), 1),
        np.asarray(length_m, np.float64)[keep][:, None],
        np.asarray(width_m, np.float64)[keep][:, None],
    )  # (A, T, 4, 2)
    hit = boxes_overlap_pairs(ego_box[None], ag_box).any(axis=0)  # (T,)
    return float(t[np.argmax(hit)]) if hit.any() else math.inf


def ego_at_fault(
    ego_xy_m: np.ndarray,
    ego_yaw_rad: float,
    ego_speed_mps: float,
    other_xy_m: np.ndarray,
    other_yaw_rad: float,
    ego_entry_time_s: float | None,
    other_entry_time_s: float | None,
) -> tuple[bool, str]:
    """Whether the ego is at fault for a collision, and the collision kind.

    Rule (see the module docstring): not at fault when standing still; same
    direction (headings within :data:`SAME_DIRECTION_RAD`): at fault iff the other is
    in front; otherwise ("crossing" or "frontal"): at fault iff the ego entered the
    junction after the other, or was not in it while the other was not either.

    Args:
        ego_entry_time_s, other_entry_time_s: when each first entered the junction
            (None: not (yet) in it).
    """
    dyaw = abs((other_yaw_rad - ego_yaw_rad + math.pi) % (2 * math.pi) - math.pi)
    rel = np.asarray(other_xy_m, np.float64) - np.asarray(ego_xy_m, np.float64)
    ahead = rel[0] * math.cos(ego_yaw_rad) + rel[1] * math.sin(ego_yaw_rad)
    if dyaw < SAME_DIRECTION_RAD:
        kind = "rear"
        fault = ahead > 0
    else:
        kind = "frontal" if dyaw > math.pi - SAME_DIRECTION_RAD else "crossing"
        if ego_entry_time_s is None:
            fault = other_entry_time_s is None
        elif other_entry_time_s is None:
            fault = False
        else:
            fault = ego_entry_time_s >= other_entry_time_s
    if ego_speed_mps < STOPPED_SPEED_MPS:
        fault = False
    return bool(fault), kind


# ----------------------------------------------------------------------- episode metrics
def _smooth(x: np.ndarray, k: int = COMFORT_SMOOTHING_STEPS) -> np.ndarray:
    if len(x) < k:
        return x
    pad = np.pad(x, (k // 2, k - 1 - k // 2), mode="edge")
    return np.convolve(pad, np.ones(k) / k, mode="valid")


def collision(log: EpisodeLog) -> float:
    return float(bool(log.collisions))


def at_fault_collision(log: EpisodeLog) -> float:
    return float(any(c.at_fault for c in log.collisions))


def drivable_area_compliance(log: EpisodeLog) -> float:
    off = np.asarray(log.offroad_m, np.float64)
    return float(not (off > DRIVABLE_TOLERANCE_M).any())


def route_progress(log: EpisodeLog) -> float:
    if not log.progress_m or log.route_length_m <= 0:
        return 0.0
    return float(np.clip(max(log.progress_m) / log.route_length_m, 0.0, 1.0))


def route_completion(log: EpisodeLog) -> float:
    return float(log.termination == "arrived")


def time_to_goal_s(log: EpisodeLog) -> float | None:
    return log.arrival_time_s


def min_ttc_s(log: EpisodeLog) -> float:
    return float(min(log.ttc_s)) if log.ttc_s else math.inf


def ttc_compliance(log: EpisodeLog) -> float:
    return float(min_ttc_s(log) > TTC_THRESHOLD_S)


def comfort_values(log: EpisodeLog) -> dict[str, float]:
    """Extreme values of the comfort quantities (units as the bounds)."""
    a = log.arrays()
    if len(a["t_s"]) < 3:
        return {
            "max_lon_accel_mps2": 0.0,
            "min_lon_accel_mps2": 0.0,
            "max_abs_lat_accel_mps2": 0.0,
            "max_abs_yaw_rate_radps": 0.0,
            "max_abs_lon_jerk_mps3": 0.0,
        }
    v = _smooth(a["speed_mps"])
    lon = np.gradient(v, DT_S)
    jerk = np.gradient(_smooth(lon), DT_S)
    yaw = np.unwrap(a["yaw_rad"])
    yaw_rate = np.gradient(_smooth(yaw), DT_S)
    lat = v * yaw_rate
    return {
        "max_lon_accel_mps2": float(lon.max()),
        "min_lon_accel_mps2": float(lon.min()),
        "max_abs_lat_accel_mps2": float(np.abs(lat).max()),
        "max_abs_yaw_rate_radps": float(np.abs(yaw_rate).max()),
        "max_abs_lon_jerk_mps3": float(np.abs(jerk).max()),
    }


def comfort(log: EpisodeLog) -> float:
    c = comfort_values(log)
    ok = (
        c["max_lon_accel_mps2"] <= MAX_LON_ACCEL_MPS2
        and c["min_lon_accel_mps2"] >= MIN_LON_ACCEL_MPS2
        and c["max_abs_lat_accel_mps2"] <= MAX_ABS_LAT_ACCEL_MPS2
        and c["max_abs_yaw_rate_radps"] <= MAX_ABS_YAW_RATE_RADPS
        and c["max_abs_lon_jerk_mps3"] <= MAX_ABS_LON_JERK_MPS3
    )
    return float(ok)


def speed_limit_compliance(log: EpisodeLog) -> float:
    if not log.speed_mps:
        return 1.0
    over = np.maximum(np.asarray(log.speed_mps) - np.asarray(log.speed_limit_mps), 0.0)
    return float(np.clip(1.0 - over.mean() / OVERSPEED_SCALE_MPS, 0.0, 1.0))


def score(log: EpisodeLog) -> float:
    mult = (
        (1.0 - at_fault_collision(log))
        * drivable_area_compliance(log)
        * float(route_progress(log) >= MIN_PROGRESS_RATIO)
    )
    parts = {
        "ttc_compliance": ttc_compliance(log),
        "route_progress": route_progress(log),
        "speed_limit_compliance": speed_limit_compliance(log),
        "comfort": comfort(log),
    }
    w = SCORE_WEIGHTS
    return float(mult * sum(w[k] * parts[k] for k in w) / sum(w.values()))


def driving_score(log: EpisodeLog) -> float:
    """CARLA Leaderboard driving score of one route: completion x infraction penalty."""
    return float(route_progress(log) * I.infraction_penalty(log))


METRICS: dict[str, Callable[[EpisodeLog], float | None]] = {
    "collision": collision,
    "at_fault_collision": at_fault_collision,
    "drivable_area_compliance": drivable_area_compliance,
    "route_progress": route_progress,
    "route_completion": route_completion,
    "time_to_goal_s": time_to_goal_s,
    "min_ttc_s": min_ttc_s,
    "ttc_compliance": ttc_compliance,
    "comfort": comfort,
    "speed_limit_compliance": speed_limit_compliance,
    "score": score,
    **I.INFRACTIONS,
    "driving_score": driving_score,
}
"""Registered episode metrics; add your own with :func:`register_metric`."""


def register_metric(name: str, fn: Callable[[EpisodeLog], float | None]) -> None:
    if name in METRICS:
        raise ValueError(f"metric {name!r} is already registered")
    METRICS[name] = fn


def get_metric(name: str) -> Callable[[EpisodeLog], float | None]:
    """The registered metric ``name``.

    Raises:
        KeyError: an unknown name (the message lists the known ones).
    """
    if name not in METRICS:
        raise KeyError(f"unknown metric {name!r}; known: {sorted(METRICS)}")
    return METRICS[name]


def episode_metrics(log: EpisodeLog, names: list[str] | None = None) -> dict[str, float | None]:
    """All (or the named) metrics of one episode. ``inf`` TTC is reported as None."""
    out: dict[str, float | None] = {}
    for n in names or list(METRICS):
        v = get_metric(n)(log)
        out[n] = None if v is None or (isinstance(v, float) and math.isinf(v)) else v
    return out


def aggregate(rows: list[dict[str, float | None]]) -> dict[str, float | None]:
    """Mean of every metric over episodes (None values skipped), plus ``episodes``.

    ``min_ttc_s`` is summarized by its median (episodes without any TTC skipped);
    rates (collision, completion, ...) are means of 0/1 values.
    """
    out: dict[str, float | None] = {"episodes": float(len(rows))}
    keys = sorted({k for r in rows for k in r})
    for k in keys:
        vals = [r[k] for r in rows if isinstance(r.get(k), int | float) and r.get(k) is not None]
        if not vals:
            out[k] = None
        elif k == "min_ttc_s":
            out[k] = float(np.median(vals))
        else:
            out[k] = float(np.mean(vals))
    return out
