"""The compiled kernels equal their NumPy references on random inputs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from envs import fastgeom
from envs import metrics as M
from envs.geometry import box_corners, boxes_overlap
from envs.planners import project_on_path


def _scene(rng: np.random.Generator, n: int, spread_m: float) -> dict:
    return {
        "xy": rng.uniform(-spread_m, spread_m, (n, 2)),
        "yaw": rng.uniform(-math.pi, math.pi, n),
        "v": rng.uniform(0.0, 15.0, n),
        "length": rng.uniform(0.5, 12.0, n),
        "width": rng.uniform(0.5, 2.6, n),
    }


def test_time_to_collision_equals_reference():
    rng = np.random.default_rng(0)
    finite = 0
    for trial in range(400):
        a = _scene(rng, int(rng.integers(0, 12)), 20.0)
        ego_xy = rng.uniform(-5, 5, 2)
        ego_yaw = float(rng.uniform(-math.pi, math.pi))
        ego_v = float(rng.choice([0.0, 0.3, rng.uniform(0.5, 15.0)]))
        size = (float(rng.uniform(3.5, 5.5)), float(rng.uniform(1.6, 2.1)))
        args = (ego_xy, ego_yaw, ego_v, size, a["xy"], a["yaw"], a["v"], a["length"], a["width"])
        ref = M.time_to_collision_s(*args)
        fast = fastgeom.time_to_collision_s(
            *args, M.TTC_HORIZON_S, M.TTC_STEP_S, M.STOPPED_SPEED_MPS, M.SAME_DIRECTION_RAD
        )
        assert fast == ref, (trial, fast, ref)
        finite += math.isfinite(ref)
    assert finite > 50  # the random scenes do collide


def test_overlapping_equals_box_corners_and_sat():
    rng = np.random.default_rng(1)
    hits = 0
    for trial in range(400):
        a = _scene(rng, int(rng.integers(0, 20)), 8.0)
        c, yaw = rng.uniform(-2, 2, 2), float(rng.uniform(-math.pi, math.pi))
        ln, wd = float(rng.uniform(3.5, 5.5)), float(rng.uniform(1.6, 2.1))
        one = box_corners(c, yaw, ln, wd)
        ref = np.flatnonzero(
            boxes_overlap(one, box_corners(a["xy"], a["yaw"], a["length"], a["width"]))
        )
        fast = fastgeom.overlapping(
            one, a["xy"], a["yaw"], a["length"], a["width"], c, 0.5 * math.hypot(ln, wd)
        )
        np.testing.assert_array_equal(fast, ref, err_msg=f"trial {trial}")
        hits += len(ref)
    assert hits > 100


@pytest.mark.parametrize("points", [2, 3, 32])
def test_project_on_path_equals_reference(points):
    rng = np.random.default_rng(points)
    for _ in range(100):
        path = np.cumsum(rng.normal(0.0, 2.0, (points, 2)), axis=0)
        s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])
        xy = rng.uniform(-20, 20, (int(rng.integers(1, 10)), 2))
        for got, want in zip(
            fastgeom.project_on_path(path, s, xy), project_on_path(path, s, xy), strict=True
        ):
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)


def test_empty_inputs():
    z2, z = np.zeros((0, 2)), np.zeros(0)
    ttc = fastgeom.time_to_collision_s(
        np.zeros(2), 0.0, 5.0, (4.5, 1.8), z2, z, z, z, z, 3.0, 0.1, 0.5, 0.8
    )
    assert ttc == math.inf
    box = box_corners(np.zeros(2), 0.0, 4.5, 1.8)
    assert fastgeom.overlapping(box, z2, z, z, z, np.zeros(2), 2.4).shape == (0,)
