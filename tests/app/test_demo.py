"""The main job end to end on a tiny configuration: every stage writes its part of the report."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

pytestmark = [pytest.mark.sumo, pytest.mark.slow]


def test_demo_writes_a_complete_report(tmp_path: Path):
    import torch

    from app.demo import DemoConfig, run_demo

    torch.set_num_threads(1)
    cfg = DemoConfig(
        scenarios=("t-junction",),
        episodes=1,
        duration_s=8.0,
        workers=1,
        closed_loop_episodes=1,
        sample_pictures=1,
    )
    report = run_demo(tmp_path / "demo", cfg)
    text = report.read_text()
    for heading in (
        "## 1. Scenarios",
        "## 2. Synthetic dataset",
        "## 3. Dataset statistics",
        "## 4. Prediction",
        "## 5. Closed loop",
    ):
        assert heading in text, heading
    assert "DROGON-Prob-20" in text and "Const-Vel" in text
    assert re.search(r"\| prediction \| drogon \| lidar \| 1 \|", text)  # DROGON, LiDAR frames
    links = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text)
    names = {Path(x).name for x in links}
    assert {"predictions.png", "closed_loop.png", "episode_0.gif"} <= names
    for rel in links:  # every picture the report shows exists and is not empty
        f = report.parent / rel
        assert f.is_file() and f.stat().st_size > 1000, rel
    assert "Total wall time" in text
