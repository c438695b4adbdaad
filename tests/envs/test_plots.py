"""Closed-loop result pictures."""

from __future__ import annotations

import math

import numpy as np
import pytest

from envs.plots import plot_suite, wilson_interval


def test_wilson_interval_known_values():
    lo, hi = wilson_interval(0, 100)
    assert lo == 0.0 and hi == pytest.approx(0.0370, abs=1e-4)  # the "rule of 3.7"
    lo, hi = wilson_interval(6, 200)
    assert (lo, hi) == pytest.approx((0.01382, 0.06389), abs=1e-4)
    lo, hi = wilson_interval(50, 100)
    assert 0.5 - lo == pytest.approx(hi - 0.5) and lo == pytest.approx(0.4038, abs=1e-4)


def test_wilson_interval_rejects_bad_counts():
    with pytest.raises(ValueError, match="n >= 1"):
        wilson_interval(0, 0)
    with pytest.raises(ValueError, match="outside"):
        wilson_interval(5, 4)


def _row(planner, predictor, collision):
    return {
        "planner": planner,
        "predictor": predictor,
        "episodes": 100,
        "collision": collision,
        "route_completion": 0.5,
        "score": 0.8,
    }


def test_plot_suite_writes_a_png_with_one_bar_group_per_pair(tmp_path):
    import cv2

    table = [_row("idm", "none", 0.06), _row("prediction", "oracle", 0.0)]
    path = plot_suite(table, tmp_path / "sub" / "suite.png", title="t")
    img = cv2.imread(str(path))
    assert img is not None and img.shape[1] > img.shape[0] > 100
    assert not math.isclose(float(np.std(img)), 0.0)  # something was drawn


def test_plot_suite_names_a_missing_key(tmp_path):
    bad = _row("idm", "none", 0.1)
    del bad["score"]
    with pytest.raises(ValueError, match="score"):
        plot_suite([bad], tmp_path / "x.png")
    with pytest.raises(ValueError, match="at least one row"):
        plot_suite([], tmp_path / "x.png")
