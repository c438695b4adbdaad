"""Oriented boxes and frames."""

from __future__ import annotations

import math

import numpy as np

from envs.geometry import apply, box_corners, box_distance2, boxes_overlap, local_from_world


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


def _dense_boundary(xy, yaw, length, width, per_edge=120):
    c = box_corners(np.asarray(xy, float), np.float64(yaw), np.float64(length), np.float64(width))
    s = np.linspace(0.0, 1.0, per_edge)[:, None]
    return np.concatenate([c[i] + s * (c[(i + 1) % 4] - c[i]) for i in range(4)])


def test_box_distance_matches_overlap_and_sampled_boundaries():
    """-1 exactly where the separating-axis test of the env's collision check says the
    boxes intersect; elsewhere the distance between densely sampled outlines."""
    rng = np.random.default_rng(3)
    apart = together = 0
    for _ in range(200):
        a_yaw, b_yaw = rng.uniform(-math.pi, math.pi, 2)
        a_l, b_l = rng.uniform(0.5, 12.0, 2)
        a_w, b_w = rng.uniform(0.5, 2.6, 2)
        b_xy = rng.uniform(-7.0, 7.0, 2)
        d2 = float(
            box_distance2(
                0.0, 0.0, math.cos(a_yaw), math.sin(a_yaw), a_l / 2, a_w / 2,
                b_xy[0], b_xy[1], math.cos(b_yaw), math.sin(b_yaw), b_l / 2, b_w / 2,
            )
        )  # fmt: skip
        a_c = box_corners(np.zeros(2), np.float64(a_yaw), np.float64(a_l), np.float64(a_w))
        b_c = box_corners(b_xy, np.float64(b_yaw), np.float64(b_l), np.float64(b_w))
        if bool(boxes_overlap(a_c, b_c[None])[0]):
            assert d2 == -1.0
            together += 1
            continue
        pa = _dense_boundary((0.0, 0.0), a_yaw, a_l, a_w)
        pb = _dense_boundary(b_xy, b_yaw, b_l, b_w)
        sampled = np.sqrt(((pa[:, None] - pb[None]) ** 2).sum(-1).min())
        assert d2 >= 0.0
        assert math.sqrt(d2) <= sampled + 1e-9 and sampled - math.sqrt(d2) < 0.1
        apart += 1
    assert apart > 40 and together > 40


def test_box_distance_known_cases():
    # side by side, 1.2 m between the long sides; nose to tail, 1 m apart
    assert math.isclose(box_distance2(0, 0, 1, 0, 2.5, 0.9, 0, 3.0, 1, 0, 2.5, 0.9), 1.44)
    assert math.isclose(box_distance2(0, 0, 1, 0, 2.5, 0.9, 6.0, 0, 1, 0, 2.5, 0.9), 1.0)
    # crossed at the centre: no corner inside the other box, yet they overlap
    assert box_distance2(0, 0, 1, 0, 2.5, 0.9, 0, 0, 0, 1, 2.5, 0.9) == -1.0
    # corner to corner on the diagonal: (1, 1) m apart
    assert math.isclose(box_distance2(0, 0, 1, 0, 1, 1, 3, 3, 1, 0, 1, 1), 2.0)


def test_apply_equals_the_affine_formula_to_the_bit():
    rng = np.random.default_rng(3)
    for trial in range(200):
        t = local_from_world(*rng.uniform(-300, 300, 2), rng.uniform(-4, 4))
        shape = [(2,), (0, 2), (1, 2), (16, 2), (40, 2), (5, 6, 40, 2), (4, 6, 1, 2)][trial % 7]
        xy = rng.uniform(-200, 200, shape).astype(np.float32 if trial % 2 else np.float64)
        want = np.asarray(xy, np.float64) @ t[:2, :2].T + t[:2, 2]
        got = apply(t, xy)
        assert got.dtype == want.dtype and got.shape == want.shape
        np.testing.assert_array_equal(got, want)
