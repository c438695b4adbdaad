"""Fault injection: SUMO failing mid-episode, a killed worker, a full disk, corrupt shards,
checkpoints of another config. Each gets a clear error or a recovery, and nothing written
before is lost. (SIGKILL of the whole run and a corrupt shard being regenerated are in
tests/sim/test_generate.py.)"""

from __future__ import annotations

import errno
import json
import logging
import os
import signal
import threading
import time
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch
from click.testing import CliRunner

from scenarios.atomic import leftover_tmp_files
from sim.dataset import (
    INDEX_JSON,
    SHARD_DIR,
    CorruptShardError,
    SyntheticDataset,
    atomic_write_text,
    check_shard,
    shard_name,
    write_shard,
)

T_JUNCTION = "t-junction"


def shard(root: Path, e: int, suffix: str = ".h5") -> Path:
    return root / SHARD_DIR / (shard_name(e) + suffix)


def leftovers(root: Path, e: int) -> list[str]:
    names = (".h5", ".json", ".pid")
    kept = [shard(root, e, s).name for s in names if shard(root, e, s).exists()]
    partial = [*leftover_tmp_files(shard(root, e)), *leftover_tmp_files(shard(root, e, ".json"))]
    return kept + [p.name for p in partial]


# ---------------------------------------------------------------------- SUMO fails mid-episode
@pytest.mark.sumo
def test_sumo_failing_mid_episode_is_reported_and_a_rerun_completes(
    tmp_path, monkeypatch, fast_generate_config
):
    from sim import runner
    from sim.cli import generate as generate_cmd
    from sim.generate import episode_seed, generate

    cfg = fast_generate_config()
    ref = generate(T_JUNCTION, 3, tmp_path / "ref", seed=2, config=cfg, progress=False)

    bad_seed = episode_seed(2, 1)
    real_step = runner.SumoSimulation.step
    calls: dict[int, int] = {}

    def flaky_step(self):
        calls[id(self)] = calls.get(id(self), 0) + 1
        if self.seed == bad_seed and calls[id(self)] > 120:  # mid-recording
            raise runner.SumoError(f"SUMO step failed at t={self.time_s:.1f} s: injected crash")
        return real_step(self)

    monkeypatch.setattr(runner.SumoSimulation, "step", flaky_step)
    cfg_file = tmp_path / "gen.json"
    cfg_file.write_text(json.dumps(cfg.to_dict()))
    out = tmp_path / "d"
    args = ["--scenarios", T_JUNCTION, "--episodes", "3", "--seed", "2", "--out", str(out)]
    res = CliRunner().invoke(generate_cmd, [*args, "--config", str(cfg_file)])
    # A clear error naming the episode, its seed and SUMO's message; no traceback.
    assert res.exit_code == 1, res.output
    assert "1 of 3 episodes failed" in res.output
    assert f"episode 1 (scenario {T_JUNCTION}, seed {bad_seed}): SumoError" in res.output
    assert "injected crash" in res.output and "Traceback" not in res.output
    # The episodes before and after it were written (libsumo was released after the failure).
    for e in (0, 2):
        side, why = check_shard(shard(out, e))
        assert side is not None, why
        assert (
            side["content_hash"]
            == json.loads(shard(tmp_path / "ref", e, ".json").read_text())["content_hash"]
        )
    assert leftovers(out, 1) == [] and not (out / INDEX_JSON).exists()

    monkeypatch.setattr(runner.SumoSimulation, "step", real_step)
    again = generate(T_JUNCTION, 3, out, seed=2, config=cfg, progress=False)
    assert again["episodes_generated_now"] == 1
    assert again["content_hash"] == ref["content_hash"]


# ---------------------------------------------------------------------- a worker is killed
def _kill_worker_of(root: Path, episode: int, times: int, killed: list[int]) -> threading.Thread:
    """Kill the process running ``episode`` (its pid claim file) ``times`` times."""

    def run():
        claim = shard(root, episode, ".pid")
        deadline = time.time() + 180
        while len(killed) < times and time.time() < deadline:
            try:
                pid = int(claim.read_text())
            except (OSError, ValueError):
                time.sleep(0.002)
                continue
            if pid not in killed:
                os.kill(pid, signal.SIGKILL)
                killed.append(pid)
            time.sleep(0.002)

    th = threading.Thread(target=run, daemon=True)
    th.start()
    return th


