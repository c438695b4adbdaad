"""The bench's shell scripts refuse bad settings by name, before they run or write anything."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def _run(script: str, tmp_path: Path, stage: str = "", **env: str) -> subprocess.CompletedProcess:
    full = {
        **os.environ,
        "PY": sys.executable,
        "DS": str(tmp_path / "no-drogon-sim"),  # never reached: each case fails before
        "RUNS": str(tmp_path / "runs"),
        **env,
    }
    args = ["bash", str(ROOT / "bench" / script)] + ([stage] if stage else [])
    return subprocess.run(args, env=full, capture_output=True, text=True, timeout=60)


def test_pick_refuses_an_unknown_kind_of_setting(tmp_path):
    r = _run(
        "pick_planner_setting.sh", tmp_path, "pick",
        SETTING_OF="planer", NAME="x", CONFIG="{}", SEEDS="15",
    )  # fmt: skip
    assert r.returncode == 2
    assert "SETTING_OF=planer: expected planner or drogon" in r.stderr


def test_pick_refuses_the_suites_seeds_and_a_config_that_is_no_object(tmp_path):
    for kind in ("planner", "drogon"):
        r = _run(
            "pick_planner_setting.sh", tmp_path, "pick",
            SETTING_OF=kind, NAME="x", CONFIG='{"exits": "lane"}', SEEDS="15 3",
        )  # fmt: skip
        assert r.returncode == 2 and "seed 3 is one of the suite's (0-6)" in r.stderr
    r = _run("pick_planner_setting.sh", tmp_path, "pick", NAME="x", CONFIG="[1]", SEEDS="15")
    assert r.returncode == 2 and "CONFIG=[1]: expected a JSON object" in r.stderr
    assert not list((tmp_path / "runs").glob("*.json"))


def test_confirm_seeds_refuses_a_seed_that_was_tuned_on(tmp_path):
    r = _run("confirm_seeds.sh", tmp_path, SEEDS="20 12")
    assert r.returncode == 2
    assert "seed 12 has been tuned or judged on" in r.stderr
