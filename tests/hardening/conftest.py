"""Builders shared by the hardening tests: small datasets and tiny models, made in code."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from sim.dataset import (
    DATASET_JSON,
    SCHEMA_VERSION,
    SHARD_DIR,
    StoredSample,
    shard_name,
    write_shard,
)
from sim.sample import SceneSample
from sim.tracks import Tracks

torch.set_num_threads(1)

# Small and quick generation settings (the same as tests/sim/test_generate.py).
FAST_GENERATE = {
    "record": {"warmup_s": 15.0, "duration_s": 8.0, "max_egos": 2, "min_ego_frames": 40},
    "windows": {"tau": 5, "delta": 20, "stride": 10, "grid": {"size_px": 64, "res_m": 1.0}},
    "lidar": {"azimuth_step_deg": 1.0, "num_beams": 32},
    "rasterizer": "none",
}


def _tracks(a: int = 3, t: int = 20, seed: int = 0) -> Tracks:
    rng = np.random.default_rng(seed)
    return Tracks(
        agent_ids=tuple(f"veh{i}" for i in range(a)),
        agent_class=np.zeros(a, np.int8),
        t_s=np.arange(t) * 0.1,
        xyz_m=rng.normal(size=(a, t, 3)).astype(np.float32),
        yaw_rad=np.zeros((a, t), np.float32),
        size_m=np.tile(np.array([4.5, 1.8, 1.5], np.float32), (a, 1)),
        speed_mps=np.ones((a, t), np.float32),
        zone=np.ones((a, t), np.int8),
        dest_zone=np.array([2, 3, 4][:a], np.int8),
        valid=np.ones((a, t), bool),
        is_ego=np.array([True] + [False] * (a - 1)),
    )


def _sample(n: int, seed: int, tau: int = 4, delta: int = 6, hw: int = 16) -> SceneSample:
    rng = np.random.default_rng(seed)
    return SceneSample(
        bev=rng.random((tau, 3, hw, hw)).astype(np.float32),
        static_map=rng.random((1, hw, hw)).astype(np.float32),
        nondrivable=(rng.random((1, hw, hw)) > 0.5).astype(np.float32),
        past_xy_m=rng.normal(size=(n, tau, 2)).astype(np.float32),
        past_valid=np.ones((n, tau), bool),
        future_xy_m=rng.normal(size=(n, delta, 2)).astype(np.float32),
        future_valid=np.ones((n, delta), bool),
        zone=rng.integers(0, 5, n),
        dest_zone=rng.integers(-1, 5, n),
        agent_class=np.zeros(n, np.int64),
        world_from_local=np.eye(3),
        meta={"scenario": f"s{seed % 3}"},
    )


def _write_dataset(root: Path, n_episodes: int = 3, samples_per_shard: int = 2) -> Path:
    """A dataset folder as ``drogon-sim generate`` writes it, from synthetic arrays."""
    (root / SHARD_DIR).mkdir(parents=True)
    eps = []
    for e in range(n_episodes):
        stored = [
            StoredSample(_sample(2, seed=10 * e + i), 0, i, np.arange(2))
            for i in range(samples_per_shard)
        ]
        attrs = {"scenario": f"s{e}", "episode": e, "seed": e}
        write_shard(root / SHARD_DIR / f"{shard_name(e)}.h5", _tracks(seed=e), stored, attrs)
        eps.append({"episode": e, "scenario": f"s{e}", "seed": e})
    meta = {
        "schema_version": SCHEMA_VERSION,
        "config": {},
        "plan": {},
        "scenarios": [f"s{e}" for e in range(n_episodes)],
        "episodes": eps,
    }
    (root / DATASET_JSON).write_text(json.dumps(meta))
    return root


@pytest.fixture
def make_sample():
    return _sample


@pytest.fixture
def write_dataset():
    return _write_dataset


@pytest.fixture
def fast_generate_config():
    from sim.generate import GenerateConfig

    return lambda: GenerateConfig.from_dict(json.loads(json.dumps(FAST_GENERATE)))
