from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from scenarios.scene import GroundPatch, Material, Prism, StaticScene
from sim.conventions import AgentClass
from sim.lidar import (
    AgentBoxes,
    LidarConfig,
    LidarScene,
    convex_pieces,
    scan,
    scan_labeled,
    sensor_pose,
)

QUIET = dict(
    range_noise_m=0.0, dropout_prob=0.0, low_intensity_dropout_prob=0.0, intensity_noise=0.0
)


def rect(x0: float, y0: float, x1: float, y1: float) -> np.ndarray:
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=np.float64)


def flat_scene(objects=(), extra_ground=()) -> StaticScene:
    ground = (GroundPatch(Material.ASPHALT, 0.0, rect(-130, -130, 130, 130), 0),) + tuple(
        extra_ground
    )
    return StaticScene(ground, tuple(objects), np.array([[-130.0, -130.0], [130.0, 130.0]]))


def one_box(
    x: float, y: float, length=4.0, width=2.0, height=1.5, cls=AgentClass.CAR
) -> AgentBoxes:
    return AgentBoxes(
        np.array([[x, y, 0.0]]),
        np.array([0.0]),
        np.array([[length, width, height]]),
        np.array([int(cls)]),
    )


@pytest.fixture(scope="module")
def quiet_cfg() -> LidarConfig:
    return LidarConfig(azimuth_step_deg=0.5, **QUIET)


def test_default_config_is_hdl64_like():
    cfg = LidarConfig()
    el = np.rad2deg(cfg.elevations_rad())
    assert el.shape == (64,)
    assert np.all(np.diff(el) > 0)
    assert el[0] == pytest.approx(-24.9) and el[-1] == pytest.approx(2.0)
    assert cfg.num_azimuths == 2118
    assert 2 * 64 * 2118 <= cfg.noise_pool_size


def test_config_errors_name_the_bad_value():
    with pytest.raises(ValueError, match="unknown LidarConfig keys \\['beams'\\]"):
        LidarConfig.from_dict({"beams": 32})
    with pytest.raises(ValueError, match="beam_layout 'fancy'"):
        LidarConfig(beam_layout="fancy")
    with pytest.raises(ValueError, match="unknown material 'GLASS'"):
        LidarConfig(reflectivity=(("GLASS", 0.5),))
    cfg = LidarConfig.from_dict({"num_beams": 32, "reflectivity": {"ASPHALT": 0.05}})
    assert cfg.reflectivity_by_material()[Material.ASPHALT] == pytest.approx(0.05)


def test_ground_ring_geometry_without_noise(quiet_cfg):
    ls = LidarScene.build(flat_scene(), quiet_cfg)
    pose = sensor_pose(np.array([3.0, -2.0, 0.0]), 0.7, quiet_cfg)
    pts = scan(ls, None, pose, np.random.default_rng(0))
    # Every return is ground at the road plane: z = -mount height in the sensor frame.
    np.testing.assert_allclose(pts[:, 2], -1.8, atol=1e-4)
    # Horizontal distances are the beams' ring radii 1.8 / tan(-el).
    el = quiet_cfg.elevations_rad()
    rings = 1.8 / np.tan(-el[el < 0])
    d = np.hypot(pts[:, 0], pts[:, 1])
    nearest = np.abs(d[:, None] - rings[None, :]).min(axis=1)
    assert nearest.max() < 1e-3 * d.max()


def test_box_in_front_casts_a_shadow(quiet_cfg):
    ls = LidarScene.build(flat_scene(), quiet_cfg)
    s = scan_labeled(
        ls, one_box(10.0, 0.0), sensor_pose(np.zeros(3), 0.0, quiet_cfg), np.random.default_rng(0)
    )
    p = s.points
    on_box = s.agent_index == 0
    assert on_box.sum() > 100
    assert np.all(p[on_box, 0] >= 8.0 - 1e-3)  # the box's near face is at x = 8
    assert p[on_box, 2].max() + 1.8 == pytest.approx(1.5, abs=1e-3)  # its roof
    # Behind the box (x in 12..60 m, |y| < 0.8 m) the ground is hidden: rays over the
    # 1.5 m roof from 1.8 m come down only after 1.8 * 12 / 0.3 = 72 m.
    behind = (p[:, 0] > 12.0) & (p[:, 0] < 60.0) & (np.abs(p[:, 1]) < 0.8)
    assert behind.sum() == 0
    # ... while the same sector on the other side has ground returns.
    mirror = (p[:, 0] < -12.0) & (p[:, 0] > -60.0) & (np.abs(p[:, 1]) < 0.8)
    assert mirror.sum() > 20


