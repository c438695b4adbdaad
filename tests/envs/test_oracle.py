"""The oracle's futures are what SUMO then does (deterministic drivers)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import envs  # noqa: F401
from envs.oracle import OraclePredictor

pytestmark = pytest.mark.sumo


def test_oracle_equals_the_real_continuation(deterministic_scenario_dir):
    env = gym.make(
        "drogon_sim/Intersection-v0",
        config={
            "scenario": deterministic_scenario_dir,
            "warmup_s": (20.0, 20.0),
            "time_limit_s": 30.0,
        },
    )
    try:
        env.reset(seed=21)
        u = env.unwrapped
        ids = u.observed_ids
        assert len(ids) >= 2
        t_before = u.sim.time_s
        pred = OraclePredictor().predict(u, ids, 2, 20)
        assert u.sim.time_s == pytest.approx(t_before)  # restored
        assert pred.valid.all() and np.allclose(pred.weights, 0.5)
        np.testing.assert_allclose(pred.intention.sum(1), 1.0)
        real = np.zeros((len(ids), 20, 2))
        seen = np.zeros((len(ids), 20), bool)
        for t in range(20):
            # acceleration 0 keeps the ego's speed, as the oracle assumed
            _, _, term, trunc, _ = env.step(np.array([0.0], np.float32))
            ag = u.agents
            for i, vid in enumerate(ids):
                if vid in ag.ids:
                    real[i, t] = ag.xy_m[ag.ids.index(vid)]
                    seen[i, t] = True
            if term or trunc:
                break
        k = seen.sum()
        assert k > 10
        np.testing.assert_allclose(pred.xy_m[:, 0][seen], real[seen], atol=1e-6)
        np.testing.assert_allclose(pred.xy_m[:, 1][seen], real[seen], atol=1e-6)
    finally:
        env.close()


def _drive(env, steps: int, seed: int) -> tuple[list, dict, int]:
    """IDM drives ``steps`` steps (it reads no prediction, so the ego drives the same
    whatever the predictor); the ids SUMO holds and every agent's centre per step, and
    how often a pedestrian was among the agents observed (those predicted)."""
    from envs.planners import make_planner

    pl = make_planner("idm")
    obs, _ = env.reset(seed=seed)
    pl.reset()
    u = env.unwrapped
    held, where, walkers = [], {}, 0
    for t in range(steps):
        obs, _, term, trunc, _ = env.step(pl.act(obs))
        walkers += sum(v.startswith("p_") for v in u.observed_ids)
        held.append(sorted(u.sim.api.vehicle.getIDList()) + sorted(u.sim.api.person.getIDList()))
        for vid, xy in zip(u.agents.ids, u.agents.xy_m, strict=True):
            where[(vid, t)] = tuple(xy)
        if term or trunc:
            break
    return held, where, walkers


@pytest.fixture(scope="module")
def urban_dir(tmp_path_factory) -> str:
    """``urban-4way-signal``: flows, person flows, a signal."""
    from envs.scenario_source import resolve_scenario

    return str(resolve_scenario("urban-4way-signal", tmp_path_factory.mktemp("urban")).root)


def test_the_oracle_leaves_the_traffic_alone(urban_dir):
    """Predicting every half second changes nothing in the simulation the ego drives in:
    the same agents, at the same places, as without any predictor (SUMO with driver
    imperfection, flows and person flows, where loading a state back loses agents), and
    every agent asked for, pedestrians too, is in the look-ahead."""
    from envs.wrappers import PredictionObservation

    runs = {}
    for predictor in ("none", "oracle"):
        env = PredictionObservation(
            gym.make(
                "drogon_sim/Intersection-v0",
                config={"scenario": urban_dir, "warmup_s": (10.0, 10.0), "time_limit_s": 30.0},
            ),
            predictor,
            replan_hz=2.0,
            num_samples=2,
        )
        try:
            runs[predictor] = _drive(env, 150, seed=10)  # pedestrians in view
            if predictor == "oracle":
                assert env.predictor.calls >= 15
                assert env.predictor.lost == 0  # nobody handed over to Const-Vel
        finally:
            env.close()
    (held_a, where_a, walkers), (held_b, where_b, _) = runs["none"], runs["oracle"]
    assert len(held_a) == len(held_b) > 60
    assert walkers > 5  # the oracle was asked about pedestrians
    assert held_a == held_b
    assert where_a == where_b


def test_closing_the_oracle_ends_its_shadow(deterministic_scenario_dir):
    env = gym.make(
        "drogon_sim/Intersection-v0",
        config={"scenario": deterministic_scenario_dir, "warmup_s": (10.0, 10.0)},
    )
    try:
        env.reset(seed=2)
        u = env.unwrapped
        oracle = OraclePredictor()
        oracle.predict(u, u.observed_ids, 1, 5)
        shadow = oracle._shadow
        assert shadow is not None and shadow.running
        oracle.close()
        assert not shadow.running
        pred = oracle.predict(u, u.observed_ids, 1, 5)  # starts another
        assert pred.valid.any() and oracle._shadow.running
        oracle.close()
    finally:
        env.close()


def test_an_agent_the_state_lacks_gets_const_vel(deterministic_scenario_dir):
    """An agent the loaded state does not hold (the shadow reports it unseen) gets
    Const-Vel's future, valid, and is counted; the others keep the look-ahead's."""
    from envs.prediction import const_vel_prediction

    env = gym.make(
        "drogon_sim/Intersection-v0",
        config={"scenario": deterministic_scenario_dir, "warmup_s": (20.0, 20.0)},
    )
    oracle = OraclePredictor()
    try:
        env.reset(seed=21)
        u = env.unwrapped
        ids = u.observed_ids
        assert len(ids) >= 2
        shadow = oracle._shadow_of(u.sim)
        real = shadow.look_ahead

        def drops_first(*a, **kw):  # as if the state lacked the first agent
            xy, seen = real(*a, **kw)
            xy[0], seen[0] = 0.0, False
            return xy, seen

        shadow.look_ahead = drops_first
        pred = oracle.predict(u, ids, 2, 10)
        cv = const_vel_prediction(u, ids, 2, 10)
        assert oracle.lost == 1 and pred.valid.all()
        np.testing.assert_array_equal(pred.xy_m[0], cv.xy_m[0])
        assert not np.array_equal(pred.xy_m[1:], cv.xy_m[1:])  # the look-ahead's own
    finally:
        oracle.close()
        env.close()
