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