@pytest.mark.sumo
@pytest.mark.slow
def test_a_killed_worker_is_named_and_the_other_episodes_survive(
    tmp_path, caplog, fast_generate_config
):
    from sim.generate import GenerateConfig, GenerateError, generate

    d = fast_generate_config().to_dict()
    d["record"]["duration_s"] = 40.0  # long enough for the kill to land mid-episode
    cfg = GenerateConfig.from_dict(d)
    ref = generate(T_JUNCTION, 4, tmp_path / "ref", seed=4, config=cfg, progress=False)

    # Killed once: the episode is retried alone and the run completes.
    killed: list[int] = []
    th = _kill_worker_of(tmp_path / "once", 1, 1, killed)
    with caplog.at_level(logging.WARNING, logger="sim.workers"):
        once = generate(T_JUNCTION, 4, tmp_path / "once", seed=4, config=cfg, workers=2)
    th.join(5)
    assert len(killed) == 1
    assert f"episode 1: its worker process (pid {killed[0]}) died" in caplog.text
    assert once["content_hash"] == ref["content_hash"]

    # Killed every time it runs: the run names it; every other shard is written and intact.
    killed = []
    out = tmp_path / "always"
    th = _kill_worker_of(out, 1, 2, killed)
    with pytest.raises(GenerateError, match="1 of 4 episodes failed") as info:
        generate(T_JUNCTION, 4, out, seed=4, config=cfg, workers=2, progress=False)
    th.join(5)
    assert [f[0] for f in info.value.failures] == [1]
    assert "worker process" in str(info.value) and "died" in str(info.value)
    for e in (0, 2, 3):
        assert check_shard(shard(out, e))[0] is not None
    assert leftovers(out, 1) == []
    again = generate(T_JUNCTION, 4, out, seed=4, config=cfg, workers=2, progress=False)
    assert again["episodes_generated_now"] == 1 and again["content_hash"] == ref["content_hash"]


# ---------------------------------------------------------------------- a full disk
def enospc(*_a, **_k):
    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


def test_disk_full_while_writing_a_shard_leaves_no_partial_file(
    tmp_path, monkeypatch, write_dataset, make_sample
):
    from sim import dataset as ds_mod

    root = write_dataset(tmp_path / "ds", n_episodes=2)
    before = {p.name: p.read_bytes() for p in (root / SHARD_DIR).iterdir()}
    real = ds_mod._dataset
    n = {"calls": 0}

    def fill_up(group, name, data, chunks=True):
        n["calls"] += 1
        if n["calls"] == 4:  # a few arrays in: the disk fills up half-way through the shard
            enospc()
        return real(group, name, data, chunks)

    monkeypatch.setattr(ds_mod, "_dataset", fill_up)
    stored = [ds_mod.StoredSample(make_sample(2, 0), 0, 0, np.arange(2))]
    target = root / SHARD_DIR / "ep_000002.h5"
    with pytest.raises(OSError) as info:
        write_shard(target, ds_mod.Tracks(**_tracks_kw()), stored, {"episode": 2})
    assert info.value.errno == errno.ENOSPC
    assert sorted(p.name for p in (root / SHARD_DIR).iterdir()) == sorted(before)
    assert {p.name: p.read_bytes() for p in (root / SHARD_DIR).iterdir()} == before

    # The sidecar write failing: the old file stays as it was and no .tmp is left.
    monkeypatch.setattr(ds_mod, "_dataset", real)
    side = root / SHARD_DIR / "ep_000000.json"
    monkeypatch.setattr(os, "fsync", enospc)  # the atomic-write helper fsyncs the .tmp
    with pytest.raises(OSError):
        atomic_write_text(side, "{}")
    assert side.read_bytes() == before["ep_000000.json"]
    assert not leftover_tmp_files(side)


def _tracks_kw() -> dict:
    a, t = 2, 10
    return {
        "agent_ids": ("a", "b"),
        "agent_class": np.zeros(a, np.int8),
        "t_s": np.arange(t) * 0.1,
        "xyz_m": np.zeros((a, t, 3), np.float32),
        "yaw_rad": np.zeros((a, t), np.float32),
        "size_m": np.ones((a, 3), np.float32),
        "speed_mps": np.zeros((a, t), np.float32),
        "zone": np.zeros((a, t), np.int8),
        "dest_zone": np.zeros(a, np.int8),
        "valid": np.ones((a, t), bool),
        "is_ego": np.array([True, False]),
    }


