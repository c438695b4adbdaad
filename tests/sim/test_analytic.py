from __future__ import annotations

import numpy as np
import pytest

from scenarios.scene import GroundPatch, Material, Prism, StaticScene
from sim.analytic import AnalyticRasterizer, analytic_bev
from sim.bev import default_local_from_world, project_points
from sim.conventions import BevGrid
from sim.lidar import AgentBoxes, LidarConfig, LidarScene, scan, sensor_pose

GRID = BevGrid(160, 0.5)


def rect(x0, y0, x1, y1):
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=np.float64)


@pytest.fixture(scope="module")
def world():
    scene = StaticScene(
        (
            GroundPatch(Material.ASPHALT, 0.0, rect(-130, -130, 130, 130), 0),
            GroundPatch(Material.SIDEWALK, 0.15, rect(-130, 8, 130, 12), 1),
        ),
        (Prism("building", Material.BUILDING, rect(15, -30, 25, -15), 0.0, 10.0),),
        np.array([[-130.0, -130.0], [130.0, 130.0]]),
    )
    cfg = LidarConfig(azimuth_step_deg=0.35)
    ls = LidarScene.build(scene, cfg)
    agents = AgentBoxes(
        np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0]]),
        np.zeros(2),
        np.array([[4.6, 1.9, 1.5], [4.0, 2.0, 1.5]]),
        np.zeros(2, np.int64),
    )
    pose = sensor_pose(agents.xyz_m[0], 0.0, cfg)
    lfw = default_local_from_world(pose, cfg.mount_height_m)
    return ls, agents, pose, lfw


def cell(x, y):
    col, row, _ = GRID.raster_from_local @ np.array([x, y, 1.0])
    return int(row), int(col)


def test_shadow_behind_a_box_and_sidewalk_height(world):
    ls, agents, pose, lfw = world
    bev = analytic_bev(ls, agents, pose, lfw, GRID, exclude=0)
    assert bev.shape == (3, 160, 160) and bev.dtype == np.float32
    # Behind the box at x = 10 (shadow to x = 1.8 * 12 / 0.3 = 72 m) nothing is seen.
    for x in (14.0, 20.0, 30.0, 38.0):
        assert bev[2][cell(x, 0.0)] == 0.0
    # The box's roof (1.5 m) and a road cell on the other side.
    assert bev[0][cell(10.0, 0.0)] == pytest.approx((1.5 + 1.0) / 5.0, abs=1e-5)
    road = [bev[0][cell(-x, 0.2)] for x in np.arange(5, 35, 0.5) if bev[2][cell(-x, 0.2)] > 0]
    assert len(road) > 10 and np.allclose(road, 1.0 / 5.0)
    walk = [bev[0][cell(x, 10.0)] for x in np.arange(-30, 30, 0.5) if bev[2][cell(x, 10.0)] > 0]
    assert len(walk) > 10 and np.allclose(walk, 1.15 / 5.0)
    # The building's near face is seen up to the highest beam (+2 deg), its far side not.
    r = np.hypot(15.25, 20.25)
    top = 1.8 + r * np.tan(np.deg2rad(2.0))
    assert bev[0][cell(15.25, -20.25)] == pytest.approx((top + 1.0) / 5.0, abs=0.01)
    assert bev[2][cell(24.8, -20.0)] == 0.0


def test_agrees_with_the_lidar_path(world):
    ls, agents, pose, lfw = world
    rast = AnalyticRasterizer(ls, lfw, GRID)
    an = rast.frame(agents, pose, exclude=0)
    pts = scan(ls, agents, pose, np.random.default_rng(0), exclude=0)
    ref = project_points(pts, GRID, local_from_points=lfw @ pose)
    occ_a, occ_l = an[2] > 0, ref[2] > 0
    iou = (occ_a & occ_l).sum() / (occ_a | occ_l).sum()
    assert iou > 0.7
    both = occ_a & occ_l
    assert np.abs(an[0] - ref[0])[both].mean() < 0.02
    assert np.corrcoef(an[2][both], ref[2][both])[0, 1] > 0.7
    # The rasterizer is reusable across frames of one local frame.
    np.testing.assert_array_equal(rast.frame(agents, pose, exclude=0), an)


