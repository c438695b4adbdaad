"""bench/body_heading_fit.py: the planner's body models scored on SUMO's true paths."""

from __future__ import annotations

import importlib.util
import json
import math
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.sumo

BENCH = Path(__file__).resolve().parents[2] / "bench"


@pytest.fixture(scope="module")
def fit():
    spec = importlib.util.spec_from_file_location("body_heading_fit", BENCH / "body_heading_fit.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _arc(radius: float, length: float, n: int) -> dict[str, np.ndarray]:
    """One window of a body whose centre runs on a circle, SUMO's heading its tangent."""
    ang = np.linspace(0.0, 0.1 * n * 10.0 / radius, n + 1)  # 10 m/s
    xy = radius * np.stack([np.sin(ang), 1.0 - np.cos(ang)], -1)
    return {
        "pos0": xy[:1],
        "yaw0": ang[:1],
        "fut": xy[None, 1:],
        "yaw": ang[None, 1:],
        "length": np.array([length]),
    }


def test_a_tangent_heading_scores_zero_and_a_lagging_one_does_not(fit):
    w = _arc(20.0, 4.5, 25)
    assert fit.end_errors(w, w["yaw"]).item() == pytest.approx(0.0, abs=1e-12)
    lag = fit.end_errors(w, w["yaw"] - math.radians(10.0)).item()
    assert lag == pytest.approx(2.25 * math.sin(math.radians(10.0)))
    # on a circle the tangent heading is the tangent, up to the last step (no step after)
    tangent = fit.model_headings(w, 0.0, 0.0, "tangent")[:, :-1]
    c = fit.end_errors({**w, "yaw": w["yaw"][:, :-1]}, tangent)
    assert c.item() < 1e-9
    step = fit.end_errors(w, fit.model_headings(w, 0.0, 0.0, "step")).item()
    assert step > 0.01  # the step's direction lags by half a step
    assert fit.end_errors(w, fit.model_headings(w, 4.0, 0.25)).item() > step  # the axle more


def test_main_writes_every_setting_and_names_bad_input(fit, tmp_path, capsys):
    out = tmp_path / "fit.json"
    argv = ["--scenarios", "priority-4way", "--seconds", "40", "--seeds", "0", "--json", str(out)]
    assert fit.main(argv) == 0
    d = json.loads(out.read_text())
    assert [r["setting"] for r in d["rows"]] == [s[0] for s in fit.SETTINGS]
    first = d["rows"][0]
    assert sum(first[g]["windows"] for g in first if isinstance(first[g], dict)) > 0
    with pytest.raises(SystemExit):
        fit.main(["--seeds", "x"])
    assert "--seeds" in capsys.readouterr().err
