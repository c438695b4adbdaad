"""Intersection infractions of one episode, and CARLA Leaderboard penalty coefficients.

Each infraction is one small function of an :class:`envs.episode.EpisodeLog` whose
thresholds are named constants with their units; :data:`INFRACTIONS` registers them
(:mod:`envs.metrics` adds them to its registry). Definitions, with units, are on
``docs/closed_loop_metrics.md``.

* ``red_light``: times the ego's front crossed the stop line into the junction
  while the traffic-light link it was approaching showed red (SUMO ``r``, ``R``,
  or red-yellow ``u``) at the last step before the crossing.
* ``stop_sign``: at an all-way stop, times the ego entered the junction without
  having stood (speed below :data:`STOP_SPEED_MPS`) with its front within
  :data:`STOP_ZONE_M` before the stop line since it last entered.
* ``junction_blocking``: times the ego stood still (below
  :data:`BLOCK_SPEED_MPS`) inside the junction for longer than
  :data:`JUNCTION_BLOCK_TIME_S` at a stretch.
* ``wrong_way``: 1 when the ego drove more than :data:`WRONG_WAY_TOLERANCE_M`
  with its heading more than :data:`WRONG_WAY_ANGLE_RAD` away from the direction
  of the lane SUMO placed it on; ``wrong_way_m`` is that distance.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from envs.episode import EpisodeLog
from sim.conventions import DT_S, AgentClass

# ----------------------------------------------------------------------- thresholds
RED_STATES = frozenset("rRu")
"""SUMO link states that forbid entering: red, red (major), red-yellow."""
STOP_SPEED_MPS = 0.1
"""Below this the ego has come to a stop (m/s); CARLA's ``RunningStopTest.SPEED_THRESHOLD``."""
STOP_ZONE_M = 8.0
"""A stop counts when the ego's front is at most this far before the stop line (m).
IDM-like planners stand a minimum gap (about 2 m) plus a margin short of the line."""
STOP_CONTROLS = frozenset({"allway_stop"})
"""SUMO junction types whose every approach has a stop sign."""
BLOCK_SPEED_MPS = 0.5
"""Below this the ego stands still for the blocking test (m/s)."""
JUNCTION_BLOCK_TIME_S = 5.0
"""Standing inside the junction longer than this blocks it (s)."""
WRONG_WAY_ANGLE_RAD = math.radians(120.0)
"""Heading error beyond which the ego drives against its lane (rad); CARLA's
``WrongLaneTest.MAX_ALLOWED_ANGLE`` (120 deg)."""
WRONG_WAY_TOLERANCE_M = 1.0
"""Wrong-way distance up to this is not an infraction (m)."""

# CARLA Leaderboard, leaderboard/utils/statistics_manager.py, PENALTY_VALUE_DICT
# (github.com/carla-simulator/leaderboard at aec81319de6bec57372f25aa94083c9ab0bd4223).
PENALTY_COLLISION_PEDESTRIAN = 0.50
PENALTY_COLLISION_VEHICLE = 0.60
PENALTY_COLLISION_STATIC = 0.65
PENALTY_RED_LIGHT = 0.70
PENALTY_STOP_SIGN = 0.80
"""Multiplicative penalty per infraction (dimensionless)."""
PEDESTRIAN_CLASSES = frozenset({int(AgentClass.PEDESTRIAN), int(AgentClass.ANIMAL)})
"""Agent classes whose collisions take the pedestrian penalty (all others: vehicle)."""


# ----------------------------------------------------------------------- helpers
def junction_entries(log: EpisodeLog) -> np.ndarray:
    """Step indices at which the ego's front crossed into the junction (``(E,)`` int)."""
    inside = np.asarray(log.in_junction, bool)
    if inside.size < 2:
        return np.zeros(0, np.int64)
    return np.flatnonzero(inside[1:] & ~inside[:-1]) + 1


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """``[start, end)`` index ranges where ``mask`` is True."""
    m = np.concatenate([[False], np.asarray(mask, bool), [False]])
    d = np.diff(m.astype(np.int8))
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1), strict=True))


# ----------------------------------------------------------------------- infractions
def red_light(log: EpisodeLog) -> float:
    """Count of junction entries on red."""
    n = 0
    for i in junction_entries(log):
        if i - 1 < len(log.signal) and log.signal[i - 1] in RED_STATES:
            n += 1
    return float(n)


def stop_sign(log: EpisodeLog) -> float:
    """Count of entries into an all-way stop without a stop in the stop zone first."""
    if log.junction_control not in STOP_CONTROLS:
        return 0.0
    v = np.asarray(log.speed_mps, np.float64)
    d = np.asarray(log.front_to_entry_m, np.float64)
    inside = np.asarray(log.in_junction, bool)
    stopped = (v < STOP_SPEED_MPS) & (d >= -0.5) & (d <= STOP_ZONE_M) & ~inside
    n, last = 0, 0
    for i in junction_entries(log):
        if not stopped[last:i].any():
            n += 1
        last = i
    return float(n)


def junction_blocking(log: EpisodeLog) -> float:
    """Count of stretches standing inside the junction longer than the threshold."""
    v = np.asarray(log.speed_mps, np.float64)
    inside = np.asarray(log.in_junction, bool)
    if v.size == 0 or inside.size != v.size:
        return 0.0
    long = [b - a for a, b in _runs(inside & (v < BLOCK_SPEED_MPS))]
    return float(sum(1 for k in long if k * DT_S > JUNCTION_BLOCK_TIME_S + 1e-9))


def wrong_way_m(log: EpisodeLog) -> float:
    """Distance driven against the lane's direction (m)."""
    err = np.asarray(log.heading_error_rad, np.float64)
    xy = np.asarray(log.xy_m, np.float64).reshape(-1, 2)
    if len(err) < 2 or len(xy) != len(err):
        return 0.0
    step = np.hypot(*np.diff(xy, axis=0).T)  # (T-1,)
    bad = err[1:] > WRONG_WAY_ANGLE_RAD
    return float(step[bad].sum())


def wrong_way(log: EpisodeLog) -> float:
    """1 when the wrong-way distance exceeds :data:`WRONG_WAY_TOLERANCE_M`."""
    return float(wrong_way_m(log) > WRONG_WAY_TOLERANCE_M)


def infraction_penalty(log: EpisodeLog) -> float:
    """The Leaderboard's infraction penalty: the product of one coefficient per
    infraction (collisions by the other agent's class, red lights, stop signs)."""
    p = 1.0
    for c in log.collisions:
        p *= (
            PENALTY_COLLISION_PEDESTRIAN
            if c.other_class in PEDESTRIAN_CLASSES
            else PENALTY_COLLISION_VEHICLE
        )
    p *= PENALTY_RED_LIGHT ** red_light(log)
    p *= PENALTY_STOP_SIGN ** stop_sign(log)
    return float(p)


INFRACTIONS: dict[str, Callable[[EpisodeLog], float]] = {
    "red_light": red_light,
    "stop_sign": stop_sign,
    "junction_blocking": junction_blocking,
    "wrong_way": wrong_way,
    "wrong_way_m": wrong_way_m,
    "infraction_penalty": infraction_penalty,
}
"""Infraction metrics (counts per episode unless said otherwise)."""
