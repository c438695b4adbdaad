"""`drogon-sim evaluate --data ethucy:PATH` runs the ETH/UCY protocol on the shipped files."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from click.testing import CliRunner

from envs.cli import main

ETHUCY = Path(__file__).resolve().parents[3] / "shared" / "data" / "ethucy" / "datasets"


@pytest.mark.skipif(not ETHUCY.is_dir(), reason="ETH/UCY data not beside the checkout")
def test_const_vel_zara1_table(tmp_path):
    out = tmp_path / "r.json"
    res = CliRunner().invoke(
        main,
        [
            "evaluate",
            "--predictor",
            "const-vel",
            "--data",
            f"ethucy:{ETHUCY}",
            "--scene",
            "zara1",
            "--json",
            str(out),
        ],
    )
    assert res.exit_code == 0, res.output
    assert "zara1" in res.output and "0.431 / 0.960" in res.output
    rows = json.loads(out.read_text())["Const-Vel"]
    assert rows[0]["scene"] == "zara1" and abs(rows[0]["ade_m"] - 0.431) < 1e-3


def test_unknown_scene_is_a_usage_error(tmp_path):
    res = CliRunner().invoke(
        main,
        [
            "evaluate",
            "--predictor",
            "const-vel",
            "--data",
            f"ethucy:{tmp_path}",
            "--scene",
            "atlantis",
        ],
    )
    assert res.exit_code == 2 and "unknown ETH/UCY scene" in res.output