def test_points_per_frame_like_a_64_beam_sensor():
    buildings = [
        Prism("building", Material.BUILDING, rect(x, y, x + 15, y + 15), 0.0, 12.0)
        for x in (-45, 30)
        for y in (-45, 30)
    ]
    ls = LidarScene.build(flat_scene(buildings), LidarConfig())
    agents = AgentBoxes(
        np.array([[0.0, 0.0, 0.0], [15.0, 3.5, 0.0], [-20.0, -3.5, 0.0]]),
        np.zeros(3),
        np.array([[4.6, 1.9, 1.5], [4.5, 1.8, 1.5], [9.0, 2.5, 3.4]]),
        np.array([0, 0, 1]),
    )
    pose = sensor_pose(agents.xyz_m[0], 0.0, ls.config)
    pts = scan(ls, agents, pose, np.random.default_rng(1), exclude=0)
    rays = 64 * 2118
    assert 95_000 <= len(pts) <= rays
    assert pts.dtype == np.float32 and pts.shape[1] == 4
    assert np.all((pts[:, 3] >= 0) & (pts[:, 3] <= 1))
    rng_m = np.linalg.norm(pts[:, :3], axis=1)
    assert rng_m.max() <= 120.0 + 0.2 and rng_m.min() >= 1.0 - 0.2


def test_dropout_removes_about_the_configured_share(quiet_cfg):
    ls0 = LidarScene.build(flat_scene(), quiet_cfg)
    ls1 = LidarScene.build(flat_scene(), dataclasses.replace(quiet_cfg, dropout_prob=0.2))
    pose = sensor_pose(np.zeros(3), 0.0, quiet_cfg)
    n0 = len(scan(ls0, None, pose, np.random.default_rng(0)))
    n1 = len(scan(ls1, None, pose, np.random.default_rng(0)))
    assert n1 / n0 == pytest.approx(0.8, abs=0.02)


def test_lane_paint_brighter_than_asphalt_and_sidewalk_higher(quiet_cfg):
    paint = GroundPatch(Material.LANE_PAINT, 0.0, rect(-100, 3.0, 100, 3.3), 2)
    walk = GroundPatch(Material.SIDEWALK, 0.15, rect(-100, -12, 100, -8), 1)
    ls = LidarScene.build(flat_scene(extra_ground=(walk, paint)), quiet_cfg)
    s = scan_labeled(ls, None, sensor_pose(np.zeros(3), 0.0, quiet_cfg), np.random.default_rng(0))
    p, m = s.points, s.material
    asphalt = p[m == Material.ASPHALT]
    on_paint = p[m == Material.LANE_PAINT]
    assert len(on_paint) > 50
    near = np.hypot(asphalt[:, 0], asphalt[:, 1]) < 30
    assert on_paint[:, 3].mean() > 3 * asphalt[near, 3].mean()
    # Without labels: returns inside the strip are brighter than returns beside it.
    strip = (p[:, 1] > 3.0) & (p[:, 1] < 3.3) & (np.abs(p[:, 0]) < 30)
    beside = (p[:, 1] > 4.0) & (p[:, 1] < 6.0) & (np.abs(p[:, 0]) < 30)
    assert p[strip, 3].mean() > 3 * p[beside, 3].mean()
    # Sidewalk returns are 0.15 m above the road returns, except curb-face hits, which
    # lie between the two heights, next to the face at y = -8.
    on_walk = p[m == Material.SIDEWALK]
    assert len(on_walk) > 50
    top = np.abs(on_walk[:, 2] - (-1.8 + 0.15)) < 1e-4
    assert top.mean() > 0.7
    cell = quiet_cfg.ground_res_m  # the ground raster's precision
    assert np.all((on_walk[top, 1] >= -12.0 - cell) & (on_walk[top, 1] <= -8.0 + cell))
    face = on_walk[~top]
    assert np.all((face[:, 2] > -1.8) & (face[:, 2] < -1.65))
    assert np.all(np.abs(face[:, 1] - (-8.0)) < 1.5)


