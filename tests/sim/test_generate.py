"""Dataset generation: determinism, resume after SIGKILL, bad input, samples content."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from sim.dataset import SHARD_DIR, DatasetError, SyntheticDataset, check_shard, sha256_file
from sim.generate import (
    LOG_NAME,
    GenerateConfig,
    ScenarioItem,
    generate,
    parse_scenario_spec,
    plan_episodes,
)

pytestmark = pytest.mark.sumo

# Small and quick: short episodes, a coarse LiDAR, a small grid.
FAST = {
    "record": {"warmup_s": 15.0, "duration_s": 8.0, "max_egos": 2, "min_ego_frames": 40},
    "windows": {"tau": 5, "delta": 20, "stride": 10, "grid": {"size_px": 64, "res_m": 1.0}},
    "lidar": {"azimuth_step_deg": 1.0, "num_beams": 32},
}


def fast_config(**over) -> GenerateConfig:
    d = json.loads(json.dumps(FAST))
    d.update(over)
    return GenerateConfig.from_dict(d)


def file_digests(root: Path) -> dict[str, str]:
    """sha256 of every file under ``root`` but the run log, by relative path."""
    return {
        str(p.relative_to(root)): sha256_file(p)
        for p in sorted(root.rglob("*"))
        if p.is_file() and p.name != LOG_NAME
    }


def test_plan_is_deterministic_and_round_robin():
    a = plan_episodes(["x", "y"], 5, seed=7)
    b = plan_episodes(["x", "y"], 5, seed=7)
    assert a == b
    assert [t.scenario for t in a] == ["x", "y", "x", "y", "x"]
    assert len({t.seed for t in a}) == 5
    assert plan_episodes(["x", "y"], 5, seed=8)[0].seed != a[0].seed


def test_config_rejects_unknown_keys():
    with pytest.raises(ValueError, match="unknown RecordConfig keys.*durration_s"):
        GenerateConfig.from_dict({"record": {"durration_s": 3}})
    # The section and the file are named; the lidar section is checked up front too.
    with pytest.raises(ValueError, match=r"^gen\.json: record: unknown RecordConfig keys"):
        GenerateConfig.from_dict({"record": {"durration_s": 3}}, where="gen.json")
    with pytest.raises(ValueError, match=r"^lidar: unknown LidarConfig keys \['beams'\]"):
        GenerateConfig.from_dict({"lidar": {"beams": 3}})
    with pytest.raises(ValueError, match="unknown rasterizer"):
        GenerateConfig(rasterizer="raytrace")
    rt = GenerateConfig.from_dict(fast_config().to_dict())
    assert rt == fast_config()


def test_same_command_same_hash_and_real_samples(tmp_path):
    cfg = fast_config()
    s1 = generate("urban-4way-signal", 2, tmp_path / "a", seed=3, config=cfg, progress=False)
    s2 = generate("urban-4way-signal", 2, tmp_path / "b", seed=3, config=cfg, progress=False)
    assert s1["content_hash"] == s2["content_hash"]
    # Not only the content: every file has the same bytes (HDF5 shards, sidecars, index,
    # scenario folders); the timings went to the log, which is the only file that differs.
    da, db = file_digests(tmp_path / "a"), file_digests(tmp_path / "b")
    assert da == db and any(k.endswith(".h5") for k in da) and "index.json" in da
    timings = [json.loads(line) for line in (tmp_path / "a" / LOG_NAME).read_text().splitlines()]
    assert [t["episode"] for t in timings[:2]] == [0, 1] and timings[0]["wall_s"] > 0
    assert "wall_s" not in json.loads((tmp_path / "a" / "index.json").read_text())
    side = json.loads((tmp_path / "a" / SHARD_DIR / "ep_000000.json").read_text())
    assert not {"wall_s", "record_fps", "record_wall_s"} & set(side)
    assert s1["samples"] > 0 and s1["agent_samples"] >= s1["samples"]
    s3 = generate("urban-4way-signal", 2, tmp_path / "c", seed=4, config=cfg, progress=False)
    assert s3["content_hash"] != s1["content_hash"]
    ds = SyntheticDataset(tmp_path / "a")
    smp = ds[0]
    assert smp.bev.shape == (5, 3, 64, 64) and smp.static_map.shape == (1, 64, 64)
    assert 0.0 <= smp.bev.min() and smp.bev.max() <= 1.0 and smp.bev[:, 2].max() > 0.5
    # The ego is the first target (nearest to itself) at the origin of its local frame.
    np.testing.assert_allclose(smp.past_xy_m[0, 0], [0.0, 0.0], atol=1e-4)
    assert set(np.unique(smp.zone)) <= {0, 1, 2, 3, 4}
    # The road under the ego is drivable: D is 0 at the grid centre.
    assert smp.nondrivable[0, 32, 32] == 0.0
    # Running the same command again on a complete dataset resumes with nothing to do.
    again = generate("urban-4way-signal", 2, tmp_path / "a", seed=3, config=cfg, progress=False)
    assert again["episodes_generated_now"] == 0 and again["content_hash"] == s1["content_hash"]


def test_bad_input(tmp_path):
    cfg = fast_config()
    with pytest.raises(DatasetError, match="unknown scenario 'nowhere'"):
        generate("nowhere", 1, tmp_path / "x", config=cfg, progress=False)
    with pytest.raises(DatasetError, match="episodes must be >= 1"):
        generate("t-junction", 0, tmp_path / "x", config=cfg, progress=False)
    (tmp_path / "busy").mkdir()
    (tmp_path / "busy" / "keep.txt").write_text("precious")
    with pytest.raises(DatasetError, match="not empty and is not a drogon-sim dataset"):
        generate("t-junction", 1, tmp_path / "busy", config=cfg, progress=False)
    assert (tmp_path / "busy" / "keep.txt").read_text() == "precious"
    notscen = tmp_path / "notscen"
    notscen.mkdir()
    with pytest.raises(DatasetError, match="not a scenario folder"):
        generate(str(notscen), 1, tmp_path / "y", config=cfg, progress=False)


def test_other_config_needs_overwrite(tmp_path):
    cfg = fast_config(rasterizer="none")
    generate("t-junction", 1, tmp_path / "d", config=cfg, progress=False)
    other = fast_config(rasterizer="none", record={**FAST["record"], "duration_s": 5.0})
    with pytest.raises(DatasetError, match="another config"):
        generate("t-junction", 1, tmp_path / "d", config=other, progress=False)
    s = generate("t-junction", 1, tmp_path / "d", config=other, progress=False, overwrite=True)
    assert s["frames"] == 50


def test_corrupt_shard_is_regenerated(tmp_path):
    cfg = fast_config(rasterizer="none")
    s1 = generate("t-junction", 2, tmp_path / "d", config=cfg, progress=False)
    shard = tmp_path / "d" / SHARD_DIR / "ep_000001.h5"
    raw = bytearray(shard.read_bytes())
    raw[100] ^= 0x55
    shard.write_bytes(bytes(raw))
    assert check_shard(shard)[0] is None
    s2 = generate("t-junction", 2, tmp_path / "d", config=cfg, progress=False)
    assert s2["episodes_generated_now"] == 1 and s2["content_hash"] == s1["content_hash"]


@pytest.mark.slow
def test_sigkill_then_resume_gives_the_same_hash(tmp_path):
    args = [
        "--scenarios",
        "t-junction,priority-4way",
        "--episodes",
        "4",
        "--seed",
        "1",
        "--set",
        "record.duration_s=8",
        "--set",
        "record.warmup_s=15",
        "--set",
        "record.max_egos=2",
        "--set",
        "lidar.azimuth_step_deg=1.0",
        "--set",
        "windows.grid.size_px=64",
        "--set",
        "windows.grid.res_m=1.0",
        "--set",
        "windows.tau=5",
        "--set",
        "windows.delta=20",
    ]
    cli = [sys.executable, "-m", "app.cli", "generate"]
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[2])}
    ref = subprocess.run(
        [*cli, *args, "--out", str(tmp_path / "ref")],
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert ref.returncode == 0, ref.stderr
    ref_hash = json.loads((tmp_path / "ref" / "index.json").read_text())["content_hash"]
    out = tmp_path / "killed"
    proc = subprocess.Popen(
        [*cli, *args, "--out", str(out)],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.time() + 300
    while time.time() < deadline and not list((out / SHARD_DIR).glob("ep_*.json")):
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    done = list((out / SHARD_DIR).glob("ep_*.json"))
    assert 1 <= len(done) < 4, "the kill should land mid-run"
    assert not (out / "index.json").exists()
    res = subprocess.run(
        [*cli, *args, "--out", str(out)], env=env, capture_output=True, text=True, timeout=600
    )
    assert res.returncode == 0, res.stderr
    assert json.loads((out / "index.json").read_text())["content_hash"] == ref_hash
    # The resumed dataset has the same bytes as the uninterrupted one, file by file.
    assert file_digests(out) == file_digests(tmp_path / "ref")


def test_scenario_spec_items_and_errors(tmp_path):
    folder = tmp_path / "scen"
    folder.mkdir()
    assert parse_scenario_spec(f"{folder},t-junction,random:3") == [
        ScenarioItem("folder", str(folder)),
        ScenarioItem("preset", "t-junction"),
        ScenarioItem("random", 3),
    ]
    assert parse_scenario_spec(str(folder)) == [ScenarioItem("folder", str(folder))]
    with pytest.raises(DatasetError, match="unknown scenario 'nowhere'.*presets"):
        parse_scenario_spec("t-junction,nowhere")
    with pytest.raises(DatasetError, match="two random:N items"):
        parse_scenario_spec("random:2,random:3")
    with pytest.raises(DatasetError, match="expected random:N"):
        parse_scenario_spec("random:x")


def test_folders_presets_and_random_mix_in_one_dataset(tmp_path):
    from scenarios.build import build
    from scenarios.presets import get_preset

    build(get_preset("priority-4way"), tmp_path / "one" / "priority-4way")
    build(get_preset("skewed-4way"), tmp_path / "two")
    spec = f"{tmp_path / 'one'},{tmp_path / 'two'},t-junction,random:1"
    cfg = fast_config(rasterizer="none")
    s = generate(spec, 4, tmp_path / "d", seed=5, config=cfg, progress=False)
    meta = json.loads((tmp_path / "d" / "dataset.json").read_text())
    assert meta["scenarios"] == ["priority-4way", "skewed-4way", "t-junction", "random-0000"]
    assert [e["scenario"] for e in meta["episodes"]] == meta["scenarios"]
    assert s["frames"] == 4 * 80
    # A scenario named twice is refused by name.
    with pytest.raises(DatasetError, match=r"names scenarios \['t-junction'\] more than once"):
        generate("t-junction,t-junction", 1, tmp_path / "e", config=cfg, progress=False)


@pytest.mark.ray
@pytest.mark.slow
def test_ray_backend_matches_local(tmp_path):
    pytest.importorskip("ray", reason="the ray extra is not installed (make setup EXTRAS=dev,ray)")
    cfg = fast_config()
    local = generate(
        "t-junction,priority-4way", 2, tmp_path / "local", seed=5, config=cfg, progress=False
    )
    ray_run = generate(
        "t-junction,priority-4way",
        2,
        tmp_path / "ray",
        seed=5,
        config=cfg,
        backend="ray",
        workers=2,
        progress=False,
    )
    assert ray_run["content_hash"] == local["content_hash"]
    assert ray_run["samples"] == local["samples"] > 0


def test_render_ego_equals_window_by_window(tmp_path):
    from scenarios.files import ScenarioFiles
    from sim.generate import resolve_scenarios
    from sim.recorder import record_episode
    from sim.samples import LidarRenderer
    from sim.windows import ego_windows

    cfg = fast_config()
    files: ScenarioFiles = resolve_scenarios("urban-4way-signal", tmp_path / "scen", 0)[0]
    tracks, _ = record_episode(files, 3, cfg.record)
    one = LidarRenderer(files, tracks, cfg.lidar, 3, cfg.windows)
    two = LidarRenderer(files, tracks, cfg.lidar, 3, cfg.windows)
    compared = 0
    for ego in np.flatnonzero(tracks.is_ego):
        windows = ego_windows(tracks, int(ego), cfg.windows)
        together = one.render_ego(int(ego), windows, cfg.windows)
        for w, (bev, m, d) in zip(windows, together, strict=True):
            ref = two.render(w, cfg.windows)
            # The same scans (seeded per frame) and the same maximum: exactly equal.
            for got, want in zip((bev, m, d), ref, strict=True):
                np.testing.assert_array_equal(got, want)
            compared += 1
    assert compared >= 2
