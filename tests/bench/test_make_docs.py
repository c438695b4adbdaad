"""``bench/make_docs.py``: the committed pages match bench/results, and bad markers fail."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.conftest import load_bench_script

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def make_docs():
    return load_bench_script("make_docs")


def test_committed_pages_are_up_to_date(make_docs):
    stale = make_docs.stale()
    assert not stale, (
        f"{sorted(str(p.relative_to(ROOT)) for p in stale)} differ from bench/results; "
        "run `make docs`"
    )


def test_every_table_is_used_and_reads_existing_json(make_docs):
    text = "".join(p.read_text() for p in make_docs.pages())
    for name, r in make_docs.RENDERERS.items():
        assert f"<!-- BEGIN results:{name} -->" in text, f"table {name!r} is on no page"
        for source in r.sources:
            assert (make_docs.RESULTS / source).is_file(), (name, source)
    assert "<!-- BEGIN results:headline -->" in (ROOT / "README.md").read_text()


def test_fill_rewrites_only_between_markers(make_docs):
    name = next(iter(make_docs.RENDERERS))
    page = f"before\n<!-- BEGIN results:{name} -->\nold 1.23\n<!-- END results:{name} -->\nafter\n"
    out = make_docs.fill(page, "page.md")
    assert out.startswith(f"before\n<!-- BEGIN results:{name} -->\n")
    assert out.endswith(f"<!-- END results:{name} -->\nafter\n")
    assert "old 1.23" not in out and make_docs.RENDERERS[name]() in out
    assert make_docs.fill(out, "page.md") == out  # a second run changes nothing


def test_unknown_and_unclosed_markers_are_errors(make_docs):
    with pytest.raises(KeyError, match=r"page.md: unknown table 'nope'.*known: \["):
        make_docs.fill("<!-- BEGIN results:nope -->\n<!-- END results:nope -->\n", "page.md")
    with pytest.raises(ValueError, match="1 BEGIN results markers but 0 matched END"):
        make_docs.fill("<!-- BEGIN results:bench -->\nno end\n", "page.md")
    with pytest.raises(ValueError, match="registered twice"):
        make_docs.renderer("bench")(lambda: "")


def test_formatting_helpers(make_docs):
    assert [make_docs.num(x) for x in (12345.6, 123.4, 12.34, 1.234, 0.1234)] == [
        "12,346",
        "123",
        "12.3",
        "1.23",
        "0.123",
    ]
    assert make_docs.num(None) == "-" and make_docs.num(0.80833, 3) == "0.808"
    assert make_docs.pct(0.055) == "5.5%" and make_docs.pair(1.2216, 2.8912) == "1.22 / 2.89"
    assert (
        make_docs.md_table(["a", "b"], [["x|y", "2"]], "lr")
        == "| a | b |\n|---|---:|\n| x\\|y | 2 |"
    )


def test_pooled_rows_pool_each_pairs_episodes_over_seeds(make_docs):
    a, b = "closed_loop_suite_seed1.json", "closed_loop_suite_seed2.json"
    pooled = {r["predictor"]: r for r in make_docs.pooled_rows(a, b)}
    assert sorted(pooled) == ["const-vel", "drogon"]
    for pred, r in pooled.items():
        one = [
            next(x for x in make_docs.load(f)["table"] if x["predictor"] == pred) for f in (a, b)
        ]
        assert r["episodes"] == one[0]["episodes"] + one[1]["episodes"]
        for m in ("collision", "route_completion", "comfort"):  # equal episodes: the mean
            assert r[m] == pytest.approx(0.5 * (one[0][m] + one[1][m]))
    # the seed-0 suite holds more pairs (IDM, Oracle) than seed 1's
    with pytest.raises(ValueError, match="other .planner, predictor. pairs"):
        make_docs.pooled_rows("closed_loop_suite.json", a)


def test_pooled_rows_refuse_suites_run_with_other_settings(make_docs, monkeypatch):
    real = make_docs.load
    a = "closed_loop_suite_seed1.json"
    other = {**real(a), "config": {**real(a)["config"], "episodes": 7}}
    monkeypatch.setattr(
        make_docs, "load", lambda name: other if name == "other.json" else real(name)
    )
    with pytest.raises(ValueError, match=r"other.json was run with other settings.*episodes"):
        make_docs.pooled_rows(a, "other.json")