def test_curb_face_hits_do_not_leave_a_gap(quiet_cfg):
    walk = GroundPatch(Material.SIDEWALK, 0.15, rect(-100, 6.0, 100, 100), 1)
    ls = LidarScene.build(flat_scene(extra_ground=(walk,)), quiet_cfg)
    p = scan(ls, None, sensor_pose(np.zeros(3), 0.0, quiet_cfg), np.random.default_rng(0))
    # Every downward ray ends on the road or on the raised walk (top or curb face):
    # as many returns on the left (walk) as on the right (road).
    assert (p[:, 1] > 1e-3).sum() == (p[:, 1] < -1e-3).sum()


def test_static_objects_occlude_and_report_their_material(quiet_cfg):
    wall = Prism("building", Material.BUILDING, rect(20, -10, 25, 10), 0.0, 10.0)
    pole = Prism("pole", Material.POLE, rect(-10.1, -0.1, -9.9, 0.1), 0.0, 6.0)
    ls = LidarScene.build(flat_scene([wall, pole]), quiet_cfg)
    s = scan_labeled(ls, None, sensor_pose(np.zeros(3), 0.0, quiet_cfg), np.random.default_rng(0))
    p = s.points
    b = s.material == Material.BUILDING
    assert b.sum() > 100 and np.all(s.agent_index == -1)
    np.testing.assert_allclose(p[b, 0].min(), 20.0, atol=1e-3)  # the wall's face
    hidden = (p[:, 0] > 25.5) & (np.abs(p[:, 1] / p[:, 0]) < 0.3)
    assert hidden.sum() == 0
    assert (s.material == Material.POLE).sum() > 5


def test_yawed_sensor_reports_points_in_its_own_frame(quiet_cfg):
    ls = LidarScene.build(flat_scene(), quiet_cfg)
    # Sensor at (5, 5) looking +y; a box at world (5, 15) is 10 m straight ahead.
    pose = sensor_pose(np.array([5.0, 5.0, 0.0]), np.pi / 2, quiet_cfg)
    box = AgentBoxes(
        np.array([[5.0, 15.0, 0.0]]),
        np.array([np.pi / 2]),
        np.array([[4.0, 2.0, 1.5]]),
        np.array([0]),
    )
    s = scan_labeled(ls, box, pose, np.random.default_rng(0))
    p = s.points[s.agent_index == 0]
    assert len(p) > 50
    assert p[:, 0].min() == pytest.approx(8.0, abs=1e-3)
    assert np.abs(p[:, 1]).max() <= 1.0 + 1e-3


def test_ego_box_is_invisible_and_exclude_works(quiet_cfg):
    ls = LidarScene.build(flat_scene(), quiet_cfg)
    ego = one_box(0.0, 0.0)
    pose = sensor_pose(ego.xyz_m[0], 0.0, quiet_cfg)
    s = scan_labeled(ls, ego, pose, np.random.default_rng(0))
    assert np.all(s.agent_index == -1)  # the sensor is inside the ego footprint
    two = AgentBoxes(
        np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0]]),
        np.zeros(2),
        np.tile([4.0, 2.0, 1.5], (2, 1)),
        np.zeros(2, int),
    )
    s2 = scan_labeled(ls, two, pose, np.random.default_rng(0), exclude=1)
    assert np.all(s2.agent_index == -1)


def test_pedestrian_material(quiet_cfg):
    ls = LidarScene.build(flat_scene(), quiet_cfg)
    ped = one_box(6.0, 0.0, 0.5, 0.5, 1.75, AgentClass.PEDESTRIAN)
    s = scan_labeled(ls, ped, sensor_pose(np.zeros(3), 0.0, quiet_cfg), np.random.default_rng(0))
    assert np.all(s.material[s.agent_index == 0] == Material.PEDESTRIAN)
    assert (s.agent_index == 0).sum() > 10


def test_deterministic_for_a_seed():
    cfg = LidarConfig(azimuth_step_deg=0.5)
    ls = LidarScene.build(flat_scene(), cfg)
    pose = sensor_pose(np.zeros(3), 0.3, cfg)
    a = scan(ls, one_box(8, 2), pose, np.random.default_rng(5))
    b = scan(ls, one_box(8, 2), pose, np.random.default_rng(5))
    c = scan(ls, one_box(8, 2), pose, np.random.default_rng(6))
    np.testing.assert_array_equal(a, b)
    assert len(a) != len(c) or not np.array_equal(a, c)
    # Range noise is there, along the rays, and of the configured size.
    no_drop = dataclasses.replace(cfg, dropout_prob=0.0, low_intensity_dropout_prob=0.0)
    noisy = scan(LidarScene.build(flat_scene(), no_drop), None, pose, np.random.default_rng(0))
    clean_cfg = dataclasses.replace(no_drop, range_noise_m=0.0)
    clean = scan(LidarScene.build(flat_scene(), clean_cfg), None, pose, np.random.default_rng(0))
    assert noisy.shape == clean.shape
    rn, rc = np.linalg.norm(noisy[:, :3], axis=1), np.linalg.norm(clean[:, :3], axis=1)
    assert np.std(rn - rc) == pytest.approx(0.02, rel=0.1)
    cosine = np.sum(noisy[:, :3] * clean[:, :3], axis=1) / (rn * rc)
    np.testing.assert_allclose(cosine, 1.0, atol=1e-5)


