"""Intersection infractions and the CARLA-form driving score: hand-built logs with exact
values, and a policy that runs red lights in SUMO."""

from __future__ import annotations

import math

import numpy as np
import pytest

from envs import infractions as I
from envs import metrics as M
from envs.episode import CollisionEvent, EpisodeLog
from sim.conventions import DT_S, AgentClass


def _log(
    speeds,
    inside,
    front=None,
    signal=None,
    heading_error=None,
    control="traffic_light",
    route_length=100.0,
) -> EpisodeLog:
    """A straight drive along +x at 10 Hz with the given per-step junction rows."""
    n = len(speeds)
    log = EpisodeLog(scenario="t", route_length_m=route_length, junction_control=control)
    x = np.concatenate([[0.0], np.cumsum(np.asarray(speeds[:-1]) * 0.1)])
    for i in range(n):
        log.append(
            0.1 * i,
            (float(x[i]), 0.0),
            0.0,
            float(speeds[i]),
            0.0,
            float(x[i]),
            0.0,
            math.inf,
            10.0,
            bool(inside[i]),
            float(front[i]) if front is not None else 10.0,
            signal[i] if signal is not None else "",
            float(heading_error[i]) if heading_error is not None else 0.0,
        )
    return log


def test_red_light_counts_entries_on_red_only():
    inside = [0, 0, 0, 1, 1, 0]
    assert I.red_light(_log([5] * 6, inside, signal=["G", "y", "r", "", "", ""])) == 1.0
    assert I.red_light(_log([5] * 6, inside, signal=["r", "r", "y", "", "", ""])) == 0.0
    assert I.red_light(_log([5] * 6, inside, signal=["r", "r", "u", "", "", ""])) == 1.0
    assert I.red_light(_log([5] * 6, [0] * 6, signal=["r"] * 6)) == 0.0  # never entered


def test_stop_sign_needs_a_stop_in_the_zone_at_an_all_way_stop():
    inside = [0, 0, 0, 0, 1, 1]
    front = [9.0, 6.0, 3.0, 0.5, -1.0, -2.0]
    rolled = _log([5, 4, 3, 2, 2, 2], inside, front=front, control="allway_stop")
    assert I.stop_sign(rolled) == 1.0
    stopped = _log([5, 2, 0.05, 1, 2, 2], inside, front=front, control="allway_stop")
    assert I.stop_sign(stopped) == 0.0
    # A stop farther back than STOP_ZONE_M (queued behind someone) does not count.
    far = [I.STOP_ZONE_M + 5, 6.0, 3.0, 0.5, -1.0, -2.0]
    queued = _log([0.0, 4, 3, 2, 2, 2], inside, front=far, control="allway_stop")
    assert I.stop_sign(queued) == 1.0
    # No stop signs at a signalised junction.
    assert I.stop_sign(_log([5, 4, 3, 2, 2, 2], inside, front=front)) == 0.0


def test_junction_blocking_threshold_in_seconds():
    steps = int(I.JUNCTION_BLOCK_TIME_S / DT_S)
    speeds = [5.0] + [0.0] * (steps + 1) + [5.0]
    inside = [1] * len(speeds)
    assert I.junction_blocking(_log(speeds, inside)) == 1.0
    short = [5.0] + [0.0] * steps + [5.0]  # exactly the threshold: not blocking
    assert I.junction_blocking(_log(short, [1] * len(short))) == 0.0
    outside = _log(speeds, [0] * len(speeds))  # standing before the junction is fine
    assert I.junction_blocking(outside) == 0.0


def test_wrong_way_distance_and_tolerance():
    speeds = [10.0] * 5  # 1 m per step
    err = [0.0, math.pi, math.pi, 0.0, 0.0]
    log = _log(speeds, [0] * 5, heading_error=err)
    assert I.wrong_way_m(log) == pytest.approx(2.0)
    assert I.wrong_way(log) == 1.0
    slight = _log(speeds, [0] * 5, heading_error=[0.0, I.WRONG_WAY_ANGLE_RAD - 0.01, 0, 0, 0])
    assert I.wrong_way_m(slight) == 0.0 and I.wrong_way(slight) == 0.0


def test_driving_score_uses_the_leaderboard_coefficients():
    inside = [0, 0, 1, 1]
    log = _log([5] * 4, inside, signal=["r", "r", "", ""], route_length=100.0)
    log.progress_m[-1] = 50.0  # half the route
    assert I.infraction_penalty(log) == pytest.approx(0.70)
    assert M.driving_score(log) == pytest.approx(0.5 * 0.70)
    log.collisions.append(CollisionEvent(0.3, "p", int(AgentClass.PEDESTRIAN), False, "x", "sumo"))
    assert M.driving_score(log) == pytest.approx(0.5 * 0.70 * 0.50)
    log.collisions[0] = CollisionEvent(0.3, "c", int(AgentClass.BICYCLE), False, "x", "sumo")
    assert M.driving_score(log) == pytest.approx(0.5 * 0.70 * 0.60)
    stop = _log([5] * 4, inside, front=[5, 3, -1, -2], control="allway_stop")
    assert I.infraction_penalty(stop) == pytest.approx(0.80)


def test_infractions_are_registered_metrics_and_unknown_names_are_listed():
    row = M.episode_metrics(_log([5] * 4, [0, 0, 1, 1], signal=["r", "r", "", ""]))
    assert row["red_light"] == 1.0 and row["stop_sign"] == 0.0 and "driving_score" in row
    with pytest.raises(KeyError, match="unknown metric 'red_lights'.*'red_light'"):
        M.get_metric("red_lights")


@pytest.mark.sumo
def test_a_policy_that_runs_red_lights_is_flagged_and_idm_is_not(tmp_path_factory):
    import gymnasium as gym

    import envs  # noqa: F401 - registers the ids
    from envs.planners import make_planner
    from envs.scenario_source import resolve_scenario

    root = str(resolve_scenario("urban-4way-signal", tmp_path_factory.mktemp("sig")).root)
    env = gym.make(
        "drogon_sim/Intersection-v0",
        config={"scenario": root, "warmup_s": (4.0, 6.0), "time_limit_s": 15.0},
    )
    counts = {"throttle": 0.0, "idm": 0.0}
    try:
        for seed in range(6):
            for name in counts:
                planner = make_planner("idm")
                obs, _ = env.reset(seed=seed)
                while True:
                    a = planner.act(obs) if name == "idm" else np.array([3.0], np.float32)
                    obs, _, term, trunc, info = env.step(a)
                    if term or trunc:
                        break
                counts[name] += info["metrics"]["red_light"]
                assert info["episode_log"].junction_control == "traffic_light"
    finally:
        env.close()
    assert counts["throttle"] >= 1 and counts["idm"] == 0