def test_bad_inputs(world):
    ls, agents, pose, lfw = world
    tilted = pose.copy()
    tilted[:3, :3] = [[1, 0, 0], [0, np.cos(0.1), -np.sin(0.1)], [0, np.sin(0.1), np.cos(0.1)]]
    with pytest.raises(ValueError, match="levelled"):
        analytic_bev(ls, agents, tilted, lfw, GRID)
    with pytest.raises(ValueError, match="exclude=5"):
        analytic_bev(ls, agents, pose, lfw, GRID, exclude=5)


def test_renderer_renders_a_window(tmp_path):
    from types import SimpleNamespace

    from sim.analytic import AnalyticRenderer
    from sim.conventions import se2
    from sim.tracks import Tracks
    from sim.windows import Window, WindowConfig

    scene = StaticScene(
        (
            GroundPatch(Material.GRASS, 0.0, rect(-100, -100, 100, 100), 0),
            GroundPatch(Material.ASPHALT, 0.0, rect(-100, -4, 100, 4), 1),
        ),
        (Prism("building", Material.BUILDING, rect(10, 10, 20, 20), 0.0, 8.0),),
        np.array([[-100.0, -100.0], [100.0, 100.0]]),
    )
    scene.save(tmp_path / "static_scene.json")
    files = SimpleNamespace(static_scene=tmp_path / "static_scene.json")
    t = 12
    xyz = np.zeros((2, t, 3), np.float32)
    xyz[0, :, 0] = np.arange(t)  # the ego drives east at 10 m/s
    xyz[1, :, 0] = 15.0 + 0.5 * np.arange(t)
    xyz[1, :, 1] = 2.0
    tracks = Tracks(
        agent_ids=("ego", "car"),
        agent_class=np.zeros(2, np.int8),
        t_s=np.arange(t) * 0.1,
        xyz_m=xyz,
        yaw_rad=np.zeros((2, t), np.float32),
        size_m=np.array([[4.6, 1.9, 1.5], [4.5, 1.8, 1.5]], np.float32),
        speed_mps=np.full((2, t), 10.0, np.float32),
        zone=np.ones((2, t), np.int8),
        dest_zone=np.ones(2, np.int8),
        valid=np.ones((2, t), bool),
        is_ego=np.array([True, False]),
    )
    cfg = WindowConfig(tau=4, delta=4, stride=4)
    w = Window(
        ego=0, start=2, agents=np.array([0, 1]), world_from_local=se2(2.0, 0.0, 0.0), ego_arm=1
    )
    r = AnalyticRenderer(files, tracks, cfg, lidar={"azimuth_step_deg": 0.5})
    bev, m, d = r.render(w, cfg)
    assert bev.shape == (4, 3, 160, 160) and m.shape == (1, 160, 160) and d.shape == (1, 160, 160)
    # Frame k equals the rasterizer's frame from the ego's pose at start + k.
    lfw = np.linalg.inv(np.array([[1, 0, 0, 2.0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]))
    rast = AnalyticRasterizer(r.lidar_scene, lfw, GRID)
    boxes = AgentBoxes.from_tracks(tracks, 3)
    np.testing.assert_array_equal(bev[1], rast.frame(boxes, r._pose(0, 3), exclude=0))
    assert m.max() > 0.05 and set(np.unique(d)) == {0.0, 1.0}
    # The other car's near face (local x = 15 + 0.5 * 2 - 2 - 2.25 in frame 0) is seen.
    assert bev[0, 0][cell(11.8, 2.0)] == pytest.approx(2.5 / 5.0, abs=1e-5)
