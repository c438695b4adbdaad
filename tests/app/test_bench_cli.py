"""``drogon-sim bench``: the table's rows and columns, goals, and bad input."""

from __future__ import annotations

import json

import pytest
from click.testing import CliRunner

from app.bench.registry import BENCHMARKS, resolve_names
from app.bench.table import COLUMNS, BenchRow, Goal, format_markdown, format_number
from app.cli import main


def _table_lines(md: str) -> list[list[str]]:
    """Cells of every line of the Markdown table in ``md`` (header first)."""
    lines = [ln for ln in md.splitlines() if ln.startswith("| ")]
    return [[c.strip() for c in ln.strip("|").split(" | ")] for ln in lines]


def test_goal_checks_and_met() -> None:
    row = BenchRow(
        "x",
        "latency",
        40.0,
        "ms",
        baseline="loop",
        baseline_value=160.0,
        ratio=4.0,
        goals=(Goal("value", "<=", 50.0), Goal("ratio", ">=", 5.0)),
    )
    assert [g.check(row) for g in row.goals] == [True, False]
    assert row.met is False
    ok = BenchRow("x", "rate", 120.0, "frames/s", goals=(Goal("value", ">=", 100.0),))
    assert ok.met is True
    assert BenchRow("x", "no goal", 1.0, "s").met is None
    unmeasured = BenchRow("x", "skipped", None, "m", goals=(Goal("value", ">=", 0.0),))
    assert unmeasured.met is None
    extra = BenchRow("x", "builds", 0.2, "s", goals=(Goal("fails", "<=", 0),), extra={"fails": 1})
    assert extra.met is False
    with pytest.raises(KeyError, match="unknown figure 'nope'"):
        BenchRow("x", "y", 1.0, "s", goals=(Goal("nope", ">=", 0),)).met  # noqa: B018
    with pytest.raises(ValueError, match="Goal.op must be one of"):
        Goal("value", ">", 1.0)


def test_format_markdown_cells() -> None:
    rows = [
        BenchRow(
            "record",
            "recorded frames/s",
            1416.5,
            "frames/s",
            baseline="bare SUMO step",
            baseline_value=3442.9,
            ratio=1416.5 / 3442.9,
            goal=">= 2,000 frames/s per worker",
            goals=(Goal("value", ">=", 2000.0),),
        ),
        BenchRow("ethucy", "a | b", None, "m", note="skipped: no data"),
    ]
    lines = _table_lines(format_markdown(rows))
    assert lines[0] == list(COLUMNS)
    assert lines[1] == [
        "record",
        "recorded frames/s",
        "1,416 frames/s",
        "3,443 frames/s (bare SUMO step)",
        "0.41x",
        ">= 2,000 frames/s per worker",
        "missed",
    ]
    assert lines[2] == ["ethucy", "a \\| b", "- (skipped: no data)", "-", "-", "-", "-"]
    assert [format_number(x) for x in (12345.6, 123.4, 12.34, 1.234, 0.1234)] == [
        "12,346",
        "123",
        "12.3",
        "1.23",
        "0.123",
    ]


def test_resolve_names_order_and_unknown() -> None:
    assert resolve_names([]) == list(BENCHMARKS)
    assert resolve_names(["lidar", "record"]) == ["record", "lidar"]
    with pytest.raises(KeyError, match=r"unknown benchmark\(s\) \['nope'\]; known: \["):
        resolve_names(["record", "nope"])


def test_cli_rejects_unknown_name_and_folder(tmp_path) -> None:
    r = CliRunner().invoke(main, ["bench", "--quick", "--only", "record,nope"])
    assert r.exit_code == 2
    assert "unknown benchmark(s) ['nope']" in r.output and "lidar" in r.output
    r = CliRunner().invoke(
        main, ["bench", "--quick", "--only", "scenarios", "--out", str(tmp_path)]
    )
    assert r.exit_code == 2
    assert "is a directory" in r.output


