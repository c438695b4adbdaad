"""End-to-end: async vector envs and a short stable-baselines3 PPO run (slow)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import envs  # noqa: F401

pytestmark = [pytest.mark.sumo, pytest.mark.slow]


def test_make_vec_async(scenario_dir):
    venv = gym.make_vec(
        "drogon_sim/Intersection-v0",
        num_envs=2,
        vectorization_mode="async",
        config={"scenario": scenario_dir, "warmup_s": (4.0, 6.0), "time_limit_s": 3.0},
    )
    try:
        obs, _ = venv.reset(seed=[1, 2])
        assert obs["agents"].shape[0] == 2
        assert not np.array_equal(obs["path"][0], obs["path"][1]) or not np.array_equal(
            obs["ego"][0], obs["ego"][1]
        )
        ended = 0
        for _ in range(40):
            obs, r, term, trunc, info = venv.step(np.full((2, 1), 1.0, np.float32))
            ended += int(np.sum(term | trunc))
        assert ended >= 2  # 3 s limit at 10 Hz: each env finished at least one episode
    finally:
        venv.close()


def test_ppo_smoke(scenario_dir, tmp_path):
    sb3 = pytest.importorskip("stable_baselines3")
    import torch

    torch.set_num_threads(1)
    env = gym.make(
        "drogon_sim/Intersection-v0",
        config={
            "scenario": scenario_dir,
            "warmup_s": (4.0, 6.0),
            "time_limit_s": 10.0,
            "max_agents": 4,
        },
    )
    try:
        model = sb3.PPO(
            "MultiInputPolicy",
            env,
            n_steps=128,
            batch_size=64,
            n_epochs=1,
            seed=0,
            verbose=0,
            device="cpu",
        )
        model.learn(total_timesteps=256)
        path = tmp_path / "ppo.zip"
        model.save(path)
        from envs.planners import ModelPolicy

        policy = ModelPolicy(path=str(path))
        obs, _ = env.reset(seed=0)
        a = policy.act(obs)
        assert a.shape == (1,) and env.action_space.contains(np.clip(a, -8, 3).astype(np.float32))
        env.step(a)
    finally:
        env.close()
