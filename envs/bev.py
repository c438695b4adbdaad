"""BEV inputs from live env frames: the ``bev`` observation and DROGON's scene samples.

The env has no recorded episode, only its last frames (:class:`envs.traffic.History`),
so this module draws the paper's inputs on the fly, with the same functions and
conventions as the dataset (:mod:`sim.lidar`, :mod:`sim.bev`, :mod:`sim.analytic`,
:mod:`sim.drivable`). Two frame sources (:data:`FRAME_SOURCES`):

* ``"lidar"`` (the default, what DROGON is trained on): simulated HDL-64E scans
  (:func:`sim.lidar.scan`) projected with :func:`sim.bev.bev_window`, as
  :class:`sim.samples.LidarRenderer`. A scan is kept in the sensor frame and keyed by
  its content (sensor pose and agent boxes), so when the local frame moves at the next
  replan only the frames not seen before are scanned; the others are only projected
  again. The noise of a scan is seeded by that content too (same frame, same scan).
  The static map ``M`` is registered from agent-free scans along the ego's route (the
  dataset registers its ego's scans over the whole episode, with the returns off
  agents removed), one scan every :data:`ROUTE_MAP_SPACING_M`.
* ``"analytic"``: :class:`sim.analytic.AnalyticRasterizer`, no rays, no noise; ``M`` is
  the intensity of one agent-free frame from the ego's current pose.

``docs/bev_gap.md`` measures both against the dataset's frames with the shipped
checkpoint (``bench/bev_gap.py``).

A :class:`sim.sample.SceneSample` for a predictor covers the last ``tau`` frames in
the ego's local frame at ``t0 - tau + 1`` (the paper's preprocessing); ``D`` is the
non-drivable mask of the scene's road patches.
"""

from __future__ import annotations

import hashlib
from collections import OrderedDict

import numpy as np

from scenarios.scene import StaticScene
from sim.conventions import AgentClass, BevGrid, invert_se2, se2
from sim.sample import SceneSample

EGO_HEIGHT_M = 1.5
"""Height of the ego's box (the env knows only its length and width)."""
FRAME_SOURCES = ("lidar", "analytic")
"""Known BEV frame sources."""
DEFAULT_FRAME_SOURCE = "lidar"
"""The frame source DROGON's closed loop uses unless told otherwise."""
BEV_CHANNELS = 3
"""Channels of a BEV frame: max height, max intensity, density."""
SCAN_CACHE_FRAMES = 32
"""Scans kept for the next replans (a replan needs the last ``tau`` frames)."""
ROUTE_MAP_SPACING_M = 4.0
"""Distance between the agent-free scans registered into the LiDAR static map."""
ROUTE_MAPS_KEPT = 2
"""Registered route maps kept (one per ego route; a new episode makes a new one)."""


def check_frame_source(name: str) -> str:
    """``name`` if it is a known frame source.

    Raises:
        ValueError: an unknown name (the message lists :data:`FRAME_SOURCES`).
    """
    if name not in FRAME_SOURCES:
        raise ValueError(f"unknown BEV frame source {name!r}; known: {list(FRAME_SOURCES)}")
    return name


def agent_boxes(
    xy: np.ndarray,
    yaw: np.ndarray,
    length: np.ndarray,
    width: np.ndarray,
    height: np.ndarray,
    cls: np.ndarray,
    z: np.ndarray | None = None,
):
    """:class:`sim.lidar.AgentBoxes` of ``K`` agents (``(K, 2)`` centres, ``(K,)`` rest;
    ``z`` the box bottoms, 0 when None)."""
    from sim.lidar import AgentBoxes

    n = len(yaw)
    xyz = np.zeros((n, 3))
    xyz[:, :2] = xy
    if z is not None:
        xyz[:, 2] = z
    return AgentBoxes(
        xyz,
        np.asarray(yaw, np.float64),
        np.stack([length, width, height], 1).reshape(n, 3),
        np.asarray(cls, np.int64),
    )


