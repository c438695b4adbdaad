"""The highway-env adapter: same observation, planners and predictors as the SUMO env."""

from __future__ import annotations

import numpy as np
import pytest

from envs.highway import HighwayIntersectionEnv, make_highway_env
from envs.planners import make_planner


def test_adapter_runs_planners_with_predictions():
    env = make_highway_env(
        "const-vel", config={"time_limit_s": 6.0}, num_samples=2, horizon_steps=20
    )
    try:
        obs, _ = env.reset(seed=0)
        assert env.observation_space.contains(obs)
        assert obs["ego"][0] == pytest.approx(env.unwrapped._u.vehicle.speed)
        assert obs["path"].shape == (32, 2) and abs(obs["path"][0]).max() < 1.0  # starts at the ego
        planner = make_planner("prediction")
        info = {}
        for _ in range(80):
            obs, _, term, trunc, info = env.step(planner.act(obs))
            if term or trunc:
                break
        assert term or trunc
        assert set(info["metrics"]) >= {"collision", "route_progress", "score"}
        assert info["metrics"]["route_progress"] > 0.1 or info["termination"] == "collision"
    finally:
        env.close()


def test_acceleration_is_followed_and_seeding():
    env = HighwayIntersectionEnv({"time_limit_s": 5.0})
    try:
        a, _ = env.reset(seed=3)
        b, _ = env.reset(seed=3)
        np.testing.assert_array_equal(a["agents"], b["agents"])
        v0 = float(a["ego"][0])
        obs, *_ = env.step(np.array([-2.0], np.float32))
        assert float(obs["ego"][0]) == pytest.approx(v0 - 0.2, abs=0.05)
        with pytest.raises(ValueError, match="not finite"):
            env.step(np.array([np.nan], np.float32))
    finally:
        env.close()
    with pytest.raises(ValueError, match="oracle"):
        make_highway_env("oracle")
