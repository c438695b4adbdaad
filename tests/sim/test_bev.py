from __future__ import annotations

import numpy as np
import pytest

from sim.bev import (
    BevConfig,
    StaticMapAccumulator,
    bev_window,
    points_in_boxes,
    pose4,
    project_points,
    static_map,
    transform_cloud,
)
from sim.conventions import BevGrid, se2
from sim.ply import write_ply

GRID = BevGrid(160, 0.5)
LOG64 = np.log(64.0)


def cell_of(x: float, y: float, grid: BevGrid = GRID) -> tuple[int, int]:
    col, row, _ = grid.raster_from_local @ np.array([x, y, 1.0])
    return int(np.floor(row)), int(np.floor(col))


def test_exact_cell_values():
    # Three points in the cell whose centre is (10.25, 5.25), one in another cell.
    pts = np.array(
        [
            [10.1, 5.1, 0.5, 0.2],
            [10.4, 5.4, 1.5, 0.9],
            [10.3, 5.2, -0.5, 0.4],
            [-20.0, -30.0, 2.0, 0.5],
        ],
        dtype=np.float32,
    )
    bev = project_points(pts, GRID, z_range_m=(-1.0, 4.0), intensity_max=1.0)
    assert bev.shape == (3, 160, 160) and bev.dtype == np.float32
    r, c = cell_of(10.25, 5.25)
    assert (r, c) == (69, 100)  # row = 80 - 5.25 / 0.5, col = 80 + 10.25 / 0.5
    assert bev[0, r, c] == pytest.approx((1.5 + 1.0) / 5.0)
    assert bev[1, r, c] == pytest.approx(0.9)
    assert bev[2, r, c] == pytest.approx(np.log(4.0) / LOG64)
    r2, c2 = cell_of(-20.0, -30.0)
    assert (r2, c2) == (140, 40)
    assert bev[:, r2, c2] == pytest.approx([0.6, 0.5, np.log(2.0) / LOG64])
    # Every other cell is empty.
    occupied = (bev > 0).any(axis=0)
    assert occupied.sum() == 2


def test_density_saturates_and_heights_clip():
    n = 100
    pts = np.zeros((n, 4), np.float32)
    pts[:, :2] = 0.1  # all in the cell right-up of the origin
    pts[:, 2] = np.linspace(-3.0, -2.0, n)  # all below z_min = -1
    pts[:, 3] = 5.0
    bev = project_points(pts, GRID, z_range_m=(-1.0, 4.0), intensity_max=10.0)
    r, c = cell_of(0.1, 0.1)
    assert bev[2, r, c] == 1.0  # log(101)/log(64) > 1, clipped
    assert bev[0, r, c] == 0.0  # below the range: height 0, but still counted
    assert bev[1, r, c] == pytest.approx(0.5)
    pts[:, 2] = 9.0
    assert project_points(pts, GRID)[0, r, c] == 1.0  # above the range: 1
    # 63 points is exactly density 1.
    assert project_points(pts[:63], GRID)[2, r, c] == pytest.approx(1.0)
    assert project_points(pts[:62], GRID)[2, r, c] < 1.0


def test_grid_edges_and_outside_points():
    half = GRID.extent_m / 2
    pts = np.array(
        [
            [-half, half - 1e-3, 0, 1],  # top-left corner cell
            [half - 1e-3, -half + 1e-3, 0, 1],  # bottom-right corner cell
            [half, 0, 0, 1],  # on the right edge: outside
            [0, -half - 0.01, 0, 1],  # below: outside
        ],
        np.float32,
    )
    bev = project_points(pts, GRID)
    assert bev[2, 0, 0] > 0 and bev[2, 159, 159] > 0
    assert (bev[2] > 0).sum() == 2


def test_empty_and_xyz_only_clouds():
    assert not project_points(np.zeros((0, 4)), GRID).any()
    bev = project_points(np.array([[1.0, 1.0, 0.0]]), GRID)
    r, c = cell_of(1.0, 1.0)
    assert bev[1, r, c] == 0.0 and bev[2, r, c] > 0  # intensity 0 without a column