def _digest(*arrays: np.ndarray) -> bytes:
    h = hashlib.blake2b(digest_size=16)
    for a in arrays:
        h.update(np.ascontiguousarray(a, np.float64).tobytes())
        h.update(b"|")
    return h.digest()


class BevRenderer:
    """Draws BEV frames of live frames for one static scene.

    Args:
        scene: the static scene (``static_scene.json`` of the scenario, or one built
            from another simulator's road).
        grid: the BEV raster.
        kind: a frame source of :data:`FRAME_SOURCES`.
        seed: seed of the LiDAR noise (``lidar`` only).

    Attributes:
        scans_cast: LiDAR scans cast so far (frames, plus route-map scans).
        frames_drawn: BEV frames drawn so far (projected or rasterized).
    """

    def __init__(
        self,
        scene: StaticScene,
        grid: BevGrid,
        kind: str = DEFAULT_FRAME_SOURCE,
        seed: int = 0,
    ) -> None:
        from sim.drivable import road_polygons
        from sim.lidar import LidarConfig, LidarScene

        self.kind = check_frame_source(kind)
        self.scene = scene
        self.grid = grid
        self.seed = int(seed)
        self.config = LidarConfig()
        self.lidar_scene = LidarScene.build(scene, self.config)
        self.road = road_polygons(scene)
        self._rast = None
        self._rast_key: bytes | None = None
        self._scans: OrderedDict[bytes, tuple[np.ndarray, np.ndarray]] = OrderedDict()
        self._maps: OrderedDict[bytes, object] = OrderedDict()
        self.scans_cast = 0
        self.frames_drawn = 0

    @staticmethod
    def for_scenario(
        files, size_px: int = 160, res_m: float = 0.5, kind: str = "analytic"
    ) -> BevRenderer:
        """The renderer of a scenario folder (default ``analytic``: the per-step ``bev``
        observation)."""
        return BevRenderer(StaticScene.load(files.static_scene), BevGrid(size_px, res_m), kind)

    def _sensor(self, x: float, y: float, yaw: float, z: float = 0.0) -> np.ndarray:
        from sim.lidar import sensor_pose

        return sensor_pose(np.array([x, y, z]), yaw, self.config)

    def _rasterizer(self, local_from_world: np.ndarray):
        """The analytic rasterizer of one local frame, kept while that frame is asked for
        (a scene sample draws its ``tau`` frames and its static map in one frame)."""
        from sim.analytic import AnalyticRasterizer
        from sim.bev import pose4

        key = np.asarray(local_from_world, np.float64).tobytes()
        if self._rast_key != key:
            self._rast = AnalyticRasterizer(self.lidar_scene, pose4(local_from_world), self.grid)
            self._rast_key = key
        return self._rast

    def _scan(self, boxes, world_from_sensor: np.ndarray) -> np.ndarray:
        """The sensor-frame cloud of one frame (``boxes``: the ego's box last), cast once
        per content."""
        from sim.lidar import scan

        key = _digest(
            world_from_sensor, boxes.xyz_m, boxes.yaw_rad, boxes.size_m, boxes.agent_class
        )
        hit = self._scans.get(key)
        if hit is not None:
            self._scans.move_to_end(key)
            return hit[0]
        rng = np.random.default_rng([self.seed, int.from_bytes(key[:8], "little")])
        pts = scan(self.lidar_scene, boxes, world_from_sensor, rng, exclude=len(boxes) - 1)
        self.scans_cast += 1
        self._scans[key] = (pts, world_from_sensor)
        if len(self._scans) > SCAN_CACHE_FRAMES:
            self._scans.popitem(last=False)
        return pts

    def frames(
        self, local_from_world: np.ndarray, ego_poses: np.ndarray, agent_boxes: list
    ) -> np.ndarray:
        """``(F, 3, H, W)`` float32 frames in one local frame.

        Args:
            local_from_world: ``(3, 3)`` SE(2) (or ``(4, 4)``) of the grid.
            ego_poses: ``(F, 3)`` ego (x, y, yaw) per frame (the sensor carrier), or
                ``(F, 4)`` with the ego's ground height last.
            agent_boxes: ``F`` :class:`sim.lidar.AgentBoxes` (the ego's box last in each).
        """
        from sim.bev import bev_window, pose4

        t4 = pose4(local_from_world)
        poses = [self._sensor(*p) for p in np.asarray(ego_poses, np.float64)]
        self.frames_drawn += len(poses)
        if self.kind == "analytic":
            rast = self._rasterizer(local_from_world)
            return np.stack(
                [
                    rast.frame(b, p, exclude=len(b) - 1)
                    for b, p in zip(agent_boxes, poses, strict=True)
                ]
            )
        clouds = [self._scan(b, p) for b, p in zip(agent_boxes, poses, strict=True)]
        return bev_window(clouds, np.stack(poses), self.grid, local_from_world=t4)

    def route_map(self, route_xy_m: np.ndarray):
        """The LiDAR static map of a route: a :class:`sim.bev.StaticMapAccumulator` of
        agent-free scans every :data:`ROUTE_MAP_SPACING_M` along ``route_xy_m``
        (``(P, 2)`` world frame; the headings follow the route), registered once."""
        from sim.bev import StaticMapAccumulator
        from sim.lidar import scan

        xy = np.asarray(route_xy_m, np.float64).reshape(-1, 2)
        key = _digest(xy)
        acc = self._maps.get(key)
        if acc is not None:
            self._maps.move_to_end(key)
            return acc
        acc = StaticMapAccumulator(self.scene.bounds_xy_m, self.grid)
        for k, (x, y, yaw) in enumerate(_poses_along(xy, ROUTE_MAP_SPACING_M)):
            pose = self._sensor(x, y, yaw)
            rng = np.random.default_rng([self.seed, int.from_bytes(key[:8], "little"), k])
            pts = scan(self.lidar_scene, None, pose, rng)
            self.scans_cast += 1
            acc.add(_to_world(pts, pose))
        self._maps[key] = acc
        if len(self._maps) > ROUTE_MAPS_KEPT:
            self._maps.popitem(last=False)
        return acc

    def static_map(
        self,
        local_from_world: np.ndarray,
        ego_pose: tuple[float, float, float],
        route_xy_m: np.ndarray | None = None,
    ) -> np.ndarray:
        """``(1, H, W)`` float32 static map ``M`` in the local frame.

        ``lidar``: the route map of ``route_xy_m`` (``(P, 2)``; None: the ego's position
        alone) cropped to the grid. ``analytic``: the intensity of an agent-free frame
        from ``ego_pose`` (x, y, yaw).
        """
        from sim.lidar import AgentBoxes

        if self.kind == "lidar":
            route = np.asarray(ego_pose[:2] if route_xy_m is None else route_xy_m)
            return self.route_map(route).crop(local_from_world).astype(np.float32)
        f = self.frames(
            local_from_world, np.array([ego_pose]), [self._with_ego(AgentBoxes.empty(), ego_pose)]
        )
        return f[:, 1]

    def nondrivable(self, local_from_world: np.ndarray) -> np.ndarray:
        """``(1, H, W)`` non-drivable mask in the local frame."""
        from sim.drivable import nondrivable_mask

        return nondrivable_mask(self.road, local_from_world, self.grid)

    @staticmethod
    def _with_ego(boxes, ego_pose, size=(4.5, 1.8)):
        from sim.lidar import AgentBoxes

        x, y, yaw = ego_pose[:3]
        return AgentBoxes(
            np.concatenate([boxes.xyz_m, [[x, y, 0.0]]]),
            np.concatenate([boxes.yaw_rad, [yaw]]),
            np.concatenate([boxes.size_m, [[size[0], size[1], EGO_HEIGHT_M]]]),
            np.concatenate([boxes.agent_class, [int(AgentClass.CAR)]]),
        )

    # ------------------------------------------------------------------ env inputs
    def render(self, ego, agents) -> np.ndarray:
        """The current frame in the ego frame (the ``bev`` observation): ``(3, H, W)``."""
        t = invert_se2(se2(float(ego.xy_m[0]), float(ego.xy_m[1]), ego.yaw_rad))
        b = agent_boxes(
            agents.xy_m,
            agents.yaw_rad,
            agents.length_m,
            agents.width_m,
            agents.height_m,
            agents.agent_class,
        )
        pose = (float(ego.xy_m[0]), float(ego.xy_m[1]), ego.yaw_rad)
        return self.frames(
            t, np.array([pose]), [self._with_ego(b, pose, (ego.length_m, ego.width_m))]
        )[0]

    def window(
        self,
        ego_poses: np.ndarray,
        boxes: list,
        route_xy_m: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """A sample's BEV inputs from its ``tau`` frames, in the ego's frame at the first.

        Args:
            ego_poses: ``(tau, 3)`` ego (x, y, yaw), world frame, oldest first.
            boxes: ``tau`` :class:`sim.lidar.AgentBoxes` of the other agents plus the
                ego's box last.
            route_xy_m: the ego's route for the LiDAR static map (see :meth:`static_map`).

        Returns:
            ``bev (tau, 3, H, W)``, ``static_map (1, H, W)``, ``nondrivable (1, H, W)``
            float32 and ``world_from_local (3, 3)``.
        """
        x0, y0, yaw0 = np.asarray(ego_poses, np.float64)[0, :3]
        world_from_local = se2(x0, y0, yaw0)
        local_from_world = invert_se2(world_from_local)
        bev = self.frames(local_from_world, ego_poses, boxes).astype(np.float32)
        m = self.static_map(local_from_world, tuple(ego_poses[-1, :3]), route_xy_m)
        d = self.nondrivable(local_from_world).astype(np.float32)
        return bev, m.astype(np.float32), d, world_from_local

    def scene_sample(self, env, agent_ids: tuple[str, ...], tau: int) -> SceneSample:
        """A history-only :class:`SceneSample` of ``agent_ids`` over the last ``tau`` frames."""
        hist = env.history
        ego_track, ego_valid = hist.ego_track(tau)
        if not ego_valid.any():
            raise ValueError("no ego pose in the history yet")
        first = int(np.argmax(ego_valid))
        ego_track[:first] = ego_track[first]  # before the ego existed: its first pose
        frames = list(hist.frames)[-tau:]
        frames = [frames[0]] * (tau - len(frames)) + frames
        ego = getattr(env, "ego", None)
        cfg = getattr(env, "config", None)
        ego_size = (
            float(getattr(cfg, "ego_length_m", 4.5)),
            float(getattr(cfg, "ego_width_m", 1.8)),
        )
        boxes = [
            self._with_ego(
                agent_boxes(f.xy_m, f.yaw_rad, f.length_m, f.width_m, f.height_m, f.agent_class),
                tuple(ego_track[j, :3]),
                ego_size,
            )
            for j, f in enumerate(frames)
        ]
        route = getattr(getattr(ego, "ref_path", None), "xy_m", None)
        bev, m, d, world_from_local = self.window(ego_track[:, :3], boxes, route)
        local_from_world = invert_se2(world_from_local)
        xy, _, valid = hist.tracks(list(agent_ids), tau)
        past = (xy @ local_from_world[:2, :2].T + local_from_world[:2, 2]).astype(np.float32)
        past[~valid] = 0.0
        n = len(agent_ids)
        cls = {v: c for f in frames for v, c in zip(f.ids, f.agent_class, strict=True)}
        return SceneSample(
            bev=bev,
            static_map=m,
            nondrivable=d,
            past_xy_m=past,
            past_valid=valid,
            future_xy_m=np.zeros((n, 0, 2), np.float32),
            future_valid=np.zeros((n, 0), bool),
            zone=np.zeros(n, np.int64),
            dest_zone=np.full(n, -1, np.int64),
            agent_class=np.array([cls.get(v, int(AgentClass.CAR)) for v in agent_ids], np.int64),
            world_from_local=world_from_local,
            meta={"agent_ids": list(agent_ids), "t0_s": float(env.sim.time_s)},
        )

    def track_window(self, tracks, ego: int, start: int, tau: int):
        """:meth:`window` of a recorded episode's window, as the closed loop would draw it.

        The frames hold what the env's history would (every agent valid in the frame,
        the ego's box last, the whole episode's ego track as its route), so the closed-loop
        path can be compared with a dataset's frames on the same windows.

        Args:
            tracks: the episode (:class:`sim.tracks.Tracks`).
            ego: the ego's row; it must be valid over the window.
            start: the window's first frame (``t0 - tau + 1``).
            tau: frames in the window.
        """
        if not tracks.valid[ego, start : start + tau].all():
            raise ValueError(f"ego row {ego} is not valid over frames {start}..{start + tau - 1}")
        poses, boxes = [], []
        for f in range(start, start + tau):
            v = tracks.valid[:, f].copy()
            v[ego] = False
            x, y = tracks.xyz_m[ego, f, :2].astype(np.float64)
            yaw = float(tracks.yaw_rad[ego, f])
            poses.append((x, y, yaw))
            b = agent_boxes(
                tracks.xyz_m[v, f, :2].astype(np.float64),
                tracks.yaw_rad[v, f],
                tracks.size_m[v, 0],
                tracks.size_m[v, 1],
                tracks.size_m[v, 2],
                tracks.agent_class[v],
                z=tracks.xyz_m[v, f, 2],
            )
            boxes.append(
                self._with_ego(b, (x, y, yaw), tuple(tracks.size_m[ego, :2].astype(np.float64)))
            )
        route = tracks.xyz_m[ego, tracks.valid[ego], :2].astype(np.float64)
        return self.window(np.array(poses), boxes, route)


def _to_world(points: np.ndarray, world_from_sensor: np.ndarray) -> np.ndarray:
    """``(N, 4)`` sensor-frame points of a levelled sensor -> world frame (elementwise,
    so no BLAS threads are started for a ``(N, 4) @ (4, 4)``)."""
    t = np.asarray(world_from_sensor, np.float64)
    c, s = np.float32(t[0, 0]), np.float32(t[1, 0])
    x, y = points[:, 0], points[:, 1]
    out = np.empty((len(points), 4), np.float32)
    out[:, 0] = c * x - s * y + np.float32(t[0, 3])
    out[:, 1] = s * x + c * y + np.float32(t[1, 3])
    out[:, 2] = points[:, 2] + np.float32(t[2, 3])
    out[:, 3] = points[:, 3]
    return out


def _poses_along(xy: np.ndarray, spacing_m: float) -> list[tuple[float, float, float]]:
    """(x, y, heading) every ``spacing_m`` along a polyline (its first point included;
    one point gives one pose heading +x)."""
    if len(xy) == 1:
        return [(float(xy[0, 0]), float(xy[0, 1]), 0.0)]
    seg = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    keep = np.concatenate([[True], seg > 1e-6])
    xy = xy[keep]
    if len(xy) == 1:
        return [(float(xy[0, 0]), float(xy[0, 1]), 0.0)]
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))])
    out = []
    for q in np.arange(0.0, s[-1] + 1e-9, spacing_m):
        i = min(int(np.searchsorted(s, q, side="right")) - 1, len(xy) - 2)
        t = (q - s[i]) / (s[i + 1] - s[i])
        p = xy[i] + t * (xy[i + 1] - xy[i])
        d = xy[i + 1] - xy[i]
        out.append((float(p[0]), float(p[1]), float(np.arctan2(d[1], d[0]))))
    return out