@pytest.mark.sumo
def test_quick_only_two_benchmarks(tmp_path) -> None:
    md, js = tmp_path / "out" / "bench.md", tmp_path / "bench.json"
    r = CliRunner().invoke(
        main,
        ["bench", "--quick", "--only", "scenarios", "--only", "inference"]
        + ["--out", str(md), "--json", str(js)],
    )
    assert r.exit_code == 0, r.output
    text = md.read_text()
    assert "quick sizes" in text
    lines = _table_lines(text)
    assert lines[0] == list(COLUMNS)
    body = lines[1:]
    assert [c[0] for c in body] == ["scenarios", "inference"]
    assert all(len(c) == len(COLUMNS) for c in body)

    data = json.loads(js.read_text())
    assert data["sizes"] == "quick" and data["errors"] == {}
    assert set(data["wall_s"]) == {"scenarios", "inference"}
    sc, inf = data["rows"]
    assert sc["extra"]["built"] == 3 and sc["extra"]["build_failures"] == 0
    assert sc["met"] is True and body[0][-1] == "met"
    # Latency row: ratio is the loop's time over the shared one, goals <= 50 ms and >= 5x.
    assert inf["unit"] == "ms" and "16 agents K=20" in inf["measures"]
    assert inf["ratio"] == pytest.approx(inf["baseline_value"] / inf["value"])
    assert inf["value"] > 0 and inf["baseline_value"] > 0
    assert len(inf["runs"]) == 2
    assert inf["met"] is (inf["value"] <= 50.0 and inf["ratio"] >= 5.0)
    assert body[1][-1] == ("met" if inf["met"] else "missed")
    assert body[1][4] == f"{inf['ratio']:.2f}x"


@pytest.mark.sumo
def test_update_replaces_only_the_benchmarks_run_now(tmp_path) -> None:
    md, js = tmp_path / "bench.md", tmp_path / "bench.json"
    run = lambda *a: CliRunner().invoke(main, ["bench", "--quick", *a])  # noqa: E731
    assert run("--only", "inference,scenarios", "--json", str(js)).exit_code == 0
    first = json.loads(js.read_text())
    r = run("--only", "scenarios", "--json", str(js), "--update", "--out", str(md))
    assert r.exit_code == 0, r.output
    data = json.loads(js.read_text())
    # table order kept; the inference row and its details are the first run's
    assert [row["bench"] for row in data["rows"]] == ["scenarios", "inference"]
    assert data["rows"][1] == first["rows"][1]
    assert data["details"]["inference"] == first["details"]["inference"]
    assert set(data["created_by_bench"]) == {"scenarios", "inference"}
    assert data["total_wall_s"] == pytest.approx(sum(data["wall_s"].values()))
    assert [c[0] for c in _table_lines(md.read_text())[1:]] == ["scenarios", "inference"]
    # bad input: nothing to update, or rows of other sizes
    assert "--update needs --json" in run("--only", "scenarios", "--update").output
    js.write_text(json.dumps({**first, "sizes": "full"}))
    r = run("--only", "scenarios", "--json", str(js), "--update")
    assert r.exit_code == 2 and "rows of different sizes are not mixed" in r.output
    assert json.loads(js.read_text())["sizes"] == "full"  # left as it was


def run_quick_bench(tmp_path) -> tuple[dict, str]:
    """``drogon-sim bench --quick``: (the JSON, the printed output)."""
    js = tmp_path / "bench.json"
    r = CliRunner().invoke(main, ["bench", "--quick", "--json", str(js)])
    assert r.exit_code == 0, r.output
    return json.loads(js.read_text()), r.output


@pytest.mark.slow
@pytest.mark.sumo
def test_quick_run_of_every_benchmark(tmp_path) -> None:
    """The CI smoke run: every benchmark at quick sizes, one row or more each."""
    data, output = run_quick_bench(tmp_path)
    assert data["errors"] == {}
    benches = [row["bench"] for row in data["rows"]]
    assert sorted(set(benches), key=list(BENCHMARKS).index) == list(BENCHMARKS)
    body = _table_lines(output)[1:]
    assert [c[0] for c in body] == benches
    for row in data["rows"]:
        if row["note"].startswith("skipped"):
            continue
        assert row["value"] is not None and row["value"] > 0, row
        if row["baseline_value"] is not None:
            assert row["ratio"] > 0


@pytest.mark.timing
@pytest.mark.slow
@pytest.mark.sumo
def test_quick_run_takes_under_a_minute(tmp_path) -> None:
    """Quick sizes stay a smoke test; with 16 agents the shared Stage 1 beats the loop."""
    data, _ = run_quick_bench(tmp_path)
    assert data["total_wall_s"] < 60.0
    inf = next(row for row in data["rows"] if row["bench"] == "inference")
    assert inf["baseline_value"] > inf["value"]
