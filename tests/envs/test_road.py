"""Ego routes, lane paths and the drivable area of a built scenario."""

from __future__ import annotations

import numpy as np
import pytest

from envs.road import DrivableArea, LanePath, road_map

pytestmark = pytest.mark.sumo


def test_routes_paths_and_drivable(scenario_dir):
    rm = road_map(scenario_dir)
    assert len(rm.routes) == 12 and rm.origin_arms == [1, 2, 3, 4]
    for r in rm.routes:
        p = rm.path(r.edges)
        assert any(ln.startswith(":C_") for ln in p.lane_ids)
        s0, s1 = rm.junction_span(p)
        assert 0 < s0 < s1 < p.length_m
        # the centre line is on the road everywhere
        s = np.arange(0.0, p.length_m, 1.0)
        assert rm.drivable.distance_outside_m(p.point_at(s)).max() <= 0.2
    far = rm.drivable.distance_outside_m(np.array([[500.0, 500.0], [0.0, 0.0]]))
    assert far[0] > 100 and far[1] == 0.0


def test_lane_path_projection():
    p = LanePath.from_points(np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]]))
    assert p.length_m == 20.0
    s, lat = p.project(np.array([[5.0, 1.0], [11.0, 5.0]]))
    np.testing.assert_allclose(s, [5.0, 15.0])
    np.testing.assert_allclose(lat, [1.0, -1.0])
    assert p.project_near(np.array([11.0, 5.0]), 12.0, 20.0) == pytest.approx((15.0, -1.0))
    np.testing.assert_allclose(p.point_at(np.array([25.0])), [[10.0, 15.0]])


def test_drivable_from_polygons():
    d = DrivableArea.from_polygons(
        [np.array([[0, 0], [10, 0], [10, 4], [0, 4]], float)], np.array([[0, 0], [10, 4]], float)
    )
    out = d.distance_outside_m(np.array([[5.0, 2.0], [5.0, 7.0]]))
    assert out[0] == 0.0 and out[1] == pytest.approx(3.0, abs=0.3)


def test_project_near_equals_reference():
    rng = np.random.default_rng(0)
    for _ in range(400):
        p = LanePath.from_points(np.cumsum(rng.uniform(-3, 6, (int(rng.integers(2, 40)), 2)), 0))
        for _ in range(5):
            q = rng.uniform(-20, 120, 2)
            lo = float(rng.uniform(-20, p.length_m + 5))
            hi = lo + float(rng.uniform(-3, 30))
            assert p.project_near(q, lo, hi) == p.project_near_reference(q, lo, hi)
