"""``bench/planner_sweep.py``: the grid, its checks, and a resumable run."""

from __future__ import annotations

import json

import pytest

from tests.conftest import load_bench_script


@pytest.fixture(scope="module")
def sweep():
    return load_bench_script("planner_sweep")


def test_grid_is_the_product_over_the_fixed_settings(sweep):
    grid = sweep.parse_grid(["body=boxes,discs", "safety_margin_m=1.0,0.5"])
    assert grid == {"body": ["boxes", "discs"], "safety_margin_m": [1.0, 0.5]}
    points = sweep.grid_points(grid, sweep.parse_set(["max_risk=0.2"]))
    assert len(points) == 4
    assert points[1] == {"max_risk": 0.2, "body": "boxes", "safety_margin_m": 0.5}
    assert {p["body"] for p in points[2:]} == {"discs"}


@pytest.mark.parametrize(
    ("grid", "match"),
    [
        (["safety_margin_m"], "expected NAME=V1,V2"),
        (["max_risk=0.1", "max_risk=0.2"], "given twice"),
        (["max_rsk=0.1,0.2"], r"unknown parameter\(s\) \['max_rsk'\]"),
        (["body=boxes,capsules"], "unknown body model 'capsules'"),
    ],
)
def test_bad_grid_is_refused_before_anything_runs(sweep, grid, match):
    with pytest.raises(ValueError, match=match):
        sweep.grid_points(sweep.parse_grid(grid), {})


@pytest.mark.sumo
@pytest.mark.slow
def test_sweep_writes_every_point_and_resumes(sweep, tmp_path, capsys):
    out = tmp_path / "sweep.json"
    args = [
        "--grid", "max_risk=0.1,0.3", "--predictors", "const-vel", "--scenarios", "priority-4way",
        "--episodes", "1", "--time-limit-s", "4", "--workers", "1", "--json", str(out),
    ]  # fmt: skip
    assert sweep.main(args) == 0
    res = json.loads(out.read_text())
    assert [p["params"] for p in res["points"]] == [{"max_risk": 0.1}, {"max_risk": 0.3}]
    for p in res["points"]:
        assert p["settings"]["max_risk"] == p["params"]["max_risk"]
        assert p["settings"]["body"] == "boxes"
        assert p["rows"]["const-vel"]["episodes"] == 1
    # one future per agent: the risk limit changes nothing
    a, b = (p["rows"]["const-vel"] for p in res["points"])
    assert a["route_progress"] == b["route_progress"]
    # run again: both points are skipped, the file is unchanged
    before = out.read_text()
    assert sweep.main(args) == 0
    assert "skipped" in capsys.readouterr().out and out.read_text() == before
    # other settings into the same file: refused, the file kept
    with pytest.raises(SystemExit):
        sweep.main([*args[:-2], "--episodes", "2", "--json", str(out)])
    assert out.read_text() == before


def test_an_unknown_predictor_is_refused_before_anything_runs(sweep, tmp_path, capsys):
    out = tmp_path / "s.json"
    args = ["--grid", "max_risk=0.1", "--predictors", "const-vl", "--json", str(out)]
    with pytest.raises(SystemExit):
        sweep.main(args)
    assert "unknown predictor 'const-vl'" in capsys.readouterr().err and not out.exists()
