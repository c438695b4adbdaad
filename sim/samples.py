"""Render sample windows into :class:`sim.sample.SceneSample` (BEV frames, M, D, tracks).

The reference renderer ray-casts a simulated HDL-64E on the ego's roof for every
past frame of a window and projects the clouds with :func:`sim.bev.bev_window`,
the same function that reads real HID/H3D point clouds. Scans are seeded by
``(episode seed, ego row, frame)``, so a frame's scan is the same whichever
window or order asks for it, and cached for overlapping windows.

The static map ``M`` of an ego is registered from that ego's own scans with the
returns off dynamic agents removed (the paper's "point clouds with dynamic agents
removed, registered in the world frame"), over the whole episode, every
``STATIC_MAP_EVERY`` frames; each sample crops it into its local frame.

Dataset generation renders all windows of an ego at once
(:meth:`LidarRenderer.render_ego`): one pass over the ego's frames casts each
scan once, registers it into the static map if it is a map frame and projects it
into every window it belongs to, so a scan serves both the map and the BEV. The
result is the same as rendering window by window (scans are seeded per frame and
the map is a maximum, whatever the order).
"""

from __future__ import annotations

from collections import OrderedDict

import numpy as np

from scenarios.files import ScenarioFiles
from scenarios.scene import StaticScene
from scenarios.zones import Zones
from sim.bev import StaticMapAccumulator, bev_window, pose4, project_points, transform_cloud
from sim.conventions import invert_se2
from sim.lidar import AgentBoxes, LidarConfig, LidarScene, scan_labeled, sensor_pose
from sim.sample import SceneSample
from sim.tracks import Tracks
from sim.windows import Window, WindowConfig, window_arrays

STATIC_MAP_EVERY = 5
"""Frames between scans registered into an ego's static map (10 Hz -> 2 Hz)."""
SCAN_CACHE = 64
"""Scans kept for overlapping windows."""


