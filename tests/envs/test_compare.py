"""Paired comparison of closed-loop arms (envs.compare, drogon-sim compare)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from envs.compare import (
    Arm,
    CompareError,
    compare,
    markdown,
    mcnemar_exact_p,
    plot_compare,
    sign_flip_p,
    stratified_bootstrap_ci,
    verdict,
)

ROOT = Path(__file__).resolve().parents[2]


def _row(planner, predictor, scenario, episode, seed, arrived, collided=0.0, t=None):
    return {
        "planner": planner,
        "predictor": predictor,
        "scenario": scenario,
        "episode": episode,
        "seed": seed,
        "route_completion": float(arrived),
        "collision": float(collided),
        "time_to_goal_s": (t if t is not None else 20.0) if arrived else None,
        "score": 0.5 + 0.4 * arrived,
    }


def _suite(path: Path, rows: list[dict], suite_seed: int = 0, env=None) -> str:
    cfg = {"seed": suite_seed, "env": env or {"time_limit_s": 40}, "egos": 1}
    path.write_text(json.dumps({"config": cfg, "rows": rows, "table": []}))
    return str(path)


def test_mcnemar_exact_p_matches_the_binomial_tail():
    assert mcnemar_exact_p(0, 6) == pytest.approx(2 / 64)
    assert mcnemar_exact_p(6, 1) == pytest.approx(2 * (1 + 7) / 128)
    assert mcnemar_exact_p(0, 0) == 1.0
    assert mcnemar_exact_p(3, 3) == 1.0
    assert mcnemar_exact_p(1, 9) == mcnemar_exact_p(9, 1)
    with pytest.raises(ValueError, match="discordant"):
        mcnemar_exact_p(-1, 2)


def test_bootstrap_interval_holds_the_mean_and_is_seeded():
    rng = np.random.default_rng(3)
    diff = rng.normal(1.0, 2.0, 300)
    strata = np.array(["a", "b", "c"] * 100, dtype=object)
    lo, hi = stratified_bootstrap_ci(diff, strata, 4000, np.random.default_rng(0))
    assert lo < diff.mean() < hi
    # about +-1.96 standard errors
    assert hi - lo == pytest.approx(2 * 1.96 * diff.std() / math.sqrt(300), rel=0.25)
    again = stratified_bootstrap_ci(diff, strata, 4000, np.random.default_rng(0))
    assert again == (lo, hi)


def test_sign_flip_p_separates_an_effect_from_none():
    rng = np.random.default_rng(1)
    assert sign_flip_p(rng.normal(1.0, 1.0, 100), 2000, rng) < 0.01
    assert sign_flip_p(np.zeros(50), 2000, rng) == 1.0


def test_pairs_by_episode_across_suite_seeds(tmp_path):
    # Suite seed 0: A arrives in 10 of 20 episodes, B in all; seed 1 the same.
    files = []
    for s in (0, 1):
        rows = []
        for ep in range(20):
            for sc in ("x", "y"):
                seed = 1000 * s + 10 * ep + (sc == "y")
                rows.append(_row("p", "a", sc, ep, seed, arrived=ep % 2, t=20.0))
                rows.append(_row("p", "b", sc, ep, seed, arrived=1, t=18.0))
        files.append(_suite(tmp_path / f"s{s}.json", rows, suite_seed=s))
    out = compare(
        Arm.parse("p:a"), Arm.parse("p:b"), files, resamples=500, by_scenario=True, by_seed=True
    )
    assert out["pairs"] == 80 and out["suite_seeds"] == [0, 1]
    rc = out["metrics"]["route_completion"]
    assert rc["a"] == pytest.approx(0.5) and rc["b"] == 1.0
    assert rc["test"] == "mcnemar" and (rc["only_a"], rc["only_b"]) == (0, 40)
    assert rc["p"] == pytest.approx(2 * 0.5**40)
    assert rc["ci"][0] > 0 and verdict("route_completion", rc) == "B better"
    ttg = out["metrics"]["time_to_goal_s"]  # only where both arrived
    assert ttg["pairs"] == 40 and ttg["diff"] == pytest.approx(-2.0)
    assert verdict("time_to_goal_s", ttg) == "B better"  # lower is better
    assert out["metrics"]["collision"]["p"] == 1.0
    assert set(out["by_scenario"]) == {"x", "y"}
    assert out["by_scenario"]["x"]["route_completion"]["pairs"] == 40
    assert set(out["by_seed"]) == {"0", "1"}
    for by in out["by_seed"].values():
        assert by["route_completion"]["pairs"] == 40
        assert (by["route_completion"]["only_a"], by["route_completion"]["only_b"]) == (0, 20)
    table = markdown(out)
    assert "McNemar (0 A only, 40 B only)" in table and "B better" in table
    assert "| 50.0% | 100.0% | +50.0 pp |" in table  # rates in % and points
    assert "| 20.00 s | 18.00 s | -2.00 s |" in table  # times in seconds


def test_an_arm_from_its_own_file_and_unpaired_episodes(tmp_path):
    base = [_row("p", "a", "x", ep, ep, arrived=1) for ep in range(10)]
    variant = [_row("p", "a", "x", ep, ep, arrived=ep < 8) for ep in range(12)]
    f1 = _suite(tmp_path / "base.json", base)
    f2 = _suite(tmp_path / "variant.json", variant)
    out = compare(Arm.parse("p:a"), Arm.parse(f"p:a@{f2}"), [f1], resamples=200)
    assert out["pairs"] == 10 and out["only_in_b"] == 2
    assert out["metrics"]["route_completion"]["only_a"] == 2
    assert "variant.json" in out["b"]


def test_identical_arms_are_alike(tmp_path):
    rows = [_row("p", n, "x", ep, ep, arrived=ep % 3 != 0) for ep in range(30) for n in "ab"]
    out = compare(Arm.parse("p:a"), Arm.parse("p:b"), [_suite(tmp_path / "s.json", rows)])
    for stats in out["metrics"].values():
        assert stats["diff"] == 0.0 and stats["p"] == 1.0 and stats["ci"] == [0.0, 0.0]


def test_bad_input_is_named(tmp_path):
    rows = [_row("p", n, "x", ep, ep, arrived=1) for ep in range(5) for n in "ab"]
    f = _suite(tmp_path / "s.json", rows)
    with pytest.raises(CompareError, match="the pairs there: p:a, p:b"):
        compare(Arm.parse("p:a"), Arm.parse("p:zz"), [f])
    with pytest.raises(CompareError, match="PLANNER:PREDICTOR"):
        Arm.parse("drogon")
    with pytest.raises(CompareError, match="no file after"):
        Arm.parse("p:a@")
    with pytest.raises(CompareError, match="unknown metric"):
        compare(Arm.parse("p:a"), Arm.parse("p:b"), [f], metrics=("nope",))
    with pytest.raises(CompareError, match="appears twice"):
        compare(Arm.parse("p:a"), Arm.parse("p:b"), [f, f])
    other = _suite(tmp_path / "o.json", rows, env={"time_limit_s": 60})
    with pytest.raises(CompareError, match="time_limit_s"):
        compare(Arm.parse("p:a"), Arm.parse(f"p:b@{other}"), [f])
    elsewhere = _suite(tmp_path / "e.json", [_row("p", "b", "x", 9, 99, arrived=1)])
    with pytest.raises(CompareError, match="share no episode"):
        compare(Arm.parse("p:a"), Arm.parse(f"p:b@{elsewhere}"), [f])
    (tmp_path / "bad.json").write_text("{")
    with pytest.raises(CompareError, match="not JSON"):
        compare(Arm.parse("p:a"), Arm.parse("p:b"), [str(tmp_path / "bad.json")])
    (tmp_path / "table.json").write_text(json.dumps({"rows": 3}))
    with pytest.raises(CompareError, match="not a closed-loop suite result"):
        compare(Arm.parse("p:a"), Arm.parse("p:b"), [str(tmp_path / "table.json")])
    with pytest.raises(CompareError, match="no such file"):
        compare(Arm.parse("p:a"), Arm.parse("p:b"), [str(tmp_path / "missing.json")])
    with pytest.raises(CompareError, match="resamples"):
        compare(Arm.parse("p:a"), Arm.parse("p:b"), [f], resamples=10)


def test_agrees_with_the_suite_table():
    """On the shipped 200-episode suite, each arm's mean is that row of the suite table."""
    path = ROOT / "bench/results/closed_loop_suite.json"
    data = json.loads(path.read_text())
    table = {(r["planner"], r["predictor"]): r for r in data["table"]}
    out = compare(
        Arm.parse("prediction:const-vel"), Arm.parse("prediction:drogon"), [str(path)],
        resamples=200,
    )  # fmt: skip
    assert out["pairs"] == int(table["prediction", "drogon"]["episodes"])
    for m in ("collision", "route_completion", "comfort", "score"):
        assert out["metrics"][m]["a"] == pytest.approx(table["prediction", "const-vel"][m])
        assert out["metrics"][m]["b"] == pytest.approx(table["prediction", "drogon"][m])


def test_cli_writes_table_json_and_plot(tmp_path):
    from app.cli import main

    rows = [
        _row("p", n, "x", ep, ep, arrived=(n == "b") or ep % 2, collided=(n == "a") and ep == 0)
        for ep in range(40)
        for n in "ab"
    ]
    f = _suite(tmp_path / "s.json", rows)
    res = CliRunner().invoke(
        main,
        ["compare", f, "--a", "p:a", "--b", "p:b", "--resamples", "300",
         "--json", str(tmp_path / "c.json"), "--plot", str(tmp_path / "c.png")],
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    assert "40 paired episodes" in res.output and "| route_completion | 40 |" in res.output
    out = json.loads((tmp_path / "c.json").read_text())
    assert out["metrics"]["collision"]["only_a"] == 1
    assert (tmp_path / "c.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    res = CliRunner().invoke(main, ["compare", f, "--a", "p:a", "--b", "p:nope"])
    assert res.exit_code == 2 and "p:nope" in res.output


def test_plot_needs_a_value(tmp_path):
    empty = {"a": "x", "b": "y", "metrics": {"collision": {"diff": None}}}
    with pytest.raises(CompareError, match="nothing to plot"):
        plot_compare(empty, tmp_path / "p.png")