@pytest.mark.sumo
def test_disk_full_during_generate_stops_with_a_clear_error_and_resumes(
    tmp_path, monkeypatch, fast_generate_config
):
    from sim import dataset as ds_mod
    from sim.generate import DiskFullError, generate

    cfg = fast_generate_config()
    ref = generate(T_JUNCTION, 3, tmp_path / "ref", seed=6, config=cfg, progress=False)
    real = ds_mod._dataset

    def full_on_episode_1(group, name, data, chunks=True):
        if "ep_000001" in group.file.filename:
            enospc()
        return real(group, name, data, chunks)

    monkeypatch.setattr(ds_mod, "_dataset", full_on_episode_1)
    out = tmp_path / "d"
    with pytest.raises(DiskFullError, match="no space left on the device") as info:
        generate(T_JUNCTION, 3, out, seed=6, config=cfg, progress=False)
    msg = str(info.value)
    assert "ep_000001.h5" in msg and "1 shard(s) written before are intact" in msg
    assert check_shard(shard(out, 0))[0] is not None
    assert leftovers(out, 1) == []  # no partial shard that could pass for a valid one
    assert leftovers(out, 2) == []  # it stopped instead of filling the disk further
    assert not (out / INDEX_JSON).exists()

    monkeypatch.setattr(ds_mod, "_dataset", real)
    again = generate(T_JUNCTION, 3, out, seed=6, config=cfg, progress=False)
    assert again["episodes_generated_now"] == 2 and again["content_hash"] == ref["content_hash"]