class LidarRenderer:
    """BEV frames, static map and drivable mask of one episode from simulated LiDAR."""

    def __init__(
        self, files: ScenarioFiles, tracks: Tracks, lidar: dict, seed: int, windows: WindowConfig
    ) -> None:
        from sim.drivable import road_polygons

        self.scene = StaticScene.load(files.static_scene)
        self.config = LidarConfig.from_dict(lidar)
        self.lidar_scene = LidarScene.build(self.scene, self.config)
        self.road = road_polygons(self.scene)
        self.tracks = tracks
        self.seed = int(seed)
        self.grid = windows.grid
        self._cache: OrderedDict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = OrderedDict()
        self._maps: dict[int, StaticMapAccumulator] = {}

    def scan(self, ego: int, frame: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The scan of ``ego``'s sensor at ``frame``: ``points (N, 4)`` in the sensor
        frame, ``world_from_sensor (4, 4)``, ``static (N,)`` bool (returns off static
        surfaces). Deterministic: seeded by (episode seed, ego row, frame)."""
        return self._scan(ego, frame)

    def _scan(self, ego: int, frame: int):
        key = (ego, frame)
        if key in self._cache:
            self._cache.move_to_end(key)
            return self._cache[key]
        out = self._cast(ego, frame)
        self._cache[key] = out
        if len(self._cache) > SCAN_CACHE:
            self._cache.popitem(last=False)
        return out

    def _cast(self, ego: int, frame: int):
        tr = self.tracks
        boxes = AgentBoxes.from_tracks(tr, frame)
        rows = np.flatnonzero(tr.valid[:, frame])
        exclude = int(np.searchsorted(rows, ego))
        pose = sensor_pose(
            tr.xyz_m[ego, frame].astype(np.float64), float(tr.yaw_rad[ego, frame]), self.config
        )
        rng = np.random.default_rng([self.seed, ego, frame])
        s = scan_labeled(self.lidar_scene, boxes, pose, rng, exclude=exclude)
        return s.points, pose, s.static_mask

    def _map_frames(self, ego: int) -> np.ndarray:
        return np.flatnonzero(self.tracks.valid[ego])[::STATIC_MAP_EVERY]

    def static_map_of(self, ego: int) -> StaticMapAccumulator:
        acc = self._maps.get(ego)
        if acc is None:
            acc = StaticMapAccumulator(self.scene.bounds_xy_m, self.grid)
            for f in self._map_frames(ego):
                pts, pose, static = self._scan(ego, int(f))
                acc.add(transform_cloud(np.ascontiguousarray(pts[static]), pose))
            self._maps[ego] = acc
        return acc

    def render(self, w: Window, cfg: WindowConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``bev (tau, 3, H, W)``, ``static_map (1, H, W)``, ``nondrivable (1, H, W)``."""
        from sim.drivable import nondrivable_mask

        local_from_world = self._local_from_world(w)
        clouds, poses = [], []
        for f in range(w.start, w.start + cfg.tau):
            pts, pose, _ = self._scan(w.ego, f)
            clouds.append(pts)
            poses.append(pose)
        bev = bev_window(clouds, np.stack(poses), self.grid, local_from_world=local_from_world)
        m = self.static_map_of(w.ego).crop(local_from_world)
        d = nondrivable_mask(self.road, invert_se2(w.world_from_local), self.grid)
        return bev, m, d

    def _local_from_world(self, w: Window) -> np.ndarray:
        z = float(self.tracks.xyz_m[w.ego, w.start, 2])
        return np.linalg.inv(pose4(w.world_from_local, z))

    def render_ego(
        self, ego: int, windows: list[Window], cfg: WindowConfig
    ) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """:meth:`render` of every window of ``ego`` (in order), each scan cast once.

        One pass over the frames the windows and the static map need, in frame
        order: a scan is registered into the map if it is a map frame, and
        projected into each window whose past it is. Scans bypass the cache.
        """
        from sim.drivable import nondrivable_mask

        if not windows:
            return []
        n = self.grid.size_px
        lfw = [self._local_from_world(w) for w in windows]
        bevs = [np.empty((cfg.tau, 3, n, n), np.float32) for _ in windows]
        uses: dict[int, list[tuple[int, int]]] = {}
        for i, w in enumerate(windows):
            if w.ego != ego:
                raise ValueError(f"window of ego {w.ego} passed to render_ego({ego})")
            for k in range(cfg.tau):
                uses.setdefault(w.start + k, []).append((i, k))
        build_map = ego not in self._maps
        map_frames = set(self._map_frames(ego).tolist()) if build_map else set()
        acc = StaticMapAccumulator(self.scene.bounds_xy_m, self.grid) if build_map else None
        for f in sorted(uses.keys() | map_frames):
            pts, pose, static = self._cast(ego, f)
            if f in map_frames:
                acc.add(transform_cloud(np.ascontiguousarray(pts[static]), pose))
            for i, k in uses.get(f, ()):
                bevs[i][k] = project_points(pts, self.grid, local_from_points=lfw[i] @ pose)
        if build_map:
            self._maps[ego] = acc
        acc = self._maps[ego]
        return [
            (
                bev,
                acc.crop(t),
                nondrivable_mask(self.road, invert_se2(w.world_from_local), self.grid),
            )
            for bev, t, w in zip(bevs, lfw, windows, strict=True)
        ]


def make_renderer(kind: str, files: ScenarioFiles, tracks: Tracks, config, seed: int):
    """The renderer named by ``GenerateConfig.rasterizer``."""
    if kind == "lidar":
        return LidarRenderer(files, tracks, config.lidar, seed, config.windows)
    if kind == "analytic":
        from sim.analytic import AnalyticRenderer

        return AnalyticRenderer(files, tracks, config.windows)
    raise ValueError(f"unknown rasterizer {kind!r}; known: ['lidar', 'analytic']")


def render_sample(
    tracks: Tracks,
    w: Window,
    zones: Zones,
    cfg: WindowConfig,
    renderer,
    scenario: str,
    images: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
) -> SceneSample:
    """One window -> a complete :class:`SceneSample` (``images``: its ``bev, M, D`` if
    already rendered)."""
    arrays = window_arrays(tracks, w, zones, cfg)
    bev, m, d = renderer.render(w, cfg) if images is None else images
    return SceneSample(
        bev=bev,
        static_map=m,
        nondrivable=d,
        world_from_local=w.world_from_local,
        meta={
            "scenario": scenario,
            "ego": tracks.agent_ids[w.ego],
            "start": w.start,
            "t0_s": float(tracks.t_s[w.start + cfg.tau - 1]),
            "agent_ids": [tracks.agent_ids[i] for i in w.agents],
        },
        **arrays,
    )


def render_ego_samples(
    tracks: Tracks,
    ego: int,
    windows: list[Window],
    zones: Zones,
    cfg: WindowConfig,
    renderer,
    scenario: str,
) -> list[SceneSample]:
    """Every window of one ego -> samples, through the renderer's ``render_ego`` when it
    has one (each scan cast once), else window by window."""
    if hasattr(renderer, "render_ego"):
        images = renderer.render_ego(ego, windows, cfg)
    else:
        images = [renderer.render(w, cfg) for w in windows]
    return [
        render_sample(tracks, w, zones, cfg, renderer, scenario, im)
        for w, im in zip(windows, images, strict=True)
    ]