def test_bad_clouds_raise():
    with pytest.raises(ValueError, match="NaN or inf .*row 1"):
        project_points(np.array([[0, 0, 0, 0], [np.nan, 0, 0, 0]], np.float32), GRID)
    with pytest.raises(ValueError, match="shape \\(N, 3\\) or \\(N, 4\\)"):
        project_points(np.zeros((5, 2)), GRID)
    with pytest.raises(ValueError, match="z_range_m"):
        project_points(np.zeros((1, 4)), GRID, z_range_m=(1.0, 1.0))


def test_transform_cloud_matches_pose():
    t = pose4(se2(3.0, -1.0, 0.5), z_m=2.0)
    p = np.array([[1.0, 2.0, 3.0, 0.7]], np.float32)
    out = transform_cloud(p, t)
    expect = t @ np.array([1.0, 2.0, 3.0, 1.0])
    np.testing.assert_allclose(out[0, :3], expect[:3], atol=1e-5)
    assert out[0, 3] == pytest.approx(0.7)


def _sensor_poses(xs_m, yaw_rad, height_m=1.8):
    return np.stack([pose4(se2(x, 0.0, yaw_rad), height_m) for x in xs_m])


def test_bev_window_puts_a_world_point_in_the_predicted_cell():
    # The ego drives along a 30-degree heading; a world point is seen from two poses.
    yaw = np.deg2rad(30.0)
    d = np.array([np.cos(yaw), np.sin(yaw)])
    poses = np.stack([pose4(se2(*(s * d), yaw), 1.8) for s in (0.0, 10.0)])
    world = np.array([12.0, 7.0, 0.5, 1.0])
    clouds = []
    for p in poses:
        sensor = np.linalg.inv(p) @ world
        clouds.append(np.array([[*sensor[:3], 0.8]], np.float32))
    bev = bev_window(clouds, poses, GRID, sensor_height_m=1.8)
    assert bev.shape == (2, 3, 160, 160)
    # Local frame = frame 0's ego frame with z = 0 on the ground.
    local = np.linalg.inv(poses[0]) @ world
    r, c = cell_of(local[0], local[1])
    for k in range(2):
        assert bev[k, 2, r, c] > 0 and (bev[k, 2] > 0).sum() == 1
        assert bev[k, 0, r, c] == pytest.approx((0.5 + 1.0) / 5.0, abs=1e-5)
        assert bev[k, 1, r, c] == pytest.approx(0.8)
    # With the second frame as the local frame, the point moves 10 m back along x.
    bev1 = bev_window(clouds, poses, GRID, local_frame_index=1)
    local1 = np.linalg.inv(poses[1]) @ world
    assert local1[0] == pytest.approx(local[0] - 10.0)
    assert bev1[0, 2][cell_of(local1[0], local1[1])] > 0


def test_bev_window_accepts_se2_poses_and_ply_files(tmp_path):
    rng = np.random.default_rng(0)
    clouds = [rng.uniform(-30, 30, (500, 4)).astype(np.float32) for _ in range(3)]
    for c in clouds:
        c[:, 3] = rng.random(500)
    poses3 = np.stack([se2(float(k), 0.0, 0.1 * k) for k in range(3)])
    poses4 = np.stack([pose4(p, 1.8) for p in poses3])
    a = bev_window(clouds, poses4, GRID)
    b = bev_window(clouds, poses3, GRID, sensor_z_m=1.8)
    np.testing.assert_array_equal(a, b)
    paths = []
    for k, c in enumerate(clouds):
        path = tmp_path / f"{k}.ply"
        write_ply(path, {"x": c[:, 0], "y": c[:, 1], "z": c[:, 2], "radius": c[:, 3]})
        paths.append(path)
    np.testing.assert_array_equal(bev_window(paths, poses4, GRID), a)
    # A sub-window of the episode.
    np.testing.assert_array_equal(
        bev_window(clouds, poses4, GRID, start=1, length=2, local_frame_index=1)[1],
        bev_window(clouds, poses4, GRID, local_frame_index=2)[2],
    )


