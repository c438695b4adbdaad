"""The compiled kernels equal their NumPy references on random inputs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from envs import fastgeom
from envs import metrics as M
from envs.geometry import box_corners, boxes_overlap
from envs.observations import EGO_FEATURES
from envs.planners import (
    box_gaps_reference,
    box_hits,
    disc_hits,
    project_on_path,
    speed_profiles,
)

EGO_WIDTH = EGO_FEATURES.index("width_m")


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


def test_speed_profiles_equal_reference():
    rng = np.random.default_rng(3)
    targets = np.array([-8.0, -4.0, -1.0, 0.0, 1.0, 2.0])
    for _ in range(50):
        args = (
            float(rng.uniform(0, 15)),
            float(rng.uniform(-8, 2)),
            targets,
            3.5,
            2.5,
            bool(rng.integers(2)),
            float(rng.uniform(5, 15)),
            30,
            0.1,
        )
        np.testing.assert_allclose(
            fastgeom.speed_profiles(*args), speed_profiles(*args), rtol=0, atol=1e-9
        )


def test_disc_hits_equal_reference():
    rng = np.random.default_rng(4)
    hits = soon = 0
    for _ in range(60):
        c, n, k, t = 5, int(rng.integers(1, 5)), int(rng.integers(1, 4)), 20
        e_xy = np.cumsum(rng.uniform(0, 1.5, (c, t, 1)) * np.array([1.0, 0.0]), axis=1)
        e_dir = np.broadcast_to(np.array([1.0, 0.0]), (c, t, 2)).copy()
        pos0 = rng.uniform(-15, 25, (n, 2))
        vel = rng.normal(0, 6, (n, k, 1, 2))
        fut = pos0[:, None, None] + vel * 0.1 * np.arange(1, t + 1)[None, None, :, None]
        fut[0, 0, :3] = pos0[0]  # a standing start uses the heading now
        h = rng.uniform(-math.pi, math.pi, n)
        h0 = np.stack([np.cos(h), np.sin(h)], -1)
        a_len = rng.uniform(0.5, 8.0, n)
        a_r = np.hypot(a_len / 6.0, rng.uniform(0.5, 2.5, n) / 2.0)
        args = (e_xy, e_dir, 4.5, math.hypot(0.75, 0.9), fut, pos0, h0, a_len, a_r, 1.0, 10)
        got, want = fastgeom.disc_hits(*args), disc_hits(*args)
        np.testing.assert_array_equal(got[0], want[0])
        np.testing.assert_array_equal(got[1], want[1])
        hits += int(want[0].sum())
        soon += int(want[1].sum())
    assert hits > 50 and 0 < soon < hits


def _kinematics_obs(rng: np.random.Generator) -> dict:
    """A random kinematics observation: a bent path ahead and agents around it."""
    from envs.observations import AGENT_FEATURES, EGO_FEATURES

    n = 16
    bend = float(rng.uniform(-0.06, 0.06))
    s = 2.5 * np.arange(32)
    path = np.stack([np.sin(bend * s) / bend, (1 - np.cos(bend * s)) / bend], -1)
    ag = np.zeros((n, len(AGENT_FEATURES)), np.float32)
    k = int(rng.integers(0, n + 1))
    near = path[rng.integers(0, 32, k)] + rng.normal(0.0, 2.0, (k, 2))
    yaw = rng.uniform(-math.pi, math.pi, k)
    yaw[: k // 2] = rng.normal(0.0, 0.3, k // 2)  # half of them drive along
    v = rng.uniform(0, 12, k)
    ag[:k, 0] = rng.random(k) < 0.9
    ag[:k, 1:3] = near
    ag[:k, 3], ag[:k, 4] = v * np.cos(yaw), v * np.sin(yaw)
    ag[:k, 5], ag[:k, 6] = np.cos(yaw), np.sin(yaw)
    ag[:k, 7], ag[:k, 8] = rng.uniform(0.5, 12, k), rng.uniform(0.5, 2.6, k)
    ego = np.zeros(len(EGO_FEATURES), np.float32)
    ego[EGO_FEATURES.index("length_m")] = rng.uniform(3.5, 5.5)
    ego[EGO_FEATURES.index("signal_state")] = rng.choice([0.0, 0.5, 1.0])
    ego[EGO_FEATURES.index("signal_dist_m")] = rng.uniform(0, 60)
    return {"ego": ego, "agents": ag, "path": path.astype(np.float32)}


def test_leader_equals_reference():
    from envs.planners import leader, leader_reference

    rng = np.random.default_rng(5)
    found = 0
    for trial in range(600):
        obs = _kinematics_obs(rng)
        ref = leader_reference(obs)
        assert leader(obs) == ref, trial
        found += ref[0] is not None
    assert found > 100


def test_agent_table_and_points_at_equal_reference():
    from envs.geometry import apply, local_from_world, rotate
    from envs.road import LanePath
    from envs.traffic import VULNERABLE

    rng = np.random.default_rng(6)
    lo = np.tile(np.array([0, -60, -60, -70, -70, -1, -1, 0, 0, 0], np.float32), (16, 1))
    hi = np.tile(np.array([1, 60, 60, 70, 70, 1, 1, 25, 5, 1], np.float32), (16, 1))
    for trial in range(300):
        a = _scene(rng, int(rng.integers(0, 30)), 80.0)
        cls = rng.integers(0, 4, len(a["xy"]))
        rows = rng.permutation(len(a["xy"]))[: int(rng.integers(0, 17))]
        t = local_from_world(*rng.uniform(-50, 50, 2), float(rng.uniform(-4, 4)))
        ego_yaw = float(rng.uniform(-4, 4))
        vel = a["v"][:, None] * np.stack([np.cos(a["yaw"]), np.sin(a["yaw"])], -1)
        ref = np.zeros((16, 10), np.float32)
        k = len(rows)
        ref[:k, 0] = 1.0
        ref[:k, 1:3] = apply(t, a["xy"][rows])
        ref[:k, 3:5] = rotate(t, vel[rows])
        ref[:k, 5], ref[:k, 6] = np.cos(a["yaw"][rows] - ego_yaw), np.sin(a["yaw"][rows] - ego_yaw)
        ref[:k, 7], ref[:k, 8] = a["length"][rows], a["width"][rows]
        ref[:k, 9] = (cls[rows] == VULNERABLE[0]) | (cls[rows] == VULNERABLE[1])
        fast = fastgeom.agent_table(
            apply(t, a["xy"][rows]), rotate(t, vel[rows]), a["yaw"], a["length"], a["width"],
            cls, rows, ego_yaw, VULNERABLE, lo, hi,
        )  # fmt: skip
        np.testing.assert_array_equal(fast, np.clip(ref, lo, hi), err_msg=f"trial {trial}")
        path = LanePath.from_points(np.cumsum(rng.uniform(-3, 6, (int(rng.integers(2, 9)), 2)), 0))
        s0, step = float(rng.uniform(-10, path.length_m + 10)), float(rng.uniform(0.5, 3))
        np.testing.assert_array_equal(
            fastgeom.points_at(path.xy_m, path.s_m, s0, step, 32),
            path.point_at(s0 + step * np.arange(32)),
        )


def test_leader_equals_reference_in_float64():
    from envs.planners import leader, leader_reference

    rng = np.random.default_rng(7)
    for trial in range(200):
        obs = {k: v.astype(np.float64) for k, v in _kinematics_obs(rng).items()}
        assert leader(obs) == leader_reference(obs), trial


def test_disc_hits_equal_reference_near_the_limit():
    """Agents placed around the contact distance (the kernel skips far pairs early)."""
    rng = np.random.default_rng(8)
    hits = misses = 0
    for _ in range(150):
        c, n, k, t = 4, int(rng.integers(1, 6)), int(rng.integers(1, 4)), 15
        e_xy = np.cumsum(rng.uniform(0, 1.2, (c, t, 1)) * np.array([1.0, 0.3]), axis=1)
        th = rng.uniform(-0.3, 0.3, (c, t))
        e_dir = np.stack([np.cos(th), np.sin(th)], -1)
        e_len, e_r = 4.5, math.hypot(0.75, 0.9)
        a_len = rng.uniform(0.5, 12.0, n)
        a_r = np.hypot(a_len / 6.0, rng.uniform(0.5, 2.5, n) / 2.0)
        margin = rng.uniform(0.0, 1.0, n)
        # centres at about the largest distance that can still touch
        reach = a_r + e_r + margin + (a_len + e_len) / 3.0
        ang = rng.uniform(-math.pi, math.pi, (n, k, t))
        r = reach[:, None, None] * rng.uniform(0.6, 1.05, (n, k, 1))
        fut = e_xy[0][None, None] + np.stack([r * np.cos(ang), r * np.sin(ang)], -1)
        pos0 = fut[:, 0, 0] - rng.normal(0, 0.5, (n, 2))
        h = rng.uniform(-math.pi, math.pi, n)
        h0 = np.stack([np.cos(h), np.sin(h)], -1).astype(np.float32).astype(np.float64)
        turn_r = np.where(rng.random(n) < 0.3, 0.0, rng.uniform(2.0, 10.0, n))
        rear = np.where(rng.random(n) < 0.4, 0.0, rng.uniform(0.1, 0.45, n) * a_len)
        tangent = bool(rng.random() < 0.5)
        chord = np.where(rng.random(n) < 0.5, 0.0, rng.uniform(0.1, 0.5, n) * a_len)
        args = (
            e_xy,
            e_dir,
            e_len,
            e_r,
            fut,
            pos0,
            h0,
            a_len,
            a_r,
            margin,
            5,
            turn_r,
            rear,
            tangent,
            chord,
        )
        got, want = fastgeom.disc_hits(*args), disc_hits(*args)
        np.testing.assert_array_equal(got[0], want[0])
        np.testing.assert_array_equal(got[1], want[1])
        hits += int(want[0].sum())
        misses += int((~want[0]).sum())
    assert hits > 100 and misses > 100


def test_box_hits_and_gaps_equal_reference_near_the_limit():
    """Agents placed around the largest centre distance at which the boxes can still come
    within the margin (the kernel skips far pairs early), headings of every kind."""
    rng = np.random.default_rng(13)
    hits = misses = soon = 0
    for _ in range(150):
        c, n, k, t = 4, int(rng.integers(1, 6)), int(rng.integers(1, 4)), 15
        e_xy = np.cumsum(rng.uniform(0, 1.2, (c, t, 1)) * np.array([1.0, 0.3]), axis=1)
        th = rng.uniform(-0.3, 0.3, (c, t))
        e_dir = np.stack([np.cos(th), np.sin(th)], -1)
        e_len, e_wid = 4.5, 1.8
        a_len, a_wid = rng.uniform(0.5, 12.0, n), rng.uniform(0.5, 2.5, n)
        margin = rng.uniform(0.0, 1.0, n)
        reach = margin + 0.5 * np.hypot(a_len, a_wid) + 0.5 * math.hypot(e_len, e_wid)
        ang = rng.uniform(-math.pi, math.pi, (n, k, t))
        r = reach[:, None, None] * rng.uniform(0.3, 1.05, (n, k, 1))
        fut = e_xy[0][None, None] + np.stack([r * np.cos(ang), r * np.sin(ang)], -1)
        fut[0, 0, :3] = fut[0, 0, 0]  # standing for a while: the heading now is used
        pos0 = fut[:, 0, 0] - rng.normal(0, 0.5, (n, 2))
        pos0[0] = fut[0, 0, 0]
        h = rng.uniform(-math.pi, math.pi, n)
        h0 = np.stack([np.cos(h), np.sin(h)], -1).astype(np.float32).astype(np.float64)
        turn_r = np.where(rng.random(n) < 0.3, 0.0, rng.uniform(2.0, 10.0, n))
        rear = np.where(rng.random(n) < 0.4, 0.0, rng.uniform(0.1, 0.45, n) * a_len)
        tangent = bool(rng.random() < 0.5)
        chord = np.where(rng.random(n) < 0.5, 0.0, rng.uniform(0.1, 0.5, n) * a_len)
        args = (
            e_xy,
            e_dir,
            e_len,
            e_wid,
            fut,
            pos0,
            h0,
            a_len,
            a_wid,
            margin,
            5,
            turn_r,
            rear,
            tangent,
            chord,
        )
        got, want = fastgeom.box_hits(*args), box_hits(*args)
        np.testing.assert_array_equal(got[0], want[0])
        np.testing.assert_array_equal(got[1], want[1])
        np.testing.assert_array_equal(
            fastgeom.box_gaps(pos0, h0, a_len, a_wid, e_len, e_wid),
            box_gaps_reference(pos0, h0, a_len, a_wid, e_len, e_wid),
        )
        hits += int(want[0].sum())
        misses += int((~want[0]).sum())
        soon += int(want[1].sum())
    assert hits > 100 and misses > 100 and 0 < soon < hits


def test_curve_speed_accel_equals_reference():
    from envs.planners import (
        PredictionPlannerParams,
        curve_speed_accel,
        curve_speed_accel_reference,
    )

    rng = np.random.default_rng(9)
    p = PredictionPlannerParams()
    finite = 0
    for trial in range(400):
        obs = _kinematics_obs(rng)
        if trial % 3 == 0:  # kinks, repeated points and U-turns
            steps = rng.normal(0, 2, (32, 2)) * (rng.random((32, 1)) < 0.8)
            obs["path"] = np.cumsum(steps, 0).astype(np.float32)
        for v in (0.0, 6.0, 14.0):
            ref = curve_speed_accel_reference(obs, v, p)
            assert curve_speed_accel(obs, v, p) == ref, trial
            finite += math.isfinite(ref)
    assert finite > 100


def test_ego_poses_equal_along_path():
    from envs.planners import along_path, path_arclength

    rng = np.random.default_rng(10)
    for _ in range(100):
        path = np.cumsum(rng.uniform(-2, 4, (int(rng.integers(2, 33)), 2)), 0)
        path[1] = path[0] if rng.random() < 0.2 else path[1]  # a repeated point
        st = np.cumsum(rng.uniform(0, 1.5, (6, 20)), 1) - rng.uniform(0, 3)
        s = path_arclength(path)
        xy, nxt = along_path(path, s, st), along_path(path, s, st + 0.5)
        d = (nxt - xy) / np.maximum(np.linalg.norm(nxt - xy, axis=-1, keepdims=True), 1e-9)
        got_xy, got_d = fastgeom.ego_poses(path, st, 0.5)
        np.testing.assert_array_equal(got_xy, xy)
        np.testing.assert_array_equal(got_d, d)


@pytest.mark.parametrize("body", ["boxes", "discs"])
@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_agent_futures_equal_reference(dtype, body):
    from envs.planners import PredictionPlannerParams, agent_futures, agent_futures_reference

    rng = np.random.default_rng(11)
    p = PredictionPlannerParams(body=body)
    same = 0
    for trial in range(200):
        obs = _kinematics_obs(rng)
        n, k, t = 16, 6, 40
        ag = obs["agents"]
        ag[:, 1] = rng.uniform(-20, 20, n)  # followers and agents ahead
        ag[:, 5] = rng.choice([1.0, 0.70710677, 0.70710683, 0.2], n)
        base = ag[:, None, None, 1:3] + 0.1 * np.arange(1, t + 1)[None, None, :, None]
        spread = rng.normal(0, 1, (n, k, t, 2)) * (rng.random() < 0.5)
        obs["pred_xy"] = (base + spread).astype(np.float32)
        obs["pred_valid"] = (rng.random((n, t)) < 0.8).astype(np.float32)
        obs["pred_weights"] = np.full((n, k), 1.0 / k, np.float32)
        obs["ego"][EGO_WIDTH] = 1.9
        obs = {key: v.astype(dtype) for key, v in obs.items()}
        got, want = agent_futures(obs, 25, p), agent_futures_reference(obs, 25, p)
        for g, w in zip(got, want, strict=True):
            assert g.dtype == w.dtype and g.shape == w.shape, trial
            np.testing.assert_array_equal(g, w, err_msg=f"trial {trial}")
        same += got[1].shape[1] == 1
    assert 20 < same < 180


def test_max_outside_equals_distance_outside():
    from envs.road import DrivableArea

    rng = np.random.default_rng(12)
    poly = [np.array([[0.0, 0.0], [30.0, 0.0], [30.0, 8.0], [0.0, 8.0]])]
    area = DrivableArea.from_polygons(poly, np.array([[0.0, 0.0], [30.0, 8.0]]), 0.2)
    for _ in range(500):
        pts = rng.uniform(-35, 65, (4, 2))  # some off the raster
        want = float(area.distance_outside_m(pts).max())
        got = fastgeom.max_outside_m(pts, area.origin_xy_m, area.res_m, area.outside_m)
        assert got == want


def test_nearest_agents_equals_reference():
    from types import SimpleNamespace

    from envs.observations import nearest_agents, nearest_agents_reference

    rng = np.random.default_rng(13)
    for trial in range(500):
        n = int(rng.integers(0, 40))
        xy = rng.uniform(-80, 80, (n, 2))
        if n > 3:  # equal distances keep their order
            xy[1], xy[3] = xy[0], -xy[0]
        ag = SimpleNamespace(ids=tuple(map(str, range(n))), xy_m=xy)
        ego = np.zeros(2) if trial % 2 else rng.uniform(-5, 5, 2)
        for k in (1, 16):
            got, want = nearest_agents(ego, ag, k, 60.0), nearest_agents_reference(ego, ag, k, 60.0)
            assert got.dtype == want.dtype
            np.testing.assert_array_equal(got, want)


def test_compiled_binary_searches_equal_searchsorted():
    a = np.array([0.0, 1.0, 1.0, 2.5, 4.0])
    for q in (-1.0, 0.0, 0.5, 1.0, 2.5, 3.0, 4.0, 9.0):
        assert fastgeom._search_right(a, q) == np.searchsorted(a, q, side="right")
        assert fastgeom._search_left(a, q) == np.searchsorted(a, q, side="left")


def _kinked_sample(kink_deg: float = 30.0, t: int = 20, step_m: float = 0.45) -> np.ndarray:
    """``(1, 1, t, 2)``: straight along +x at ``step_m`` per step from the origin, then
    from step 10 on at ``kink_deg`` to the right."""
    d = np.tile([1.0, 0.0], (t, 1))
    d[10:] = [math.cos(math.radians(-kink_deg)), math.sin(math.radians(-kink_deg))]
    return np.cumsum(step_m * d, axis=0)[None, None]


@pytest.mark.parametrize("impl", ["reference", "compiled"])
def test_turn_radius_bounds_how_fast_a_body_turns(impl):
    """A body on a path it can drive (a circle wider than its turning radius) faces its
    direction of travel; at a kink it turns by at most |step| / R per step."""
    from envs.planners import _travel_dirs

    def dirs(fut, pos0, h0, r):
        if impl == "reference":
            return _travel_dirs(fut, pos0, h0, r)
        out = np.empty((fut.shape[2], 2))
        fastgeom._travel_dirs(
            fut,
            pos0,
            h0,
            np.array([float(r)]),
            np.zeros(1),
            False,
            np.zeros(1),
            0,
            0,
            out,
            *_scratch(fut),
        )
        return out[None, None]

    rad, step = 6.0, 0.45
    th = np.arange(1, 21) * step / rad  # a left circle of 6 m radius from the origin, heading +x
    circle = np.stack([rad * np.sin(th), rad * (1.0 - np.cos(th))], -1)[None, None]
    pos0, h0 = np.zeros((1, 2)), np.array([[1.0, 0.0]])
    np.testing.assert_allclose(dirs(circle, pos0, h0, 4.0), dirs(circle, pos0, h0, 0.0), atol=1e-12)

    kinked = _kinked_sample()
    free, bound = dirs(kinked, pos0, h0, 0.0)[0, 0], dirs(kinked, pos0, h0, 4.0)[0, 0]
    yaw_free, yaw = np.arctan2(free[:, 1], free[:, 0]), np.arctan2(bound[:, 1], bound[:, 0])
    assert yaw_free[10] == pytest.approx(math.radians(-30.0))  # unbounded: turned at once
    turn = np.abs(np.diff(np.concatenate([[0.0], yaw])))
    assert np.all(turn <= step / 4.0 + 1e-9)
    assert turn[10] == pytest.approx(step / 4.0)  # the bound is reached, not more
    assert yaw[-1] == pytest.approx(math.radians(-30.0))  # and it catches up
    np.testing.assert_allclose(np.linalg.norm(bound, axis=1), 1.0)

    # standing after moving: bounded keeps its last heading, unbounded falls back to h0
    stops = np.concatenate([kinked[:, :, :12], np.repeat(kinked[:, :, 11:12], 8, axis=2)], 2)
    np.testing.assert_allclose(dirs(stops, pos0, h0, 4.0)[0, 0, -1], bound[11], atol=1e-12)
    np.testing.assert_allclose(dirs(stops, pos0, h0, 0.0)[0, 0, -1], [1.0, 0.0])


@pytest.mark.parametrize("impl", ["reference", "compiled"])
def test_a_kinked_sample_beside_the_ego_no_longer_swings_into_it(impl):
    """The case of the closed loop: a car in the next lane, on the ego's right, whose
    predicted right turn kinks where it leaves its lane. Facing each step's direction,
    its box turns 45 degrees about its centre at once and its rear corner comes within
    the margin of the ego; with its turning radius bounded it does not."""
    hits_fn = box_hits if impl == "reference" else fastgeom.box_hits
    t = 20
    e_xy = np.stack([0.45 * np.arange(1, t + 1), np.zeros(t)], -1)[None]  # ego along +x
    e_dir = np.broadcast_to([1.0, 0.0], (1, t, 2)).copy()
    fut = _kinked_sample(45.0) + np.array([0.0, -3.2])  # next lane, 3.2 m to the right
    pos0, h0 = np.array([[0.0, -3.2]]), np.array([[1.0, 0.0]])
    args = (e_xy, e_dir, 4.5, 1.8, fut, pos0, h0, np.array([4.5]), np.array([1.8]), 0.5, 10)
    assert hits_fn(*args, 0.0)[0].all()
    assert not hits_fn(*args, 4.0)[0].any()
    np.testing.assert_array_equal(hits_fn(*args)[0], hits_fn(*args, 0.0)[0])  # default: unbounded


def _dirs(impl, fut, pos0, h0, r, d):
    from envs.planners import _travel_dirs

    if impl == "reference":
        return _travel_dirs(fut, pos0, h0, r, d)[0, 0]
    out = np.empty((fut.shape[2], 2))
    fastgeom._travel_dirs(
        fut,
        pos0,
        h0,
        np.array([float(r)]),
        np.array([float(d)]),
        False,
        np.zeros(1),
        0,
        0,
        out,
        *_scratch(fut),
    )
    return out


@pytest.mark.parametrize("impl", ["reference", "compiled"])
def test_a_rear_axle_makes_the_body_trail_its_path(impl):
    """With a rear axle d behind the centre the body follows a tractrix: on a straight
    path it faces along it; on a circle of radius rho it settles at asin(d / rho) inside
    the centre's tangent (the rear axle on the smaller circle), where without one it
    faces the tangent; and its heading changes more slowly the longer the axle."""
    pos0, h0 = np.zeros((1, 2)), np.array([[1.0, 0.0]])
    line = np.stack([0.4 * np.arange(1, 31), np.zeros(30)], -1)[None, None]
    np.testing.assert_allclose(_dirs(impl, line, pos0, h0, 0.0, 3.0), [[1.0, 0.0]] * 30, atol=1e-12)

    rho, step = 15.0, 0.1
    th = np.arange(1, 1501) * step / rho  # a left circle, heading +x at the origin
    circle = np.stack([rho * np.sin(th), rho * (1.0 - np.cos(th))], -1)[None, None]
    d = 3.0
    yaw = np.unwrap(np.arctan2(*_dirs(impl, circle, pos0, h0, 0.0, d)[:, ::-1].T))
    lag = th - yaw  # the tangent's heading minus the body's
    assert lag[-1] == pytest.approx(math.asin(d / rho), abs=0.01)
    free = _dirs(impl, circle, pos0, h0, 0.0, 0.0)
    free_yaw = np.unwrap(np.arctan2(free[:, 1], free[:, 0]))
    assert np.abs(th - free_yaw).max() < step / rho  # the chord's direction
    short = np.unwrap(np.arctan2(*_dirs(impl, circle, pos0, h0, 0.0, 1.0)[:, ::-1].T))
    assert np.all(short[:50] >= yaw[:50] - 1e-12) and short[20] > yaw[20] + 0.01


@pytest.mark.parametrize("impl", ["reference", "compiled"])
def test_a_bus_starting_a_turn_beside_the_ego_keeps_its_rear_in_its_lane(impl):
    """The case of the closed loop: a 12 m bus in the next lane on the ego's left, beside
    the standing ego, whose predicted path drifts left as it starts a left turn. Its box
    turned towards each step's direction swings its rear corner into the margin of the
    ego; turned about its rear axle, the rear stays in its lane."""
    hits_fn = box_hits if impl == "reference" else fastgeom.box_hits
    t = 25
    e_xy = np.zeros((1, t, 2))  # the ego stands at the origin, heading +x
    e_dir = np.broadcast_to([1.0, 0.0], (1, t, 2)).copy()
    s = 0.15 * np.arange(1, t + 1)  # the bus moves off slowly, bending left from 1 m on
    y = 3.2 + 0.5 * np.maximum(s - 1.0, 0.0) ** 2 / 4.0
    fut = np.stack([4.0 + s, y], -1)[None, None]
    pos0, h0 = np.array([[4.0, 3.2]]), np.array([[1.0, 0.0]])
    args = (e_xy, e_dir, 4.5, 1.8, fut, pos0, h0, np.array([12.0]), np.array([2.55]), 0.5, 10)
    assert hits_fn(*args, 4.0)[0].all()
    assert not hits_fn(*args, 4.0, 0.25 * 12.0)[0].any()
    np.testing.assert_array_equal(hits_fn(*args, 4.0)[0], hits_fn(*args, 4.0, 0.0)[0])


def test_agent_rear_axle_frac_must_be_a_fraction_behind_the_centre():
    from envs.planners import PredictionPlannerParams

    for bad in (-0.1, 0.5, float("nan")):
        with pytest.raises(ValueError, match="agent_rear_axle_frac"):
            PredictionPlannerParams(agent_rear_axle_frac=bad)


def test_agent_turn_radius_must_not_be_negative():
    from envs.planners import PredictionPlannerParams

    with pytest.raises(ValueError, match="agent_turn_radius_m"):
        PredictionPlannerParams(agent_turn_radius_m=-1.0)


def test_near_rows_equal_reference():
    from envs.planners import near_rows_reference

    rng = np.random.default_rng(5)
    kept = 0
    for trial in range(300):
        c, t, n, k = (int(rng.integers(lo, hi)) for lo, hi in ((1, 9), (1, 30), (0, 12), (1, 7)))
        e_xy = np.cumsum(rng.normal(0, 1, (c, t, 2)), axis=1)
        fut = rng.uniform(-30, 30, (n, 1, 1, 2)) + np.cumsum(rng.normal(0, 1, (n, k, t, 2)), axis=2)
        reach = rng.uniform(0.0, 8.0, n)
        if trial % 10 == 0 and n:  # a NaN leaves that agent out, as NumPy's comparisons do
            fut[rng.integers(n), 0, 0, rng.integers(2)] = np.nan
        got, want = fastgeom.near_rows(e_xy, fut, reach), near_rows_reference(e_xy, fut, reach)
        assert got.dtype == want.dtype, trial
        np.testing.assert_array_equal(got, want, err_msg=f"trial {trial}")
        kept += len(got)
    assert 0 < kept
    e_nan = np.full((2, 3, 2), np.nan)  # NaN in the ego's centres: nothing is near
    assert fastgeom.near_rows(e_nan, np.zeros((2, 1, 3, 2)), np.ones(2)).size == 0


def test_const_vel_equals_const_vel_predictor():
    from drogon.predictor import ConstVelPredictor
    from sim.sample import SceneSample

    rng = np.random.default_rng(9)
    for trial in range(100):
        n, tau, delta, k = (int(rng.integers(a, b)) for a, b in ((0, 12), (1, 8), (1, 45), (1, 21)))
        xy = rng.uniform(-80, 80, (n, tau, 2)).astype(np.float32)
        valid = rng.random((n, tau)) < 0.7
        z = np.zeros(0, np.float32)
        scene = SceneSample(
            bev=z, static_map=z, nondrivable=z, past_xy_m=xy, past_valid=valid,
            future_xy_m=np.zeros((n, 0, 2), np.float32), future_valid=np.zeros((n, 0), bool),
            zone=np.zeros(n, np.int64), dest_zone=np.zeros(n, np.int64),
            agent_class=np.zeros(n, np.int64), world_from_local=np.eye(3), meta={},
        )  # fmt: skip
        want = ConstVelPredictor(delta=int(delta)).predict(scene, k=int(k)).trajectories_m
        got = fastgeom.const_vel(xy, valid, delta, 0.1, k)
        assert got.dtype == want.dtype and got.shape == want.shape, trial
        np.testing.assert_array_equal(got, want, err_msg=f"trial {trial}")


@pytest.mark.parametrize("impl", ["reference", "compiled"])
def test_a_tangent_heading_does_not_lag_a_circle(impl):
    """On a circle the step direction lags the tangent by half a step's angle; the
    tangent heading (from the step before to the step after) is the tangent itself."""
    from envs.planners import _travel_dirs

    rho, n = 20.0, 12
    ang = np.linspace(0.0, 0.5, n + 1)
    pts = rho * np.stack([np.sin(ang), 1.0 - np.cos(ang)], -1)
    fut, pos0, h0 = pts[None, None, 1:], pts[:1], np.array([[1.0, 0.0]])

    def dirs(tangent):
        if impl == "reference":
            return _travel_dirs(fut, pos0, h0, 0.0, 0.0, tangent)[0, 0]
        out = np.empty((n, 2))
        fastgeom._travel_dirs(
            fut, pos0, h0, np.zeros(1), np.zeros(1), tangent, np.zeros(1), 0, 0, out, *_scratch(fut)
        )
        return out

    want = np.stack([np.cos(ang[1:]), np.sin(ang[1:])], -1)  # the tangent at each point
    step = np.degrees(np.arccos(np.clip((dirs(False) * want).sum(-1), -1, 1)))
    tang = np.degrees(np.arccos(np.clip((dirs(True) * want).sum(-1), -1, 1)))
    half = np.degrees(0.5 * (ang[1] - ang[0]))
    np.testing.assert_allclose(step, half, atol=1e-6)
    np.testing.assert_allclose(tang[:-1], 0.0, atol=1e-6)  # the last step has no step after


def _scratch(fut):
    """The path scratch arrays the compiled ``_travel_dirs`` takes from its caller."""
    return np.empty((fut.shape[2] + 1, 2)), np.empty(fut.shape[2] + 1)


def _chord_compiled(fut, pos0, h0, r, d, tangent, c):
    n, k, t = fut.shape[:3]
    out = np.empty((n, k, t, 2))
    for i in range(n):
        for j in range(k):
            fastgeom._travel_dirs(fut, pos0, h0, r, d, tangent, c, i, j, out[i, j], *_scratch(fut))
    return out


def test_chord_headings_equal_reference():
    """The compiled chord equals the NumPy reference, on random paths with standing
    spells, repeated points and chords longer than the path: to the bit on its own or
    with the tangent, and to rounding with a turn radius or a rear axle (whose rotation
    goes through NumPy's and libm's trigonometry)."""
    from envs.planners import _travel_dirs

    rng = np.random.default_rng(21)
    for trial in range(200):
        n, k, t = int(rng.integers(1, 5)), int(rng.integers(1, 4)), int(rng.integers(1, 26))
        steps = rng.normal(0.0, 1.0, (n, k, t, 2)) * rng.uniform(0.0, 1.5, (n, k, t, 1))
        steps[rng.random((n, k, t)) < 0.2] = 0.0  # standing, repeated points
        pos0 = rng.normal(0.0, 5.0, (n, 2))
        fut = pos0[:, None, None] + np.cumsum(steps, axis=2)
        h = rng.uniform(-math.pi, math.pi, n)
        h0 = np.stack([np.cos(h), np.sin(h)], -1)
        r = np.where(rng.random(n) < 0.5, 0.0, rng.uniform(2.0, 10.0, n))
        d = np.where(rng.random(n) < 0.7, 0.0, rng.uniform(0.5, 3.0, n))
        c = np.where(rng.random(n) < 0.2, 0.0, rng.uniform(0.1, 8.0, n))
        tangent = bool(rng.random() < 0.5)
        z = np.zeros(n)
        want = _travel_dirs(fut, pos0, h0, z, z, tangent, c)
        got = _chord_compiled(fut, pos0, h0, z, z, tangent, c)
        np.testing.assert_array_equal(got, want, err_msg=f"trial {trial}")
        want = _travel_dirs(fut, pos0, h0, r, d, tangent, c)
        got = _chord_compiled(fut, pos0, h0, r, d, tangent, c)
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12, err_msg=f"trial {trial}")


@pytest.mark.parametrize("impl", ["reference", "compiled"])
def test_a_chord_of_a_circle_is_its_tangent_and_straightens_a_turn_early(impl):
    """On a circle the chord between the points at equal arc length either side is the
    tangent at the middle; where a straight road turns into a bend, a body whose chord
    reaches into the bend has already started to turn (a front axle on the path turns
    before the centre does), and the step heading has not."""
    from envs.planners import _travel_dirs

    def dirs(fut, pos0, h0, c):
        if impl == "reference":
            return _travel_dirs(fut, pos0, h0, 0.0, 0.0, False, c)[0, 0]
        z = np.zeros(1)
        return _chord_compiled(fut, pos0, h0, z, z, False, np.array([float(c)]))[0, 0]

    rho, n = 10.0, 25
    ang = np.linspace(0.0, 1.2, n + 1)
    pts = rho * np.stack([np.sin(ang), 1.0 - np.cos(ang)], -1)
    fut, pos0, h0 = pts[None, None, 1:], pts[:1], np.array([[1.0, 0.0]])
    chord = dirs(fut, pos0, h0, 1.0)  # 1 m either side: inside the path from step 2 on
    want = np.stack([np.cos(ang[1:]), np.sin(ang[1:])], -1)
    inside = rho * ang[1:] >= 1.0
    inside &= rho * (ang[-1] - ang[1:]) >= 1.0
    assert inside.sum() > 15
    np.testing.assert_allclose(chord[inside], want[inside], atol=1e-9)

    # straight along +x for 10 m, then a left bend of 10 m radius
    s = np.arange(1, 31) * 0.6
    x = np.where(s <= 10.0, s, 10.0 + rho * np.sin((s - 10.0) / rho))
    y = np.where(s <= 10.0, 0.0, rho * (1.0 - np.cos((s - 10.0) / rho)))
    fut = np.stack([x, y], -1)[None, None]
    pos0 = np.zeros((1, 2))
    before_bend = (s > 9.0) & (s < 10.0)  # still on the straight
    yaw_chord = np.arctan2(*dirs(fut, pos0, h0, 2.0)[:, ::-1].T)
    yaw_step = np.arctan2(*dirs(fut, pos0, h0, 0.0)[:, ::-1].T)
    assert (yaw_chord[before_bend] > 0.01).all()
    np.testing.assert_allclose(yaw_step[before_bend], 0.0, atol=1e-12)


def test_agent_heading_must_be_known():
    from envs.planners import PredictionPlannerParams

    with pytest.raises(ValueError, match="agent_heading"):
        PredictionPlannerParams(agent_heading="rear")
    with pytest.raises(ValueError, match="agent_chord_frac"):
        PredictionPlannerParams(agent_heading="chord", agent_chord_frac=0.0)
