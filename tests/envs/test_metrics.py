"""Closed-loop metrics on hand-built trajectories, with exact values."""

from __future__ import annotations

import math

import numpy as np
import pytest

from envs import metrics as M
from envs.episode import CollisionEvent, EpisodeLog


def _log(
    speeds, limit=10.0, progress=None, route_length=100.0, yaw=None, collisions=(), termination=""
):
    n = len(speeds)
    log = EpisodeLog(scenario="t", route_length_m=route_length, termination=termination)
    prog = progress if progress is not None else np.cumsum(np.asarray(speeds) * 0.1)
    for i in range(n):
        log.append(
            0.1 * i,
            (float(prog[i]), 0.0),
            0.0 if yaw is None else float(yaw[i]),
            float(speeds[i]),
            0.0,
            float(prog[i]),
            0.0,
            math.inf,
            limit,
        )
    log.collisions.extend(collisions)
    return log


def test_ttc_head_on_exact():
    # Boxes 4 m long: the fronts touch when 30 - 4 - 20 t <= 0, at t = 1.3 s.
    ttc = M.time_to_collision_s(
        np.zeros(2),
        0.0,
        10.0,
        (4.0, 2.0),
        np.array([[30.0, 0.0]]),
        np.array([math.pi]),
        np.array([10.0]),
        np.array([4.0]),
        np.array([2.0]),
    )
    assert ttc == pytest.approx(1.3)


def test_ttc_ignores_followers_and_standing_ego():
    args = (
        np.array([[-10.0, 0.0]]),
        np.array([0.0]),
        np.array([20.0]),
        np.array([4.0]),
        np.array([2.0]),
    )
    assert M.time_to_collision_s(np.zeros(2), 0.0, 5.0, (4.0, 2.0), *args) == math.inf
    ahead = (
        np.array([[10.0, 0.0]]),
        np.array([0.0]),
        np.array([0.0]),
        np.array([4.0]),
        np.array([2.0]),
    )
    assert M.time_to_collision_s(np.zeros(2), 0.0, 0.0, (4.0, 2.0), *ahead) == math.inf
    assert M.time_to_collision_s(np.zeros(2), 0.0, 10.0, (4.0, 2.0), *ahead) < 1.0


def test_at_fault_rule():
    z = np.zeros(2)
    assert M.ego_at_fault(z, 0.0, 10.0, np.array([4.0, 0.0]), 0.1, None, None) == (True, "rear")
    assert M.ego_at_fault(z, 0.0, 10.0, np.array([-4.0, 0.0]), 0.0, None, None) == (False, "rear")
    # Crossing inside the junction: the later one to enter is at fault.
    assert M.ego_at_fault(z, 0.0, 8.0, np.array([1.0, 3.0]), -math.pi / 2, 12.0, 11.0) == (
        True,
        "crossing",
    )
    assert M.ego_at_fault(z, 0.0, 8.0, np.array([1.0, 3.0]), -math.pi / 2, 11.0, 12.0) == (
        False,
        "crossing",
    )
    assert M.ego_at_fault(z, 0.0, 8.0, np.array([3.0, 0.5]), math.pi, None, None) == (
        True,
        "frontal",
    )
    # A standing ego is never at fault.
    assert M.ego_at_fault(z, 0.0, 0.1, np.array([4.0, 0.0]), 0.0, None, None) == (False, "rear")


def test_episode_metrics_exact():
    log = _log([10.0] * 50, progress=np.linspace(0.0, 50.0, 50), termination="time_limit")
    m = M.episode_metrics(log)
    assert m["collision"] == 0.0 and m["at_fault_collision"] == 0.0
    assert m["route_progress"] == pytest.approx(0.5)
    assert m["route_completion"] == 0.0 and m["time_to_goal_s"] is None
    assert m["comfort"] == 1.0 and m["speed_limit_compliance"] == 1.0
    assert m["min_ttc_s"] is None and m["ttc_compliance"] == 1.0
    assert m["score"] == pytest.approx((5 * 1 + 5 * 0.5 + 4 * 1 + 2 * 1) / 16)


def test_collision_zeroes_score_and_speeding_costs():
    hit = CollisionEvent(1.0, "x", 0, True, "rear", "sumo")
    log = _log([10.0] * 20, collisions=[hit], progress=np.linspace(0, 80, 20))
    m = M.episode_metrics(log)
    assert (m["collision"], m["at_fault_collision"], m["score"]) == (1.0, 1.0, 0.0)
    not_fault = _log(
        [10.0] * 20,
        collisions=[CollisionEvent(1.0, "x", 0, False, "rear", "sumo")],
        progress=np.linspace(0, 80, 20),
    )
    assert M.episode_metrics(not_fault)["score"] > 0.0
    fast = _log([11.0] * 20, limit=10.0)
    assert M.speed_limit_compliance(fast) == pytest.approx(0.5)


def test_comfort_bounds():
    accel = _log(list(10.0 + 3.0 * 0.1 * np.arange(40)))  # 3 m/s^2 > 2.4
    assert M.comfort(accel) == 0.0
    assert M.comfort_values(accel)["max_lon_accel_mps2"] == pytest.approx(3.0, abs=1e-6)
    gentle = _log(list(10.0 + 1.0 * 0.1 * np.arange(40)))
    assert M.comfort(gentle) == 1.0


def test_drivable_compliance_and_progress_clip():
    log = _log([5.0] * 10, progress=np.linspace(0, 150, 10))
    assert M.route_progress(log) == 1.0
    log.offroad_m[3] = M.DRIVABLE_TOLERANCE_M + 0.01
    assert M.drivable_area_compliance(log) == 0.0
    assert M.episode_metrics(log)["score"] == 0.0


def test_aggregate_and_registry():
    rows = [
        {"collision": 1.0, "time_to_goal_s": None, "min_ttc_s": 1.0},
        {"collision": 0.0, "time_to_goal_s": 8.0, "min_ttc_s": 3.0},
        {"collision": 0.0, "time_to_goal_s": 10.0, "min_ttc_s": None},
    ]
    agg = M.aggregate(rows)
    assert agg["episodes"] == 3.0
    assert agg["collision"] == pytest.approx(1 / 3)
    assert agg["time_to_goal_s"] == pytest.approx(9.0)
    assert agg["min_ttc_s"] == pytest.approx(2.0)
    with pytest.raises(KeyError, match="known"):
        M.get_metric("nope")