def test_bev_window_errors():
    clouds = [np.zeros((3, 4), np.float32)] * 3
    poses = _sensor_poses([0.0, 1.0, 2.0], 0.0)
    with pytest.raises(ValueError, match="does not fit an episode of 3 frames"):
        bev_window(clouds, poses, GRID, start=1, length=3)
    with pytest.raises(ValueError, match="3 clouds but 2 poses"):
        bev_window(clouds, poses[:2], GRID)
    with pytest.raises(ValueError, match="local_frame_index 3"):
        bev_window(clouds, poses, GRID, local_frame_index=3)
    with pytest.raises(ValueError, match="\\(T, 4, 4\\) or \\(T, 3, 3\\)"):
        bev_window(clouds, np.zeros((3, 2, 2)), GRID)
    bad = [np.zeros((3, 4)), np.full((2, 4), np.nan), np.zeros((3, 4))]
    with pytest.raises(ValueError, match="NaN"):
        bev_window(bad, poses, GRID)
    # An empty frame is valid and gives a zero image.
    out = bev_window([np.zeros((0, 4))] * 3, poses, GRID)
    assert not out.any()


def test_static_map_direct_and_accumulated_agree():
    rng = np.random.default_rng(0)
    xy = rng.uniform(-60, 60, (200_000, 2))
    # A smooth intensity field, so that a cell's max is a property of its position.
    world = np.concatenate([xy, np.zeros((len(xy), 1)), (xy[:, :1] + 60) / 120], axis=1)
    local_from_world = np.linalg.inv(se2(5.0, -3.0, 0.4))
    direct = static_map([world[:100_000], world[100_000:]], local_from_world, GRID)
    assert direct.shape == (1, 160, 160)
    acc = StaticMapAccumulator(np.array([[-70.0, -70.0], [70.0, 70.0]]), GRID, oversample=2)
    acc.add(world[:100_000])
    acc.add(world[100_000:])
    acc.add(np.zeros((0, 4)))
    crop = acc.crop(local_from_world)
    assert crop.shape == (1, 160, 160)
    inner = np.zeros((160, 160), bool)
    inner[30:130, 30:130] = True
    seen = inner & (direct[0] > 0)
    err = np.abs(crop[0] - direct[0])[seen]
    assert np.mean(err < 0.01) > 0.99 and np.median(err) < 0.005
    # Where the direct map is empty, the crop holds at most a neighbour cell's value.
    d = np.pad(direct[0], 1)
    neighbour_max = np.max(
        [d[1 + i : 161 + i, 1 + j : 161 + j] for i in (-1, 0, 1) for j in (-1, 0, 1)], 0
    )
    empty = inner & (direct[0] == 0)
    assert np.all(crop[0][empty] <= neighbour_max[empty] + 0.01)
    # An unrotated crop that aligns with the world raster is exact.
    ident = acc.crop(np.eye(3))
    exact = static_map([world], np.eye(3), GRID)
    np.testing.assert_array_equal(ident[0, 20:140, 20:140], exact[0, 20:140, 20:140])


def test_static_map_outside_registered_area_is_zero():
    acc = StaticMapAccumulator(np.array([[0.0, 0.0], [10.0, 10.0]]), GRID)
    acc.add(np.array([[5.1, 5.1, 0.0, 0.7]]))
    m = acc.crop(np.eye(3))
    assert m[0][cell_of(5.1, 5.1)] == pytest.approx(0.7)
    assert (m > 0).sum() == 1
    with pytest.raises(ValueError, match="bounds_xy_m"):
        StaticMapAccumulator(np.array([[0.0, 0.0], [0.0, 10.0]]), GRID)


def test_points_in_boxes():
    pts = np.array([[0, 0, 0.5], [2.1, 0, 0.5], [0, 0, 2.0], [5, 5, 0.5]], float)
    inside = points_in_boxes(
        pts, np.array([[0.0, 0.0, 0.0]]), np.array([0.0]), np.array([[4.0, 2.0, 1.5]]), margin_m=0.2
    )
    assert inside.tolist() == [True, True, False, False]
    rotated = points_in_boxes(
        pts, np.array([[0.0, 0.0, 0.0]]), np.array([np.pi / 2]), np.array([[4.0, 2.0, 1.5]]), 0.0
    )
    assert rotated.tolist() == [True, False, False, False]


def test_bev_config():
    cfg = BevConfig.from_dict({"size_px": 80, "res_m": 1.0})
    assert cfg.grid == BevGrid(80, 1.0) and cfg.z_range_m == (-1.0, 4.0)
    with pytest.raises(ValueError, match="unknown BevConfig keys \\['size'\\]"):
        BevConfig.from_dict({"size": 80})
    with pytest.raises(ValueError, match="z_max_m > z_min_m"):
        BevConfig(z_min_m=2.0, z_max_m=1.0)
