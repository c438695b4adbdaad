"""``bench/ablations.py``: mean and spread over seeds, and the ordering checks."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.conftest import load_bench_script

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def abl():
    return load_bench_script("ablations")


def _entry(fde4: float, acc: float | None = 0.8) -> dict:
    return {
        "ade_m": {"1.0": fde4 / 8, "4.0": fde4 / 3},
        "fde_m": {"1.0": fde4 / 4, "4.0": fde4},
        "intention_accuracy": acc,
    }


def _raw(values: dict[str, tuple[float, float]]) -> dict:
    """Evaluation rows named as evaluate_all names them (``checkpoint_methods`` with
    ``name=f"{title} s{seed}"``), for seeds 0 and 1."""
    raw = {}
    for name, (a, b) in values.items():
        title, _, kind = name.partition("-")  # "DROGON-Best-20" -> "DROGON s0-Best-20"
        tail = f"-{kind}" if kind else ""
        raw[f"{title} s0{tail}"] = _entry(a)
        raw[f"{title} s1{tail}"] = _entry(b)
    return raw


def test_mean_and_half_range_over_seeds(abl):
    raw = _raw({"DROGON": (3.0, 4.0), "DROGON-Best-20": (2.0, 2.5)})
    agg = abl.aggregate(raw, ["drogon"], [0, 1], 20)
    single = agg["drogon"]["rows"]["single"]["fde_m"]["4.0"]
    assert single["mean"] == pytest.approx(3.5)
    assert single["spread"] == pytest.approx(0.5)
    assert single["seeds"] == [3.0, 4.0]
    assert agg["drogon"]["rows"]["best20"]["fde_m"]["4.0"]["mean"] == pytest.approx(2.25)
    assert "prob20" not in agg["drogon"]["rows"]  # no Prob-20 rows were given


def test_ordering_by_means_and_apart(abl):
    raw = _raw(
        {
            "DROGON": (3.0, 3.2),
            "w/o Penalty": (3.1, 3.5),  # mean above DROGON's, but the spreads overlap
            "w/o Map": (4.0, 4.2),
            "w/o Intention": (5.0, 5.2),
            "DROGON-Best-20": (2.5, 2.6),
            "DROGON-Prob-20": (2.7, 2.8),  # above Best-20: this chain fails
        }
    )
    variants = ["drogon", "wo-penalty", "wo-map", "wo-intention"]
    agg = abl.aggregate(raw, variants, [0, 1], 20)
    single, multi = abl.orderings(agg, 20)
    assert single["holds_by_means"] and not single["holds_apart"]
    assert [p["apart"] for p in single["pairs"]] == [False, True, True]
    assert not multi["holds_by_means"]
    assert multi["pairs"][0] == {
        "lower": "drogon/prob20",
        "higher": "drogon/best20",
        "by_means": False,
        "apart": False,
    }


def test_missing_variant_is_left_out_of_its_chain(abl):
    raw = _raw({"DROGON": (3.0, 3.0), "w/o Map": (4.0, 4.0)})
    agg = abl.aggregate(raw, ["drogon", "wo-map"], [0, 1], 20)
    single = abl.orderings(agg, 20)[0]
    assert single["compared"] == 2
    assert single["holds_apart"]


def test_unknown_variant_is_named(abl, capsys):
    with pytest.raises(SystemExit):
        abl.main(["--variants", "drogon,wo-maps"])
    assert "wo-maps" in capsys.readouterr().err


def test_drogon_e_is_refused_by_name(abl, capsys):
    with pytest.raises(SystemExit):
        abl.main(["--variants", "drogon,drogon-e"])
    assert "drogon-e needs grid-goal samples" in capsys.readouterr().err
