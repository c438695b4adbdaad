"""SUMO pedestrians -> ETH/UCY text files -> the ETH/UCY reader and a pretrain-then-finetune fold."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from click.testing import CliRunner

from app.cli import main
from drogon.data.ethucy import read_ethucy_file
from drogon.data.ethucy_export import FRAME_ID_STEP, export_ethucy, pedestrian_rows
from sim.conventions import AgentClass
from sim.tracks import Tracks

FAST = ["--set", "max_steps=2", "--set", "batch_size=2", "--set", "val_batches=1"]
FAST += ["--set", "warmup_steps=1", "--threads", "1", "--no-progress"]


def _tracks(frames: int = 48) -> Tracks:
    """A car and two pedestrians; the second pedestrian appears at frame 8."""
    a, t = 3, frames
    xyz = np.zeros((a, t, 3), np.float32)
    ts = np.arange(t) * 0.1
    xyz[0, :, 0] = 10.0 * ts  # the car
    xyz[1, :, 0], xyz[1, :, 1] = 1.0 + 1.2 * ts, -3.0
    xyz[2, :, 0], xyz[2, :, 1] = -4.0, 2.0 - 1.4 * ts
    valid = np.ones((a, t), bool)
    valid[2, :8] = False
    xyz[~valid] = 0.0
    cls = np.array([AgentClass.CAR, AgentClass.PEDESTRIAN, AgentClass.PEDESTRIAN], np.int8)
    return Tracks(
        agent_ids=("car", "p1", "p2"),
        agent_class=cls,
        t_s=ts,
        xyz_m=xyz,
        yaw_rad=np.zeros((a, t), np.float32),
        size_m=np.ones((a, 3), np.float32),
        speed_mps=np.zeros((a, t), np.float32),
        zone=np.zeros((a, t), np.int8),
        dest_zone=np.zeros(a, np.int8),
        valid=valid,
        is_ego=np.zeros(a, bool),
    )


def test_pedestrians_are_written_by_tile_every_fourth_frame_and_read_back(tmp_path):
    tr = _tracks()
    by_tile = pedestrian_rows(tr, 4, tile_m=24.0)
    # p1 walks inside tile (0, -1); p2 starts in (-1, 0) and crosses y = 0 into (-1, -1)
    assert sorted(by_tile) == [(-1, -1), (-1, 0), (0, -1)]
    path = tmp_path / "p1.txt"
    path.write_text(by_tile[(0, -1)])
    peds = read_ethucy_file(path)
    assert peds.frame_step == FRAME_ID_STEP and peds.frame0 == 0
    assert peds.ped_ids.tolist() == [1]  # the car is left out
    assert peds.num_frames == 12  # 48 frames at 10 Hz -> 12 at 2.5 Hz
    np.testing.assert_allclose(peds.xy_m[0, :, 0], tr.xyz_m[1, ::4, 0], atol=1e-3)
    # p2's two stretches are two pedestrians, each in its own tile's file
    before, after = (tmp_path / "a.txt"), (tmp_path / "b.txt")
    before.write_text(by_tile[(-1, 0)])
    after.write_text(by_tile[(-1, -1)])
    a, b = read_ethucy_file(before), read_ethucy_file(after)
    assert a.ped_ids.tolist() == [2] and b.ped_ids.tolist() == [3]
    assert a.frame0 == 2 * FRAME_ID_STEP  # p2 appears at 10 Hz frame 8 = the third kept frame
    assert (a.xy_m[0, a.valid[0], 1] >= 0).all() and (b.xy_m[0, b.valid[0], 1] < 0).all()
    np.testing.assert_allclose(b.xy_m[0, -1], tr.xyz_m[2, 44, :2], atol=1e-3)
    no_peds = _tracks()
    no_peds.agent_class[:] = AgentClass.CAR
    assert pedestrian_rows(no_peds, 4) == {}


def test_a_bad_scene_name_is_refused(tmp_path):
    with pytest.raises(ValueError, match="expected a plain folder name"):
        export_ethucy(tmp_path, tmp_path / "out", name="../x")


@pytest.mark.sumo
@pytest.mark.slow
def test_generate_export_pretrain_and_start_a_fold_from_it(tmp_path):
    from sim.generate import GenerateConfig, generate

    torch.set_num_threads(1)
    cfg = GenerateConfig.from_dict(
        {
            "record": {"warmup_s": 60.0, "duration_s": 30.0, "max_egos": 1, "min_ego_frames": 30},
            "windows": {"tau": 5, "delta": 10, "stride": 20, "grid": {"size_px": 64, "res_m": 1.0}},
            "lidar": {"azimuth_step_deg": 2.0, "num_beams": 16},
        }
    )
    generate("residential-4way-stop", 2, tmp_path / "ds", seed=3, config=cfg, progress=False)
    res = export_ethucy(tmp_path / "ds", tmp_path / "peds", name="synth", fractions=(1, 0, 0))
    written = res.files["train"]
    assert written and res.pedestrians["train"] > 0
    for f in written:  # every file reads back as ETH/UCY tracks
        assert read_ethucy_file(f).frame_step == FRAME_ID_STEP
    # the val split is empty here: the fold trains on train and validates on nothing
    (tmp_path / "peds" / "datasets" / "synth" / "val").mkdir(parents=True, exist_ok=True)
    (tmp_path / "peds" / "datasets" / "synth" / "val" / "v.txt").write_text(
        Path(written[0]).read_text()
    )
    pre = tmp_path / "runs" / "pre"
    args = ["train", "--data", f"ethucy:{tmp_path / 'peds'}", "--scene", "synth", "--min-peds", "1"]
    r = CliRunner().invoke(main, [*args, "--variant", "drogon-e", "--out", str(pre), *FAST])
    assert r.exit_code == 0, r.output
    assert json.loads(r.output)["step"] == 2
    # a second run of the same layout starts from the pretrained weights
    ft = tmp_path / "runs" / "ft"
    r = CliRunner().invoke(
        main,
        [*args, "--variant", "drogon-e", "--out", str(ft), "--init-from", str(pre), *FAST],
    )
    assert r.exit_code == 0, r.output
    from drogon.checkpoint import read_metadata

    assert read_metadata(ft)[1]["init_from"] == str(pre)
    r = CliRunner().invoke(main, [*args[:4], "nope", "--out", str(tmp_path / "x"), *FAST])
    assert r.exit_code == 2 and "unknown ETH/UCY scene 'nope'" in r.output
    r = CliRunner().invoke(
        main,
        ["train", "--data", str(tmp_path / "ds"), "--min-peds", "1", "--out", str(tmp_path / "y")],
    )
    assert r.exit_code == 2 and "--min-peds is for --data ethucy:PATH only" in r.output
