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