def test_convex_pieces_cover_a_non_convex_footprint():
    ell = np.array([[0, 0], [10, 0], [10, 4], [4, 4], [4, 10], [0, 10]], dtype=float)
    pieces = convex_pieces(ell)

    def cross(a, b):
        return a[0] * b[1] - a[1] * b[0]

    area = sum(
        0.5 * (cross(p[1] - p[0], p[2] - p[0]) + cross(p[2] - p[0], p[3] - p[0])) for p in pieces
    )
    assert area == pytest.approx(64.0)
    octagon = np.stack([np.cos(np.arange(8) * np.pi / 4), np.sin(np.arange(8) * np.pi / 4)], 1)
    assert len(convex_pieces(octagon)) == 3
    with pytest.raises(ValueError, match="3 distinct vertices"):
        convex_pieces(np.array([[0, 0], [1, 1], [0, 0]]))


def test_non_convex_building_blocks_rays(quiet_cfg):
    ell = np.array([[10, -10], [20, -10], [20, 10], [14, 10], [14, -4], [10, -4]], dtype=float)
    ls = LidarScene.build(
        flat_scene([Prism("building", Material.BUILDING, ell, 0.0, 10.0)]), quiet_cfg
    )
    s = scan_labeled(ls, None, sensor_pose(np.zeros(3), 0.0, quiet_cfg), np.random.default_rng(0))
    p = s.points[s.material == Material.BUILDING]
    # Returns lie on the outline facing the sensor: x = 10 (y < -4) or x = 14 (y > -4).
    lo = p[:, 1] < -4.05
    np.testing.assert_allclose(p[lo, 0], 10.0, atol=1e-3)
    hi = (p[:, 1] > -3.9) & (p[:, 1] < 9.9)
    np.testing.assert_allclose(p[hi, 0], 14.0, atol=1e-3)


def test_bad_inputs_raise(quiet_cfg):
    ls = LidarScene.build(flat_scene(), quiet_cfg)
    rng = np.random.default_rng(0)
    good = sensor_pose(np.zeros(3), 0.0, quiet_cfg)
    bad = good.copy()
    bad[0, 3] = np.nan
    with pytest.raises(ValueError, match="finite"):
        scan(ls, None, bad, rng)
    tilted = good.copy()
    tilted[:3, :3] = [[1, 0, 0], [0, np.cos(0.1), -np.sin(0.1)], [0, np.sin(0.1), np.cos(0.1)]]
    with pytest.raises(ValueError, match="roll/pitch"):
        scan(ls, None, tilted, rng)
    with pytest.raises(ValueError, match="exclude=3"):
        scan(ls, one_box(5, 0), good, rng, exclude=3)
    with pytest.raises(ValueError, match="size_m has shape"):
        AgentBoxes(np.zeros((2, 3)), np.zeros(2), np.zeros((3, 3)), np.zeros(2))
    with pytest.raises(ValueError, match="NaN"):
        AgentBoxes(np.full((1, 3), np.nan), np.zeros(1), np.ones((1, 3)), np.zeros(1))
    with pytest.raises(TypeError, match="LidarScene"):
        scan(flat_scene(), None, good, rng)
    with pytest.raises(ValueError, match="z1_m > z0_m"):
        LidarScene.build(
            flat_scene([Prism("pole", Material.POLE, rect(0, 0, 1, 1), 2.0, 1.0)]), quiet_cfg
        )


