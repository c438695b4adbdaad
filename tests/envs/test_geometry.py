"""Oriented boxes and frames."""

from __future__ import annotations

import math

import numpy as np

from envs.geometry import apply, box_corners, boxes_overlap, local_from_world


def test_box_corners_and_overlap():
    a = box_corners(np.zeros(2), 0.0, 4.0, 2.0)
    assert np.allclose(a, [[2, 1], [-2, 1], [-2, -1], [2, -1]])
    others = box_corners(
        np.array([[3.9, 0.0], [4.1, 0.0], [3.5, 3.5], [0.0, 1.9]]),
        np.array([0.0, 0.0, math.pi / 4, math.pi / 2]),
        4.0,
        2.0,
    )
    # touching at x=2 / 1.9 overlaps, 4.1 is clear, the rotated box at (3.5, 3.5) is clear.
    assert boxes_overlap(a, others).tolist() == [True, False, False, True]


def test_local_from_world():
    t = local_from_world(10.0, 5.0, math.pi / 2)
    assert np.allclose(apply(t, np.array([10.0, 8.0])), [3.0, 0.0])
    assert np.allclose(apply(t, np.array([9.0, 5.0])), [0.0, 1.0])


def test_clip_number_equals_numpy_clip():
    import itertools

    from envs.geometry import clip_number

    special = [-0.0, 0.0, 1.0, -1.0, float("nan"), float("inf"), -float("inf"), 3.0, -8.0]
    cases = list(itertools.product(special, [-8.0, -0.0, 0.0, -1.0], [0.0, -0.0, 1.0, 3.0]))
    rng = np.random.default_rng(0)
    cases += [tuple(map(float, rng.normal(0, 5, 3))) for _ in range(2000)]
    for x, lo, hi in cases:
        want, got = float(np.clip(x, lo, hi)), clip_number(x, lo, hi)
        assert (math.isnan(want) and math.isnan(got)) or (
            want == got and math.copysign(1, want) == math.copysign(1, got)
        ), (x, lo, hi)
