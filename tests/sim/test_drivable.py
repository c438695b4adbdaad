from __future__ import annotations

import numpy as np
import pytest

from scenarios.scene import GroundPatch, Material, Prism, StaticScene
from sim.bev import transform_cloud
from sim.conventions import BevGrid, invert_se2, se2
from sim.drivable import lidar_road_agreement, nondrivable_mask, road_polygons
from sim.lidar import LidarConfig, LidarScene, scan_labeled, sensor_pose

GRID = BevGrid(160, 0.5)


def rect(x0, y0, x1, y1):
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=np.float64)


def test_rectangle_road_inside_zero_outside_one():
    road = rect(-40.0, -3.5, 40.0, 3.5)  # a 7 m wide road along x through the origin
    d = nondrivable_mask([road], np.eye(3), GRID)
    assert d.shape == (1, 160, 160) and d.dtype == np.float32
    # Rows 73..86 have centres at y = 3.25 .. -3.25 (inside); rows 72 / 87 at +-3.75.
    assert np.all(d[0, 73:87, :] == 0.0)
    assert np.all(d[0, :72, :] == 1.0) and np.all(d[0, 88:, :] == 1.0)
    assert set(np.unique(d)) == {0.0, 1.0}


def test_union_and_frame_transform():
    ew = rect(-100.0, -3.5, 100.0, 3.5)
    ns = rect(-3.5, -100.0, 3.5, 100.0)
    # The local frame: ego at world (20, 0) heading north (+y).
    local_from_world = invert_se2(se2(20.0, 0.0, np.pi / 2))
    d = nondrivable_mask([ew, ns], local_from_world, GRID)[0]
    # In that frame the EW road runs along local y (columns 73..86), the NS road
    # crosses 20 m ahead... to the left: world x = 0 is local y = +20 (row 40).
    assert np.all(d[:, 73:87] == 0.0)
    assert np.all(d[33:47, :] == 0.0)  # local y in (16.5, 23.5): the NS road
    assert d[10, 10] == 1.0 and d[150, 150] == 1.0
    # Overlapping polygons form a union (no even-odd holes).
    assert d[40, 80] == 0.0


def test_road_polygons_pick_asphalt_and_paint():
    scene = StaticScene(
        (
            GroundPatch(Material.GRASS, 0.0, rect(-50, -50, 50, 50), 0),
            GroundPatch(Material.ASPHALT, 0.0, rect(-50, -3, 50, 3), 1),
            GroundPatch(Material.SIDEWALK, 0.15, rect(-50, 3, 50, 6), 1),
            GroundPatch(Material.LANE_PAINT, 0.0, rect(-50, -0.1, 50, 0.1), 2),
        ),
        (Prism("building", Material.BUILDING, rect(10, 10, 20, 20), 0, 10),),
        np.array([[-50.0, -50.0], [50.0, 50.0]]),
    )
    polys = road_polygons(scene)
    assert len(polys) == 2
    np.testing.assert_array_equal(polys[0], rect(-50, -3, 50, 3))
    with pytest.raises(ValueError, match="\\(P >= 3, 2\\)"):
        nondrivable_mask([np.zeros((2, 2))], np.eye(3), GRID)


def test_lidar_road_agreement_of_a_simulated_scan():
    scene = StaticScene(
        (
            GroundPatch(Material.GRASS, 0.0, rect(-130, -130, 130, 130), 0),
            GroundPatch(Material.SIDEWALK, 0.15, rect(-130, -10, 130, 10), 1),
            GroundPatch(Material.ASPHALT, 0.0, rect(-130, -7, 130, 7), 2),
            GroundPatch(Material.LANE_PAINT, 0.0, rect(-130, -0.1, 130, 0.1), 3),
        ),
        (),
        np.array([[-130.0, -130.0], [130.0, 130.0]]),
    )
    cfg = LidarConfig(azimuth_step_deg=0.35)
    ls = LidarScene.build(scene, cfg)
    world_from_sensor = sensor_pose(np.array([5.0, -2.0, 0.0]), 0.2, cfg)
    s = scan_labeled(ls, None, world_from_sensor, np.random.default_rng(0))
    local_from_world = invert_se2(se2(5.0, -2.0, 0.2))
    lw4 = np.eye(4)
    lw4[:2, :2], lw4[:2, 3] = local_from_world[:2, :2], local_from_world[:2, 2]
    local = transform_cloud(s.points, lw4 @ world_from_sensor)
    d = nondrivable_mask(road_polygons(scene), local_from_world, GRID)
    labelled = lidar_road_agreement(local, d, GRID, material=s.material)
    assert labelled["observed_cells"] > 3000
    # Cells cut by the road edge hold road and kerb returns: ~1 cell per side disagrees.
    assert labelled["iou"] > 0.9 and labelled["precision"] > 0.9
    interior = lidar_road_agreement(local, d, GRID, material=s.material, border_cells=1)
    assert interior["iou"] > 0.995 and interior["observed_cells"] < labelled["observed_cells"]
    # Label-free: grass at road level counts as road, so precision drops, recall stays.
    free = lidar_road_agreement(local, d, GRID)
    assert free["recall"] > 0.95 and free["precision"] < labelled["precision"]
    # A mask shifted by 3 m agrees much less.
    shifted = nondrivable_mask(road_polygons(scene), invert_se2(se2(5.0, 1.0, 0.2)), GRID)
    assert lidar_road_agreement(local, shifted, GRID, material=s.material)["iou"] < 0.8
