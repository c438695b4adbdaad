"""Shard storage: round trip, content hash, corruption and partial-write detection."""

from __future__ import annotations

import json

import numpy as np
import pytest

from sim.dataset import (
    DATASET_JSON,
    SCHEMA_VERSION,
    SHARD_DIR,
    CorruptShardError,
    ShardReader,
    StoredSample,
    SyntheticDataset,
    check_shard,
    content_hash,
    read_tracks,
    shard_name,
    write_shard,
)
from sim.sample import SceneSample
from sim.tracks import Tracks


def make_tracks(a: int = 3, t: int = 20, seed: int = 0) -> Tracks:
    rng = np.random.default_rng(seed)
    valid = np.ones((a, t), bool)
    valid[0, :5] = False
    xyz = rng.normal(size=(a, t, 3)).astype(np.float32)
    xyz[~valid] = 0
    return Tracks(
        agent_ids=tuple(f"veh{i}" for i in range(a)),
        agent_class=np.zeros(a, np.int8),
        t_s=np.arange(t) * 0.1,
        xyz_m=xyz,
        yaw_rad=np.zeros((a, t), np.float32),
        size_m=np.tile(np.array([4.5, 1.8, 1.5], np.float32), (a, 1)),
        speed_mps=np.ones((a, t), np.float32),
        zone=np.ones((a, t), np.int8),
        dest_zone=np.array([2, 3, 4][:a], np.int8),
        valid=valid,
        is_ego=np.array([True] + [False] * (a - 1)),
    )


def make_sample(n: int, seed: int, tau: int = 4, delta: int = 6, hw: int = 16) -> SceneSample:
    rng = np.random.default_rng(seed)
    return SceneSample(
        bev=rng.random((tau, 3, hw, hw)).astype(np.float32),
        static_map=rng.random((1, hw, hw)).astype(np.float32),
        nondrivable=(rng.random((1, hw, hw)) > 0.5).astype(np.float32),
        past_xy_m=rng.normal(size=(n, tau, 2)).astype(np.float32),
        past_valid=rng.random((n, tau)) > 0.2,
        future_xy_m=rng.normal(size=(n, delta, 2)).astype(np.float32),
        future_valid=rng.random((n, delta)) > 0.2,
        zone=rng.integers(0, 5, n),
        dest_zone=rng.integers(-1, 5, n),
        agent_class=rng.integers(0, 3, n),
        world_from_local=np.eye(3),
        meta={},
    )


def write_dataset(root, n_episodes: int = 2):
    (root / SHARD_DIR).mkdir(parents=True)
    eps = []
    for e in range(n_episodes):
        samples = [
            StoredSample(make_sample(n, seed=10 * e + i), 0, i, np.arange(n))
            for i, n in enumerate([2, 3])
        ]
        write_shard(
            root / SHARD_DIR / f"{shard_name(e)}.h5",
            make_tracks(seed=e),
            samples,
            {"scenario": f"s{e}", "episode": e, "seed": e},
        )
        eps.append({"episode": e, "scenario": f"s{e}", "seed": e})
    (root / DATASET_JSON).write_text(
        json.dumps({"schema_version": SCHEMA_VERSION, "config": {}, "plan": {}, "episodes": eps})
    )


def test_round_trip_exact(tmp_path):
    tr = make_tracks()
    smp = make_sample(3, seed=1)
    path = tmp_path / "ep.h5"
    side = write_shard(
        path,
        tr,
        [StoredSample(smp, 0, 2, np.array([0, 1, 2]))],
        {"scenario": "x", "episode": 0, "seed": 5},
    )
    assert side["num_samples"] == 1 and side["num_agent_samples"] == 3
    back = ShardReader(path)[0]
    np.testing.assert_array_equal(back.past_xy_m, smp.past_xy_m)
    np.testing.assert_array_equal(back.future_valid, smp.future_valid)
    np.testing.assert_array_equal(back.zone, smp.zone)
    # BEV is stored as uint8: within half a quantization step.
    assert np.abs(back.bev - smp.bev).max() <= 0.5 / 255 + 1e-6
    np.testing.assert_array_equal(back.nondrivable, smp.nondrivable)
    assert back.meta["agent_rows"] == [0, 1, 2] and back.meta["start"] == 2
    rt = read_tracks(path)
    assert rt.agent_ids == tr.agent_ids
    np.testing.assert_array_equal(rt.xyz_m, tr.xyz_m)
    np.testing.assert_array_equal(rt.valid, tr.valid)


def test_content_hash_is_deterministic_and_sensitive(tmp_path):
    tr = make_tracks()
    s = [StoredSample(make_sample(2, seed=3), 0, 0, np.arange(2))]
    write_shard(tmp_path / "a.h5", tr, s, {"episode": 0})
    write_shard(tmp_path / "b.h5", tr, s, {"episode": 0})
    write_shard(tmp_path / "c.h5", make_tracks(seed=9), s, {"episode": 0})
    assert content_hash(tmp_path / "a.h5") == content_hash(tmp_path / "b.h5")
    assert content_hash(tmp_path / "a.h5") != content_hash(tmp_path / "c.h5")


def test_corrupt_and_partial_shards_are_detected(tmp_path):
    write_dataset(tmp_path)
    ds = SyntheticDataset(tmp_path)
    assert len(ds) == 4
    p = tmp_path / SHARD_DIR / f"{shard_name(1)}.h5"
    raw = bytearray(p.read_bytes())
    raw[len(raw) // 2] ^= 0xFF
    p.write_bytes(bytes(raw))
    side, why = check_shard(p)
    assert side is None and "checksum" in why
    with pytest.raises(CorruptShardError, match="checksum"):
        ShardReader(p)
    ds = SyntheticDataset(tmp_path)  # the corrupt shard is left out, never read as data
    assert len(ds) == 2
    # A shard without its sidecar is an interrupted write.
    p0 = tmp_path / SHARD_DIR / f"{shard_name(0)}.json"
    p0.unlink()
    assert "sidecar" in check_shard(p0.with_suffix(".h5"))[1]


def test_global_indexing_and_errors(tmp_path):
    write_dataset(tmp_path)
    ds = SyntheticDataset(tmp_path)
    assert [ds[i].num_agents for i in range(len(ds))] == [2, 3, 2, 3]
    assert ds.scenario_of(3) == "s1"
    assert ds[-1].num_agents == 3
    with pytest.raises(IndexError, match="out of range"):
        ds[4]


def test_not_a_dataset(tmp_path):
    from sim.dataset import DatasetError

    with pytest.raises(DatasetError, match="not a drogon-sim dataset"):
        SyntheticDataset(tmp_path)
