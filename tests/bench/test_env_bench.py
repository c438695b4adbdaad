"""The env throughput bench's split of the wall time into SUMO's own step and the rest."""

from __future__ import annotations

import importlib.util
import json
import time
from pathlib import Path

import pytest

from app.bench.env import _rates, run_runner, run_sumo
from scenarios.build import build
from scenarios.presets import get_preset
from sim.runner import SumoSimulation

pytestmark = pytest.mark.sumo

BENCH = Path(__file__).resolve().parents[2] / "bench"


@pytest.fixture(scope="module")
def urban(tmp_path_factory):
    return build(get_preset("urban-4way-signal"), tmp_path_factory.mktemp("scen") / "urban")


def test_sumo_wall_time_counts_steps_and_fast_forwards(urban):
    with SumoSimulation(urban.sumocfg, seed=0) as sim:
        assert sim.sumo_wall_s == 0.0
        t0 = time.perf_counter()
        sim.fast_forward(5.0)
        after_ff = sim.sumo_wall_s
        for _ in range(20):
            sim.step()
        wall = time.perf_counter() - t0
    assert 0.0 < after_ff < sim.sumo_wall_s <= wall


def test_rates_share_only_when_sumo_was_timed():
    assert "sumo_share" not in _rates(10.0, 100, 2.0, 2.0, 1)
    assert _rates(10.0, 100, 2.0, 2.0, 1, sumo_s=0.5)["sumo_share"] == pytest.approx(0.25)


@pytest.mark.parametrize("case", ["env", "runner"])
def test_bench_cases_report_a_share_of_their_wall_time(case):
    r = (
        run_sumo("urban-4way-signal", "idm", "const-vel", 2.0, 0.5, 0)
        if case == "env"
        else run_runner("urban-4way-signal", 0.1, 0)
    )
    assert 0.0 < r["sumo_share"] < 1.0
    assert r["sim_s_per_wall_s"] > 0.0


def test_sumo_step_split_times_both_kinds_of_step(tmp_path):
    spec = importlib.util.spec_from_file_location("sumo_step_split", BENCH / "sumo_step_split.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    out = tmp_path / "split.json"
    assert mod.main(["--episodes", "2", "--json", str(out)]) == 0
    d = json.loads(out.read_text())["sumo_step_ms"]
    assert set(d) == {"full env step", "simulation step alone"}
    # blocks of 10 alternate, the first of each left out: the two kinds take turns
    assert all(r["steps"] > 0 and r["median"] > 0.0 for r in d.values())
    assert abs(d["full env step"]["steps"] - d["simulation step alone"]["steps"]) <= 2 * 9


def _env_ab():
    spec = importlib.util.spec_from_file_location("env_ab", BENCH / "env_ab.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_env_ab_times_both_trees_and_names_bad_input(tmp_path, capsys):
    mod = _env_ab()
    out = tmp_path / "ab.json"
    assert mod.main(["--base", "HEAD", "--rounds", "1", "--steps", "30", "--planners", "idm",
                     "--json", str(out)]) == 0  # fmt: skip
    d = json.loads(out.read_text())
    (row,) = d["rows"]
    assert row["planner"] == "idm" and len(row["base_runs_ms"]) == len(row["tree_runs_ms"]) == 1
    assert row["base_ms_per_step"] > 0 and row["tree_ms_per_step"] > 0
    assert row["speedup"] == pytest.approx(row["base_ms_per_step"] / row["tree_ms_per_step"])
    for argv, msg in (
        (["--base", "no-such-revision"], "no-such-revision"),
        (["--planners", "idm,warp"], "warp"),
    ):
        with pytest.raises(SystemExit):
            mod.main(argv)
        assert msg in capsys.readouterr().err
