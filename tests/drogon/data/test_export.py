"""Synthetic dataset -> H3D layout -> H3D reader: the same tracks, labels and BEV."""

from __future__ import annotations

import numpy as np
import pytest

from drogon.data.export_cli import export_h3d
from drogon.data.h3d_samples import h3d_report, load_h3d
from sim.conventions import BevGrid
from sim.dataset import SyntheticDataset, read_tracks
from sim.generate import GenerateConfig, generate
from sim.windows import WindowConfig

pytestmark = pytest.mark.sumo

WIN = {"tau": 5, "delta": 10, "stride": 10, "grid": {"size_px": 64, "res_m": 1.0}}


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    root = tmp_path_factory.mktemp("exp")
    cfg = GenerateConfig.from_dict(
        {
            "record": {"warmup_s": 20.0, "duration_s": 6.0, "max_egos": 1, "min_ego_frames": 30},
            "windows": WIN,
            "lidar": {"azimuth_step_deg": 1.0, "num_beams": 32},
        }
    )
    generate("urban-4way-signal", 1, root / "ds", seed=2, config=cfg, progress=False)
    dirs = export_h3d(root / "ds", root / "h3d", progress=False)
    return root, dirs


def test_export_is_readable_and_matches(exported):
    root, dirs = exported
    assert len(dirs) == 1
    report = h3d_report(root / "h3d")
    assert "pointcloud" in report and "OK" in report
    syn = SyntheticDataset(root / "ds")
    tracks = read_tracks(next((root / "ds" / "shards").glob("*.h5")))
    w = WindowConfig(tau=5, delta=10, stride=10, grid=BevGrid(64, 1.0))
    real = load_h3d(root / "h3d", windows=w, sensor_height_m=1.8, intensity_max=1.0)
    assert len(real) >= 1
    s_real = real[0]
    s_syn = syn[0]
    # Same ego, same window, same targets (the reader names the sensor carrier "ego").
    ids_syn = [tracks.agent_ids[i] for i in s_syn.meta["agent_rows"]]
    ego_id = tracks.agent_ids[s_syn.meta["ego_row"]]
    assert len(s_real.meta["agent_ids"]) == len(ids_syn)
    for k, aid in enumerate(s_real.meta["agent_ids"]):
        aid = ego_id if aid == "ego" else aid
        assert aid in ids_syn, f"{aid} not among the synthetic targets {ids_syn}"
        j = ids_syn.index(aid)
        np.testing.assert_allclose(s_real.future_xy_m[k], s_syn.future_xy_m[j], atol=2e-3)
        np.testing.assert_array_equal(s_real.future_valid[k], s_syn.future_valid[j])
        assert s_real.zone[k] == s_syn.zone[j]
    # The BEV frames come from the same clouds through the same projection.
    assert np.abs(s_real.bev - s_syn.bev).mean() < 0.01
