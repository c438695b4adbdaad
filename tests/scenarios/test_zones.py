"""Zone geometry: point -> zone, clockwise numbering, relabelling."""

from __future__ import annotations

import time

import numpy as np
import pytest
from shapely.geometry import Point, Polygon

from scenarios.zones import Zones, clockwise_order, points_in_polygon

SQUARE = np.array([[-10.0, -10.0], [10.0, -10.0], [10.0, 10.0], [-10.0, 10.0]])


def make(bearings, radius=100.0) -> Zones:
    n = len(bearings)
    return Zones.from_bearings(
        "C",
        np.zeros(2),
        SQUARE,
        list(bearings),
        [radius] * n,
        [(f"a{k}_in",) for k in range(1, n + 1)],
        [(f"a{k}_out",) for k in range(1, n + 1)],
    )


def pol(bearing_deg, r):
    a = np.radians(bearing_deg)
    return [r * np.cos(a), r * np.sin(a)]


def test_four_way_points():
    z = make([270.0, 180.0, 90.0, 0.0])  # south, west, north, east: clockwise from south
    pts = np.array(
        [
            [0.0, 0.0],  # middle
            [9.0, -9.0],  # middle (inside the square)
            [0.0, -50.0],  # south -> 1
            [-50.0, 2.0],  # west -> 2
            [3.0, 50.0],  # north -> 3
            [50.0, -3.0],  # east -> 4
            [30.0, -31.0],  # just south of the SE bisector -> 1
            [31.0, -30.0],  # just east of it -> 4
            [0.0, -120.0],  # beyond the radius -> -1
        ]
    )
    assert z.zone_of(pts).tolist() == [0, 0, 1, 2, 3, 4, 1, 4, -1]
    assert z.zone_of(pts).dtype == np.int8
    assert z.num_arms == 4 and z.num_zones == 5


def test_zone_of_keeps_batch_shape():
    z = make([270.0, 180.0, 90.0, 0.0])
    xy = np.array([[0.0, -50.0], [-50.0, 0.0], [0.0, 50.0], [50.0, 0.0]] * 6).reshape(2, 3, 4, 2)
    out = z.zone_of(xy)
    assert out.shape == (2, 3, 4)
    assert (out[..., 0] == 1).all() and (out[..., 3] == 4).all()


def test_skewed_clockwise_order_and_sectors():
    # skewed-4way preset bearings, given clockwise from 245.
    bearings = [245.0, 180.0, 65.0, 0.0]
    assert clockwise_order(bearings, 0) == [0, 1, 2, 3]
    assert clockwise_order([0.0, 65.0, 180.0, 245.0], 3) == [3, 2, 1, 0]
    z = make(bearings)
    # Sector bounds are bisectors: between 245 and 180 at 212.5; between 180 and 65 at 122.5;
    # between 65 and 0 at 32.5; between 0 and 245 (via 360) at 302.5.
    a1 = z.arms[0]
    assert (a1.sector_lo_deg, a1.sector_hi_deg) == (212.5, 302.5)
    assert (z.arms[2].sector_lo_deg, z.arms[2].sector_hi_deg) == (32.5, 122.5)
    pts = np.array([pol(b, 60.0) for b in (213.0, 212.0, 123.0, 122.0, 33.0, 32.0, 303.0, 302.0)])
    assert z.zone_of(pts).tolist() == [1, 2, 2, 3, 3, 4, 4, 1]


def test_t_junction_clockwise():
    # South stem, west and east arms: clockwise from south is west then east.
    assert clockwise_order([270.0, 0.0, 180.0], 0) == [0, 2, 1]
    z = make([270.0, 180.0, 0.0])
    # The missing north direction splits at the bisector 90 deg between west and east.
    pts = np.array(
        [
            pol(91.0, 50.0),
            pol(89.0, 50.0),
            pol(226.0, 50.0),
            pol(314.0, 50.0),
            pol(224.0, 50.0),
            pol(316.0, 50.0),
        ]
    )
    assert z.zone_of(pts).tolist() == [2, 3, 1, 1, 2, 3]
    assert z.arms[0].sector_lo_deg == 225.0 and z.arms[0].sector_hi_deg == 315.0


def test_relabel():
    z = make([270.0, 180.0, 90.0, 0.0])
    zones = np.array([-1, 0, 1, 2, 3, 4])
    assert z.relabel(zones, 1).tolist() == [-1, 0, 1, 2, 3, 4]
    assert z.relabel(zones, 3).tolist() == [-1, 0, 3, 4, 1, 2]
    assert z.relabel(zones, 4).tolist() == [-1, 0, 2, 3, 4, 1]
    # Per-agent ego arms broadcast.
    assert z.relabel(np.array([2, 2, 2]), np.array([1, 2, 3])).tolist() == [2, 1, 4]
    t = make([270.0, 180.0, 0.0])
    assert t.relabel(np.array([1, 2, 3]), 2).tolist() == [3, 1, 2]
    with pytest.raises(ValueError, match=r"ego_arm must be in 1\.\.4, got \[5\]"):
        z.relabel(zones, 5)
    with pytest.raises(ValueError, match=r"zones must be in -1\.\.3"):
        t.relabel(np.array([4]), 1)


def test_arm_of_edge():
    z = make([270.0, 180.0, 90.0, 0.0])
    assert z.arm_of_edge("a3_out") == 3
    assert z.arm_of_edge("a1_in") == 1
    assert z.arm_of_edge(":C_4_0") == 0
    assert z.arm_of_edge("elsewhere") == -1


def test_save_load_round_trip(tmp_path):
    z = make([245.0, 180.0, 65.0, 0.0], radius=80.0)
    z.save(tmp_path / "zones.json")
    back = Zones.load(tmp_path / "zones.json")
    rng = np.random.default_rng(0)
    pts = rng.uniform(-100, 100, size=(2000, 2))
    np.testing.assert_array_equal(back.zone_of(pts), z.zone_of(pts))
    assert back.arms == z.arms
    with pytest.raises(FileNotFoundError):
        Zones.load(tmp_path / "nope.json")
    (tmp_path / "bad.json").write_text('{"schema_version": 9}')
    with pytest.raises(ValueError, match="schema_version 9"):
        Zones.load(tmp_path / "bad.json")


def test_points_in_polygon_matches_shapely():
    rng = np.random.default_rng(1)
    ang = np.sort(rng.uniform(0, 2 * np.pi, 17))
    rad = rng.uniform(5, 20, 17)
    poly = np.stack([rad * np.cos(ang), rad * np.sin(ang)], axis=1)
    pts = rng.uniform(-22, 22, size=(3000, 2))
    sp = Polygon(poly)
    expect = np.array([sp.contains(Point(p)) for p in pts])
    np.testing.assert_array_equal(points_in_polygon(pts, poly), expect)


@pytest.mark.timing
def test_zone_of_is_fast():
    z = make([270.0, 180.0, 90.0, 0.0])
    # 100 agents x 1000 frames.
    pts = np.random.default_rng(2).uniform(-120, 120, size=(100 * 1000, 2))
    z.zone_of(pts[:10])
    t0 = time.perf_counter()
    out = z.zone_of(pts)
    dt = time.perf_counter() - t0
    assert out.shape == (100_000,)
    assert dt < 1.0, f"zone_of took {dt:.3f} s for 1e5 points"
