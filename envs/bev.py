"""BEV inputs from live env frames: the ``bev`` observation and DROGON's scene samples.

The env has no recorded episode, only its last frames (:class:`envs.traffic.History`),
so this module draws the paper's inputs on the fly, with the same functions and
conventions as the dataset (:mod:`sim.analytic`, :mod:`sim.lidar`, :mod:`sim.bev`,
:mod:`sim.drivable`):

* ``kind="analytic"`` (default): :class:`sim.analytic.AnalyticRasterizer`, no rays;
* ``kind="lidar"``: simulated HDL-64E scans (:func:`sim.lidar.scan`) projected with
  :func:`sim.bev.bev_window` (the reference; much slower).

A :class:`sim.sample.SceneSample` for a predictor covers the last ``tau`` frames in
the ego's local frame at ``t0 - tau + 1`` (the paper's preprocessing); its static
map ``M`` is the intensity channel of an agent-free frame seen from the ego's
current pose; ``D`` is the non-drivable mask of the scene's road patches.
"""

from __future__ import annotations

import numpy as np

from scenarios.scene import StaticScene
from sim.conventions import AgentClass, BevGrid, invert_se2, se2
from sim.sample import SceneSample

EGO_HEIGHT_M = 1.5
KINDS = ("analytic", "lidar")


def _boxes(
    xy: np.ndarray,
    yaw: np.ndarray,
    length: np.ndarray,
    width: np.ndarray,
    height: np.ndarray,
    cls: np.ndarray,
):
    from sim.lidar import AgentBoxes

    n = len(yaw)
    xyz = np.zeros((n, 3))
    xyz[:, :2] = xy
    return AgentBoxes(
        xyz,
        np.asarray(yaw, np.float64),
        np.stack([length, width, height], 1).reshape(n, 3),
        np.asarray(cls, np.int64),
    )


class BevRenderer:
    """Draws BEV frames of live frames for one static scene.

    Args:
        scene: the static scene (``static_scene.json`` of the scenario, or one built
            from another simulator's road).
        grid: the BEV raster.
        kind: ``"analytic"`` or ``"lidar"``.
        seed: seed of the LiDAR noise (``lidar`` only).
    """

    def __init__(
        self, scene: StaticScene, grid: BevGrid, kind: str = "analytic", seed: int = 0
    ) -> None:
        from sim.drivable import road_polygons
        from sim.lidar import LidarConfig, LidarScene

        if kind not in KINDS:
            raise ValueError(f"unknown BEV kind {kind!r}; known: {list(KINDS)}")
        self.scene = scene
        self.grid = grid
        self.kind = kind
        self.config = LidarConfig()
        self.lidar_scene = LidarScene.build(scene, self.config)
        self.road = road_polygons(scene)
        self.rng = np.random.default_rng(seed)
        self._rast = None
        self._rast_key: bytes | None = None

    @staticmethod
    def for_scenario(
        files, size_px: int = 160, res_m: float = 0.5, kind: str = "analytic"
    ) -> BevRenderer:
        return BevRenderer(StaticScene.load(files.static_scene), BevGrid(size_px, res_m), kind)

    def _sensor(self, x: float, y: float, yaw: float) -> np.ndarray:
        from sim.lidar import sensor_pose

        return sensor_pose(np.array([x, y, 0.0]), yaw, self.config)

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

    def frames(
        self, local_from_world: np.ndarray, ego_poses: np.ndarray, agent_boxes: list
    ) -> np.ndarray:
        """``(F, 3, H, W)`` frames in one local frame.

        Args:
            local_from_world: ``(3, 3)`` SE(2) of the grid.
            ego_poses: ``(F, 3)`` ego (x, y, yaw) per frame (the sensor carrier).
            agent_boxes: ``F`` :class:`sim.lidar.AgentBoxes` (the ego's box last in each).
        """
        from sim.bev import pose4

        t4 = pose4(local_from_world)
        poses = [self._sensor(*p) for p in ego_poses]
        if self.kind == "analytic":
            rast = self._rasterizer(local_from_world)
            return np.stack(
                [
                    rast.frame(b, p, exclude=len(b) - 1)
                    for b, p in zip(agent_boxes, poses, strict=True)
                ]
            )
        from sim.bev import bev_window
        from sim.lidar import scan

        clouds = [
            scan(self.lidar_scene, b, p, self.rng, exclude=len(b) - 1)
            for b, p in zip(agent_boxes, poses, strict=True)
        ]
        return bev_window(clouds, np.stack(poses), self.grid, local_from_world=t4)

    def static_map(
        self, local_from_world: np.ndarray, ego_pose: tuple[float, float, float]
    ) -> np.ndarray:
        """``(1, H, W)`` intensity of an agent-free frame from ``ego_pose``."""
        from sim.lidar import AgentBoxes

        f = self.frames(
            local_from_world, np.array([ego_pose]), [self._with_ego(AgentBoxes.empty(), ego_pose)]
        )
        return f[:, 1]

    def nondrivable(self, local_from_world: np.ndarray) -> np.ndarray:
        from sim.drivable import nondrivable_mask

        return nondrivable_mask(self.road, local_from_world, self.grid)

    @staticmethod
    def _with_ego(boxes, ego_pose, size=(4.5, 1.8)):
        from sim.lidar import AgentBoxes

        x, y, yaw = ego_pose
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
        b = _boxes(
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

    def scene_sample(self, env, agent_ids: tuple[str, ...], tau: int) -> SceneSample:
        """A history-only :class:`SceneSample` of ``agent_ids`` over the last ``tau`` frames."""
        hist = env.history
        ego_track, ego_valid = hist.ego_track(tau)
        if not ego_valid.any():
            raise ValueError("no ego pose in the history yet")
        first = int(np.argmax(ego_valid))
        ego_track[:first] = ego_track[first]  # before the ego existed: its first pose
        x0, y0, yaw0 = ego_track[0, :3]
        world_from_local = se2(x0, y0, yaw0)
        local_from_world = invert_se2(world_from_local)
        frames = list(hist.frames)[-tau:]
        frames = [frames[0]] * (tau - len(frames)) + frames
        boxes = [
            self._with_ego(
                _boxes(f.xy_m, f.yaw_rad, f.length_m, f.width_m, f.height_m, f.agent_class),
                tuple(ego_track[j, :3]),
            )
            for j, f in enumerate(frames)
        ]
        bev = self.frames(local_from_world, ego_track[:, :3], boxes).astype(np.float32)
        xy, _, valid = hist.tracks(list(agent_ids), tau)
        past = (xy @ local_from_world[:2, :2].T + local_from_world[:2, 2]).astype(np.float32)
        past[~valid] = 0.0
        n = len(agent_ids)
        cls = {v: c for f in frames for v, c in zip(f.ids, f.agent_class, strict=True)}
        return SceneSample(
            bev=bev,
            static_map=self.static_map(local_from_world, tuple(ego_track[-1, :3])).astype(
                np.float32
            ),
            nondrivable=self.nondrivable(local_from_world).astype(np.float32),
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
