"""The closed loop's BEV renderer without SUMO: frame sources, the scan cache, M and D."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from envs.bev import BevRenderer, _poses_along, check_frame_source
from envs.traffic import AgentFrame, History
from scenarios.scene import GroundPatch, Material, Prism, StaticScene
from sim.conventions import BevGrid

GRID = BevGrid(48, 1.0)


def rect(x0, y0, x1, y1):
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=np.float64)


def make_scene() -> StaticScene:
    """Flat asphalt, a raised sidewalk and one building."""
    return StaticScene(
        (
            GroundPatch(Material.ASPHALT, 0.0, rect(-130, -130, 130, 130), 0),
            GroundPatch(Material.SIDEWALK, 0.15, rect(-130, 8, 130, 12), 1),
        ),
        (Prism("building", Material.BUILDING, rect(15, -30, 25, -15), 0.0, 10.0),),
        np.array([[-130.0, -130.0], [130.0, 130.0]]),
    )


@pytest.fixture(scope="module")
def scene():
    return make_scene()


def agent_frame(t: int) -> AgentFrame:
    """Two cars at frame ``t``: one driving along +x, one parked."""
    return AgentFrame(
        time_s=0.1 * t,
        ids=("a", "b"),
        xy_m=np.array([[5.0 + 0.8 * t, -3.0], [-12.0, 4.0]]),
        yaw_rad=np.zeros(2),
        speed_mps=np.array([8.0, 0.0]),
        length_m=np.full(2, 4.5),
        width_m=np.full(2, 1.8),
        height_m=np.full(2, 1.5),
        agent_class=np.zeros(2, np.int64),
        road_ids=("e", "e"),
    )


def fake_env(frames: int, tau: int = 10):
    """An env-like object with ``frames`` frames of history (ego driving along +x)."""
    hist = History(tau)
    for t in range(frames):
        hist.push(agent_frame(t), (-20.0 + 0.5 * t, 0.0, 0.0, 5.0))
    route = SimpleNamespace(xy_m=np.array([[-40.0, 0.0], [40.0, 0.0]]))
    return SimpleNamespace(
        history=hist,
        sim=SimpleNamespace(time_s=0.1 * (frames - 1)),
        ego=SimpleNamespace(ref_path=route),
        config=SimpleNamespace(ego_length_m=4.5, ego_width_m=1.8),
    )


def test_an_unknown_frame_source_is_refused_with_the_known_ones(scene):
    with pytest.raises(ValueError, match=r"unknown BEV frame source 'camera'.*'lidar', 'analytic'"):
        BevRenderer(scene, GRID, "camera")
    assert check_frame_source("lidar") == "lidar"


def test_lidar_replans_scan_only_new_frames_and_match_a_fresh_renderer(scene):
    cached = BevRenderer(scene, GRID, "lidar")
    first = cached.scene_sample(fake_env(10), ("a", "b"), 10)
    scans_after_first = cached.scans_cast
    route_scans = len(_poses_along(np.array([[-40.0, 0.0], [40.0, 0.0]]), 4.0))
    assert route_scans == 21
    assert scans_after_first == 10 + route_scans
    env = fake_env(15)  # 5 frames later: a 2 Hz replan
    again = cached.scene_sample(env, ("a", "b"), 10)
    assert cached.scans_cast == scans_after_first + 5  # the route map is kept too
    assert cached.frames_drawn == 20
    fresh = BevRenderer(scene, GRID, "lidar").scene_sample(env, ("a", "b"), 10)
    np.testing.assert_array_equal(again.bev, fresh.bev)
    np.testing.assert_array_equal(again.static_map, fresh.static_map)
    assert first.bev.shape == (10, 3, 48, 48) and first.bev.dtype == np.float32
    assert first.bev[:, 2].max() > 0 and first.static_map.max() > 0
    assert not np.array_equal(first.bev, again.bev)  # the local frame moved


def test_same_content_same_scan_and_a_new_seed_new_noise(scene):
    env = fake_env(10)
    a = BevRenderer(scene, GRID, "lidar", seed=0).scene_sample(env, ("a",), 10)
    b = BevRenderer(scene, GRID, "lidar", seed=0).scene_sample(env, ("a",), 10)
    c = BevRenderer(scene, GRID, "lidar", seed=1).scene_sample(env, ("a",), 10)
    np.testing.assert_array_equal(a.bev, b.bev)
    assert not np.array_equal(a.bev, c.bev)


def test_both_sources_share_local_frame_tracks_and_d(scene):
    env = fake_env(12)
    li = BevRenderer(scene, GRID, "lidar").scene_sample(env, ("a", "b"), 10)
    an = BevRenderer(scene, GRID, "analytic").scene_sample(env, ("a", "b"), 10)
    np.testing.assert_array_equal(li.world_from_local, an.world_from_local)
    np.testing.assert_array_equal(li.past_xy_m, an.past_xy_m)
    np.testing.assert_array_equal(li.nondrivable, an.nondrivable)
    # The ego at frame 2 of the history is the local origin; agent a is 25.6 m ahead.
    np.testing.assert_allclose(li.past_xy_m[0, 0], [6.6 + 20.0 - 1.0, -3.0], atol=1e-5)
    # Both see the parked car: occupied where it stands, 7 m ahead and 4 m left.
    col, row = int(24 + (-12.0 + 19.0)), int(24 - 4.0)
    assert li.bev[-1, 2, row, col] > 0 and an.bev[-1, 2, row, col] > 0


def test_poses_along_a_route():
    p = _poses_along(np.array([[0.0, 0.0], [0.0, 10.0], [0.0, 10.0]]), 4.0)
    assert [(round(x, 6), round(y, 6)) for x, y, _ in p] == [(0, 0), (0, 4), (0, 8)]
    assert all(yaw == pytest.approx(np.pi / 2) for _, _, yaw in p)
    assert _poses_along(np.array([[3.0, 4.0]]), 4.0) == [(3.0, 4.0, 0.0)]