def test_compiled_beam_hits_equal_the_array_reference():
    """sim.lidar_kernels.beam_first_hits = sim.prisms.beam_hits + np.minimum.at, key for key."""
    from sim.lidar import _NO_HIT_KEY, object_prisms
    from sim.lidar_kernels import beam_first_hits
    from sim.prisms import beam_hits, column_hits

    building = Prism("building", Material.BUILDING, rect(10, -5, 20, 5), 0.0, 12.0)
    pole = Prism("pole", Material.POLE, rect(-6.1, 3.9, -5.9, 4.1), 0.0, 5.0)
    ls = LidarScene.build(flat_scene([building, pole]), LidarConfig(azimuth_step_deg=0.4))
    rng = np.random.default_rng(0)
    n = 12
    agents = AgentBoxes(
        np.c_[rng.uniform(-40, 40, (n, 2)), np.zeros(n)],
        rng.uniform(-np.pi, np.pi, n),
        np.tile([4.5, 1.9, 1.6], (n, 1)),
        np.zeros(n, np.int64),
    )
    rays = ls.rays
    for sx, sy, sz, yaw in [(0.0, 0.0, 1.8, 0.3), (5.0, -2.0, 3.5, -2.0)]:
        s = np.array([sx, sy])
        cw = rays.cos_az * np.float32(np.cos(yaw)) - rays.sin_az * np.float32(np.sin(yaw))
        sw = rays.sin_az * np.float32(np.cos(yaw)) + rays.cos_az * np.float32(np.sin(yaw))
        poly, normals, offsets, z0, z1, _, _ = object_prisms(ls, agents, None, s)
        z0, z1 = z0 - sz, z1 - sz
        pairs = column_hits(poly, normals, offsets, s, yaw, cw, sw, 120.0, (z0, z1), rays.el)
        ray, key = beam_hits(pairs, z0, z1, rays.tan_el, rays.first_up_beam, len(rays.az))
        want = np.full(len(rays.el) * len(rays.az), _NO_HIT_KEY, np.int64)
        np.minimum.at(want, ray, key)
        got = np.full_like(want, _NO_HIT_KEY)
        total = beam_first_hits(
            pairs.obj, pairs.col, pairs.t_in, pairs.t_out, z0, z1,
            rays.tan_el.astype(np.float64), rays.tan_el, rays.first_up_beam, len(rays.az), got,
        )  # fmt: skip
        assert total == len(ray) > 1000
        np.testing.assert_array_equal(got, want)


def test_compiled_column_pairs_equal_the_array_reference():
    """sim.lidar_kernels.column_pairs (inside column_hits) = column_pairs_reference."""
    from sim.prisms import column_hits, column_pairs_reference, edge_planes

    rng = np.random.default_rng(1)
    n_az = 900
    az = -np.pi + 2 * np.pi / n_az * np.arange(n_az)
    cw, sw = np.cos(az + 0.4).astype(np.float32), np.sin(az + 0.4).astype(np.float32)
    centres = rng.uniform(-60, 60, (80, 2))
    pieces = []
    for c in centres:  # random convex quads and triangles (repeated last vertex)
        ang = np.sort(rng.uniform(0, 2 * np.pi, 4))
        p = c + rng.uniform(0.3, 6.0) * np.c_[np.cos(ang), np.sin(ang)]
        pieces.append(p if rng.random() < 0.7 else p[[0, 1, 2, 2]])
    poly = np.asarray(pieces)
    normals, offsets = edge_planes(poly)
    s = np.array([1.5, -2.0])
    got = column_hits(poly, normals, offsets, s, 0.4, cw, sw, 120.0)
    # The reference on the same per-piece set-up (all pieces in range, none holding s).
    num = offsets - normals @ s
    rel = poly - s
    ang = np.arctan2(rel[..., 1], rel[..., 0])
    ang_c = np.arctan2(rel.mean(1)[:, 1], rel.mean(1)[:, 0])
    delta = (ang - ang_c[:, None] + np.pi) % (2 * np.pi) - np.pi
    step = 2 * np.pi / n_az
    a_lo = np.ceil((ang_c + delta.min(1) - 0.4 + np.pi) / step).astype(np.int64)
    a_hi = np.floor((ang_c + delta.max(1) - 0.4 + np.pi) / step).astype(np.int64)
    inside = np.all(num >= -1e-9, axis=1)
    obj = np.flatnonzero(~inside & (a_hi - a_lo + 1 > 0))
    want = column_pairs_reference(obj, a_lo, a_hi - a_lo + 1, normals, num, cw, sw)
    assert len(want.obj) > 500
    for name in ("obj", "col", "t_in", "t_out", "wall_cos"):
        np.testing.assert_array_equal(getattr(got, name), getattr(want, name), err_msg=name)
