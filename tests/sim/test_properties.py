"""Property-based tests (hypothesis) of the BEV projection and the zone assignment."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from scenarios.zones import Zones
from sim.bev import project_points
from sim.conventions import BevGrid, invert_se2, se2, transform_points

GRID = BevGrid(32, 1.0)
finite = st.floats(-30.0, 30.0, allow_nan=False, width=32)
clouds = arrays(np.float32, st.tuples(st.integers(0, 300), st.just(4)), elements=finite)


def reference_projection(p: np.ndarray, grid: BevGrid, z0: float, z1: float) -> np.ndarray:
    """Per-point loop over the paper's definition (max height, max intensity, log density)."""
    n = grid.size_px
    out = np.zeros((3, n, n), np.float64)
    count = np.zeros((n, n))
    half = grid.extent_m / 2
    for x, y, z, i in p.astype(np.float64):
        col = int(np.floor((x + half) / grid.res_m))
        row = int(np.floor((half - y) / grid.res_m))
        if not (0 <= col < n and 0 <= row < n):
            continue
        out[0, row, col] = max(out[0, row, col], np.clip((z - z0) / (z1 - z0), 0, 1))
        out[1, row, col] = max(out[1, row, col], np.clip(i, 0, 1))
        count[row, col] += 1
    out[2] = np.minimum(np.log(count + 1) / np.log(64), 1.0)
    return out


@settings(max_examples=60, deadline=None)
@given(clouds)
def test_projection_matches_the_definition(p):
    # Points on a cell border may fall either side in float32: keep those clear of borders.
    frac = np.abs(((p[:, :2] + 16.0) % 1.0) - 0.5)
    p = p[(frac < 0.499).all(axis=1)]
    got = project_points(p, GRID, (-1.0, 4.0))
    assert got.shape == (3, 32, 32) and got.dtype == np.float32
    assert (got >= 0).all() and (got <= 1).all()
    np.testing.assert_allclose(got, reference_projection(p, GRID, -1.0, 4.0), atol=1e-5)


@settings(max_examples=40, deadline=None)
@given(clouds, st.floats(-50, 50), st.floats(-50, 50), st.floats(-np.pi, np.pi))
def test_projection_commutes_with_the_frame_transform(p, x, y, yaw):
    """Projecting world points through local_from_points equals transforming first."""
    # A point within float error of a cell border may land either side after the round
    # trip through the world frame (and a cloud of many such points, as hypothesis draws
    # them, moves many cells): keep the points clear of borders, then every cell agrees.
    frac = np.abs(((p[:, :2] + 16.0) % 1.0) - 0.5)
    p = p[(frac < 0.49).all(axis=1)]
    world_from_local = se2(x, y, yaw)
    t4 = np.eye(4)
    t4[:2, :2] = invert_se2(world_from_local)[:2, :2]
    t4[:2, 3] = invert_se2(world_from_local)[:2, 2]
    world = p.copy()
    world[:, :2] = transform_points(world_from_local, p[:, :2])
    a = project_points(world, GRID, local_from_points=t4)
    local = world.copy()
    local[:, :2] = transform_points(invert_se2(world_from_local), world[:, :2])
    b = project_points(local, GRID)
    np.testing.assert_allclose(a, b, atol=1e-5)


def square_zones() -> Zones:
    mid = np.array([[-5.0, -5.0], [5.0, -5.0], [5.0, 5.0], [-5.0, 5.0]])
    return Zones.from_bearings(
        "C",
        np.zeros(2),
        mid,
        [270.0, 180.0, 90.0, 0.0],
        [60.0] * 4,
        [("s_in",), ("w_in",), ("n_in",), ("e_in",)],
        [("s_out",), ("w_out",), ("n_out",), ("e_out",)],
    )


@settings(max_examples=80, deadline=None)
@given(
    arrays(
        np.float64,
        st.tuples(st.integers(1, 200), st.just(2)),
        elements=st.floats(-80, 80, allow_nan=False),
    )
)
def test_zone_of_partitions_the_plane(xy):
    zones = square_zones()
    z = zones.zone_of(xy)
    assert z.shape == (len(xy),) and set(np.unique(z)) <= {-1, 0, 1, 2, 3, 4}
    r = np.hypot(xy[:, 0], xy[:, 1])
    inside_mid = (np.abs(xy) < 4.99).all(axis=1)
    assert (z[inside_mid] == 0).all()
    far = r > 75.0  # beyond every sector radius (60 m + margin)
    assert (z[far] == -1).all()
    # Outside the middle and within reach, the zone is the arm whose bearing is nearest.
    ring = ~(np.abs(xy) <= 5.01).all(axis=1) & (r < 55.0)
    bearing = np.degrees(np.arctan2(xy[:, 1], xy[:, 0])) % 360
    arms = np.array([270.0, 180.0, 90.0, 0.0])
    diff = np.abs((bearing[:, None] - arms[None] + 180) % 360 - 180)
    clear = np.sort(diff, axis=1)[:, 1] - diff.min(axis=1) > 1e-6  # not on a bisector
    expect = np.argmin(diff, axis=1) + 1
    np.testing.assert_array_equal(z[ring & clear], expect[ring & clear])


@settings(max_examples=50, deadline=None)
@given(st.lists(st.integers(-1, 4), min_size=1, max_size=50), st.integers(1, 4))
def test_relabel_is_a_rotation(zs, ego_arm):
    zones = square_zones()
    z = np.array(zs)
    rel = zones.relabel(z, ego_arm)
    np.testing.assert_array_equal(rel[z <= 0], z[z <= 0])
    assert (rel[z == ego_arm] == 1).all()
    # Relabelling is invertible: shifting back recovers the absolute arm.
    arms = z >= 1
    np.testing.assert_array_equal((rel[arms] - 1 + ego_arm - 1) % 4 + 1, z[arms])
