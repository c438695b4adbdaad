"""Procedural scenes for the DROGON tests: vehicles on a rendered cross-shaped road.

``make_scene(seed)`` builds a :class:`sim.sample.SceneSample` without the
simulator: a four-way intersection (one lane per direction, right-hand
traffic) ahead of the ego, which approaches from the west along +x. Vehicles
enter on any arm and go straight, left or right along lane centrelines with
Bezier turns; the BEV frames are drawn from their boxes, the map from the
road and lane lines, D from the road outline. Zones: 0 = the junction box,
1 = west (the ego's approach arm), then clockwise 2 = north, 3 = east, 4 = south.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from sim.sample import SceneSample

ARM_DIRS = np.array([[-1.0, 0.0], [0.0, 1.0], [1.0, 0.0], [0.0, -1.0]])  # W, N, E, S
LANE_OFFSET_M = 1.75
ROAD_HALF_M = 3.5
ARM_LEN_M = 70.0


def _right(h: np.ndarray) -> np.ndarray:
    return np.array([h[1], -h[0]])


def _path(centre: np.ndarray, a: int, b: int) -> np.ndarray:
    """Dense polyline from far out on arm ``a`` (inbound) to far out on arm ``b``."""
    da, db = ARM_DIRS[a], ARM_DIRS[b]
    ina = centre + _right(-da) * LANE_OFFSET_M  # inbound lane passes through here
    outb = centre + _right(db) * LANE_OFFSET_M
    s_in = np.linspace(ARM_LEN_M, ROAD_HALF_M, 120)
    entry = ina[None] + da[None] * s_in[:, None]
    s_out = np.linspace(ROAD_HALF_M, ARM_LEN_M, 120)
    exit_ = outb[None] + db[None] * s_out[:, None]
    p0, p2 = entry[-1], exit_[0]
    if (a + 2) % 4 == b:
        mid = np.linspace(p0, p2, 20)
    else:
        # control point: where the inbound and outbound lane lines cross
        ctrl = np.array([outb[0], ina[1]]) if abs(da[0]) > 0 else np.array([ina[0], outb[1]])
        t = np.linspace(0, 1, 30)[:, None]
        mid = (1 - t) ** 2 * p0 + 2 * (1 - t) * t * ctrl + t**2 * p2
    return np.concatenate([entry, mid[1:-1], exit_])


def _along(path: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    s = np.clip(s, 0.0, cum[-1] - 1e-6)
    x = np.interp(s, cum, path[:, 0])
    y = np.interp(s, cum, path[:, 1])
    xa = np.interp(s + 0.5, cum, path[:, 0])
    ya = np.interp(s + 0.5, cum, path[:, 1])
    return np.stack([x, y], -1), np.arctan2(ya - y, xa - x)


def _zone(p: np.ndarray, centre: np.ndarray) -> int:
    d = p - centre
    if np.abs(d).max() < ROAD_HALF_M:
        return 0
    if abs(d[0]) >= abs(d[1]):
        return 1 if d[0] < 0 else 3
    return 2 if d[1] > 0 else 4


def _to_px(xy: np.ndarray, size_px: int, res_m: float) -> np.ndarray:
    half = 0.5 * size_px * res_m
    return np.stack([(xy[..., 0] + half) / res_m, (half - xy[..., 1]) / res_m], -1)


def _box(xy: np.ndarray, yaw: float, length: float, width: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    local = np.array([[0.5, 0.5], [0.5, -0.5], [-0.5, -0.5], [-0.5, 0.5]]) * [length, width]
    return xy + local @ np.array([[c, s], [-s, c]])


def make_scene(
    seed: int,
    tau: int = 10,
    delta: int = 40,
    size_px: int = 160,
    res_m: float = 0.5,
    n_agents: tuple[int, int] = (3, 6),
    n_scenarios: int = 8,
    partial_past: bool = True,
) -> SceneSample:
    """A procedural intersection scene (deterministic in ``seed``)."""
    rng = np.random.default_rng(seed)
    scen = seed % n_scenarios
    centre = np.array([12.0 + 1.5 * (scen % 10), LANE_OFFSET_M])  # 12 .. 25.5 m ahead
    frames = tau + delta
    t = np.arange(frames) * 0.1
    n = int(rng.integers(n_agents[0], n_agents[1] + 1))
    xy = np.zeros((n, frames, 2))
    yaw = np.zeros((n, frames))
    for k in range(n):
        a = 0 if k == 0 else int(rng.integers(0, 4))
        b = (a + int(rng.choice([1, 2, 3]))) % 4
        path = _path(centre, a, b)
        # turning vehicles approach slower (a cue to their intention, as in real traffic)
        v = rng.uniform(8.0, 12.0) if (a + 2) % 4 == b else rng.uniform(4.5, 7.5)
        acc = rng.uniform(-0.8, 0.8)
        s0 = ARM_LEN_M - centre[0] if k == 0 else rng.uniform(ARM_LEN_M - 45.0, ARM_LEN_M + 5.0)
        s = s0 + np.maximum(v * t + 0.5 * acc * t**2, 0.0)
        xy[k], yaw[k] = _along(path, s)
    past_valid = np.ones((n, tau), bool)
    if partial_past:
        for k in range(1, n):
            if rng.random() < 0.2:
                past_valid[k, : int(rng.integers(1, tau - 1))] = False
    # static layers
    road = np.zeros((size_px, size_px), np.uint8)
    lines = np.zeros_like(road)
    for arm in ARM_DIRS:
        side = _right(arm)
        far = centre + arm * ARM_LEN_M
        poly = np.array(
            [
                centre + side * ROAD_HALF_M,
                far + side * ROAD_HALF_M,
                far - side * ROAD_HALF_M,
                centre - side * ROAD_HALF_M,
            ]
        )
        cv2.fillPoly(road, [np.round(_to_px(poly, size_px, res_m)).astype(np.int32)], 1)
        seg = np.round(_to_px(np.array([centre + arm * ROAD_HALF_M, far]), size_px, res_m))
        cv2.line(lines, tuple(int(v) for v in seg[0]), tuple(int(v) for v in seg[1]), 1, 1)
    box = np.array(
        [
            centre + [-ROAD_HALF_M, -ROAD_HALF_M],
            centre + [ROAD_HALF_M, -ROAD_HALF_M],
            centre + [ROAD_HALF_M, ROAD_HALF_M],
            centre + [-ROAD_HALF_M, ROAD_HALF_M],
        ]
    )
    cv2.fillPoly(road, [np.round(_to_px(box, size_px, res_m)).astype(np.int32)], 1)
    road_f = road.astype(np.float32)
    static_map = (0.1 + 0.2 * road_f + 0.6 * lines).clip(0, 1)[None].astype(np.float32)
    nondrivable = (1.0 - road_f)[None].astype(np.float32)
    ground_h = 0.05 + 0.15 * (1.0 - road_f)  # curbs/sidewalks slightly higher
    bev = np.zeros((tau, 3, size_px, size_px), np.float32)
    for f in range(tau):
        occ = np.zeros((size_px, size_px), np.uint8)
        for k in range(n):
            if not past_valid[k, f]:
                continue
            poly = _to_px(_box(xy[k, f], yaw[k, f], 4.5, 1.9), size_px, res_m)
            cv2.fillPoly(occ, [np.round(poly).astype(np.int32)], 1)
        o = occ.astype(np.float32)
        bev[f, 0] = ground_h * (1 - o) + 0.4 * o
        bev[f, 1] = (0.2 + 0.2 * road_f + 0.4 * lines) * (1 - o) + 0.7 * o
        bev[f, 2] = 0.35 * (1 - o) + 0.8 * o
    zone = np.array([_zone(xy[k, -1], centre) for k in range(n)], np.int64)
    past = (xy[:, :tau] * past_valid[..., None]).astype(np.float32)
    return SceneSample(
        bev=bev,
        static_map=static_map,
        nondrivable=nondrivable,
        past_xy_m=past,
        past_valid=past_valid,
        future_xy_m=xy[:, tau:].astype(np.float32),
        future_valid=np.ones((n, delta), bool),
        zone=zone,
        dest_zone=zone.copy(),
        agent_class=np.zeros(n, np.int64),
        world_from_local=np.eye(3),
        meta={"scenario": f"cross-{scen}", "episode": seed, "t0": tau - 1},
    )


@pytest.fixture(scope="session")
def scene_factory():
    """The :func:`make_scene` function."""
    return make_scene


@pytest.fixture(scope="session")
def scenes():
    """Eight deterministic scenes."""
    return [make_scene(s) for s in range(8)]


def tiny_scene(seed: int, **kw) -> SceneSample:
    return make_scene(seed, size_px=80, res_m=1.0, **kw)


@pytest.fixture(scope="session")
def tiny(tiny_config):
    """``(config factory, scene factory)`` for the tiny layout."""
    return tiny_config, tiny_scene