# ---------------------------------------------------------------------- corrupt shards, loader
def flip_chunk_byte(path: Path, dataset: str = "samples/bev", chunk: int = 0) -> None:
    """Flip one byte inside a stored chunk of ``dataset`` (its Fletcher-32 must catch it)."""
    with h5py.File(path, "r") as f:
        info = f[dataset].id.get_chunk_info(chunk)
    raw = bytearray(path.read_bytes())
    raw[info.byte_offset + info.size // 2] ^= 0xFF
    path.write_bytes(bytes(raw))


def test_loader_names_a_corrupt_shard(tmp_path, caplog, write_dataset):
    from drogon.samples import load_samples

    root = write_dataset(tmp_path / "ds", n_episodes=3)
    flip_chunk_byte(shard(root, 1))
    with caplog.at_level(logging.WARNING, logger="sim.dataset"):
        ds = load_samples(root)
    assert len(ds) == 4  # episode 1's two samples are left out, never read as data
    assert "ep_000001.h5 (checksum mismatch" in caplog.text and "rerun" in caplog.text
    with pytest.raises(CorruptShardError, match=r"ep_000001\.h5 \(checksum mismatch"):
        SyntheticDataset(root, strict=True)
    # Every shard corrupt: an error naming them, not an empty dataset.
    for e in (0, 2):
        flip_chunk_byte(shard(root, e))
    with pytest.raises(CorruptShardError, match=r"3 shard\(s\).*ep_000000\.h5.*ep_000002\.h5"):
        load_samples(root)


def test_shard_damaged_after_opening_raises_naming_file_and_sample(tmp_path, write_dataset):
    root = write_dataset(tmp_path / "ds", n_episodes=2)
    ds = SyntheticDataset(root)
    assert ds[3].num_agents == 2
    flip_chunk_byte(shard(root, 1), "samples/bev", chunk=1)  # sample 1 of episode 1
    ds = SyntheticDataset(root, verify=False)  # as a reader that checked earlier would see it
    assert ds[2].num_agents == 2  # an undamaged sample of the same shard still reads
    with pytest.raises(CorruptShardError, match=r"ep_000001\.h5, sample 1"):
        ds[3]
    # A truncated shard (no checksum run): opening it names the file.
    p = shard(root, 0)
    p.write_bytes(p.read_bytes()[:2000])
    with pytest.raises(CorruptShardError, match=r"ep_000000\.h5 cannot be read"):
        SyntheticDataset(root, verify=False)[0]


def test_npz_loader_names_a_damaged_file(tmp_path, make_sample):
    from drogon.samples import SampleFileError, load_samples, write_npz_dataset

    root = write_npz_dataset(tmp_path / "npz", [make_sample(2, s) for s in range(3)])
    p = root / "sample_000001.npz"
    p.write_bytes(p.read_bytes()[:100])
    ds = load_samples(root)
    assert ds[0].num_agents == 2
    with pytest.raises(SampleFileError, match=r"sample_000001\.npz cannot be read"):
        ds[1]


# ---------------------------------------------------------------------- checkpoints
def _rewrite_config(src: Path, dst: Path, config_json: str | None) -> None:
    from safetensors.torch import load_file, safe_open, save_file

    with safe_open(str(src), framework="pt") as f:
        md = dict(f.metadata())
    if config_json is None:
        md.pop("drogon_config")
    else:
        md["drogon_config"] = config_json
    save_file(load_file(str(src)), str(dst), metadata=md)


def test_checkpoint_of_another_config_names_the_mismatch(tmp_path, tiny_config):
    from drogon.checkpoint import CheckpointError, load_model, save_model
    from drogon.model import Drogon
    from drogon.predictor import DrogonPredictor

    cfg = tiny_config()
    good = save_model(tmp_path / "a.safetensors", Drogon(cfg.model), {"step": 1})
    # Weights of one config with another config's JSON: the tensors that differ, by name.
    wider = tiny_config(d=24)
    _rewrite_config(good, tmp_path / "b.safetensors", wider.model.to_json())
    with pytest.raises(CheckpointError, match=r"b\.safetensors: the weights do not match") as e:
        load_model(tmp_path / "b.safetensors")
    # phi takes a node and its 2 grid coordinates: d + 2 inputs
    assert "stage1.phi_i.weight (16, 18) (the config needs (16, 26))" in str(e.value)
    # A config from a newer version (a field this one does not know): named, with the file.
    newer = json.dumps({**json.loads(cfg.model.to_json()), "future_field": 1})
    _rewrite_config(good, tmp_path / "c.safetensors", newer)
    with pytest.raises(CheckpointError, match=r"c\.safetensors.*'future_field'"):
        DrogonPredictor.from_checkpoint(tmp_path / "c.safetensors")
    _rewrite_config(good, tmp_path / "d.safetensors", None)
    with pytest.raises(CheckpointError, match=r"d\.safetensors: no drogon_config"):
        load_model(tmp_path / "d.safetensors")
    # A good checkpoint fed scenes of another layout: the field and both values.
    pred = DrogonPredictor.from_checkpoint(good)
    from sim.sample import SceneSample

    n, tau = 2, cfg.model.tau - 2
    scene = SceneSample(
        bev=np.zeros((tau, 3, 80, 80), np.float32),
        static_map=np.zeros((1, 80, 80), np.float32),
        nondrivable=np.zeros((1, 80, 80), np.float32),
        past_xy_m=np.zeros((n, tau, 2), np.float32),
        past_valid=np.ones((n, tau), bool),
        future_xy_m=np.zeros((n, cfg.model.delta, 2), np.float32),
        future_valid=np.ones((n, cfg.model.delta), bool),
        zone=np.zeros(n, np.int64),
        dest_zone=np.zeros(n, np.int64),
        agent_class=np.zeros(n, np.int64),
        world_from_local=np.eye(3),
        meta={},
    )
    with pytest.raises(ValueError, match=f"tau={tau} past frames.*needs tau={cfg.model.tau}"):
        pred.predict(scene, k=2)


def test_resume_with_another_config_names_the_fields(tmp_path, tiny_config, make_sample):
    from drogon.checkpoint import STATE_FILE, CheckpointError, save_state
    from drogon.train import TrainError, train

    samples = [make_sample(2, s, tau=10, delta=40, hw=80) for s in range(3)]
    saved = tiny_config(split_fractions=(1.0, 0.0, 0.0))
    run = tmp_path / "run"
    run.mkdir()
    save_state(run / STATE_FILE, {"config": saved.to_json(), "step": 3})
    other = tiny_config(split_fractions=(1.0, 0.0, 0.0), d=24, rel_dim=32)
    with pytest.raises(TrainError, match=r"model\.d: 16 -> 24, model\.rel_dim: 16 -> 32"):
        train(other, samples, run, device="cpu", progress=False)
    # a change to the loss or the training recipe is refused too; the run section is not
    with pytest.raises(TrainError, match=r"\(loss\.zeta: 1\.0 -> 2\.0\)"):
        train(tiny_config(split_fractions=(1.0, 0.0, 0.0), zeta=2.0), samples, run, device="cpu")
    # A state written by a newer version: the file and the unknown field are named.
    stored = json.loads(saved.to_json())
    newer = json.dumps({**stored, "model": {**stored["model"], "future_field": 2}})
    save_state(run / STATE_FILE, {"config": newer, "step": 3})
    with pytest.raises(CheckpointError, match=r"state\.pt.*'future_field'"):
        train(saved, samples, run, device="cpu", progress=False)
    torch.save([1, 2], run / STATE_FILE)
    with pytest.raises(CheckpointError, match="a training state is a dict"):
        train(saved, samples, run, device="cpu", progress=False)
