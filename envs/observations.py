"""Observation types of the closed-loop env (a registry: name -> class).

Each type contributes keys to the env's ``Dict`` observation; the env merges the
types its config names. All positions and velocities are in the **ego frame** at
the observation time: origin at the ego's box centre, +x along its heading, +y to
its left; metres, m/s, float32.

``kinematics`` (always useful, cheap). Every entry has finite bounds (the
``Box`` limits, in the units of the table); values outside them are clipped:
speeds to ``MAX_SPEED_MPS`` (70 m/s), the ego's acceleration to
``MAX_ABS_ACCEL_MPS2`` (15 m/s^2), sizes to 25 x 5 m, route distances to
``MAX_ROUTE_DIST_M`` (1000 m), agent positions to ``obs_range_m`` and path
points to ``path_spacing_m * path_points + obs_range_m``:

======== ============ =========================================================
key      shape        contents
======== ============ =========================================================
ego      (10,)        speed m/s, acceleration m/s^2, length m, width m, lane
                      speed limit m/s, distance to the junction entry m (negative
                      once past it), distance to the junction exit m, distance to
                      the goal m, next signal state (0 none/green, 0.5 yellow,
                      1 red, or a stop sign the ego has not yet stopped at),
                      distance from the ego's front to that signal's stop line m
                      (``SIGNAL_RANGE_M`` if none)
agents   (N, 10)      nearest N agents within ``obs_range_m``, nearest first:
                      present (0/1), x m, y m, vx m/s, vy m/s, cos and sin of the
                      heading relative to the ego, length m, width m, vulnerable
                      road user (0/1); absent rows are all 0
path     (M, 2)       the route ahead: centre-line points at ``path_spacing_m``
                      steps from the ego's projection (straight extension past
                      the route's end)
======== ============ =========================================================

``bev``: ``bev`` ``(3, H, W)`` float32 in [0, 1], the sim's BEV channels (max
height, intensity, density) of the current frame in the ego frame, from
:mod:`envs.bev` (imported only when this type is used).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from gymnasium import spaces

from envs import fastgeom
from envs.config import IntersectionConfig
from envs.geometry import apply, local_from_world, rotate
from envs.road import LanePath
from envs.traffic import VULNERABLE, AgentFrame

EGO_FEATURES = (
    "speed_mps",
    "accel_mps2",
    "length_m",
    "width_m",
    "speed_limit_mps",
    "dist_to_entry_m",
    "dist_to_exit_m",
    "dist_to_goal_m",
    "signal_state",
    "signal_dist_m",
)
AGENT_FEATURES = (
    "present",
    "x_m",
    "y_m",
    "vx_mps",
    "vy_mps",
    "cos_h",
    "sin_h",
    "length_m",
    "width_m",
    "vulnerable",
)
SIGNAL_RANGE_M = 100.0
"""Signals (and stop lines) farther ahead than this are not reported (m)."""
MAX_SPEED_MPS = 70.0
"""Bound of speeds and velocity components in the observation (m/s)."""
MAX_ABS_ACCEL_MPS2 = 15.0
"""Bound of the ego's measured acceleration in the observation (m/s^2)."""
MAX_LENGTH_M = 25.0
MAX_WIDTH_M = 5.0
"""Bounds of agent sizes in the observation (m)."""
MAX_ROUTE_DIST_M = 1000.0
"""Bound of the along-route distances (entry, exit, goal) in the observation (m)."""


@dataclass(frozen=True)
class EgoView:
    """The ego at an observation time (world frame).

    Attributes:
        xy_m: ``(2,)`` centre; yaw_rad, speed_mps, accel_mps2: pose and motion.
        length_m, width_m: size.
        speed_limit_mps: its lane's limit.
        s_m: arc length of its projection on ``path``.
        entry_s_m, exit_s_m, goal_s_m: arc lengths of junction entry/exit and goal.
        signal_state: 0 none/green, 0.5 yellow, 1 red (next traffic light).
        signal_dist_m: distance to that light.
        path: the route's centre line.
    """

    xy_m: np.ndarray
    yaw_rad: float
    speed_mps: float
    accel_mps2: float
    length_m: float
    width_m: float
    speed_limit_mps: float
    s_m: float
    entry_s_m: float
    exit_s_m: float
    goal_s_m: float
    signal_state: float
    signal_dist_m: float
    path: LanePath

    @functools.cached_property
    def local_from_world(self) -> np.ndarray:
        """3x3 world -> ego frame transform (computed once per view)."""
        return local_from_world(float(self.xy_m[0]), float(self.xy_m[1]), self.yaw_rad)


class ObservationType:
    """Base class: a set of ``Dict`` entries and how to fill them."""

    name = ""

    def __init__(self, config: IntersectionConfig) -> None:
        self.config = config

    def spaces(self) -> dict[str, spaces.Space]:
        raise NotImplementedError

    def observe(
        self, ego: EgoView, agents: AgentFrame, observed: np.ndarray, env
    ) -> dict[str, np.ndarray]:
        """Fill the entries. ``observed`` are the rows of ``agents`` shown, nearest first."""
        raise NotImplementedError


class Kinematics(ObservationType):
    """Ego features, the nearest agents' kinematics and the route ahead (see module doc)."""

    name = "kinematics"

    def __init__(self, config: IntersectionConfig) -> None:
        super().__init__(config)
        c = config
        v, d = MAX_SPEED_MPS, MAX_ROUTE_DIST_M
        # (low, high) per feature, in the order of EGO_FEATURES / AGENT_FEATURES.
        ego = [
            (0.0, max(c.ego_max_speed_mps, v)),
            (-MAX_ABS_ACCEL_MPS2, MAX_ABS_ACCEL_MPS2),
            (0.0, MAX_LENGTH_M),
            (0.0, MAX_WIDTH_M),
            (0.0, v),
            (-d, d),
            (-d, d),
            (-d, d),
            (0.0, 1.0),
            (0.0, SIGNAL_RANGE_M),
        ]
        r = c.obs_range_m
        agent = [
            (0.0, 1.0),
            (-r, r),
            (-r, r),
            (-v, v),
            (-v, v),
            (-1.0, 1.0),
            (-1.0, 1.0),
            (0.0, MAX_LENGTH_M),
            (0.0, MAX_WIDTH_M),
            (0.0, 1.0),
        ]
        self._ego_lo, self._ego_hi = (np.array(x, np.float32) for x in zip(*ego, strict=True))
        lo, hi = (np.array(x, np.float32) for x in zip(*agent, strict=True))
        self._agent_lo = np.broadcast_to(lo, (c.max_agents, len(AGENT_FEATURES))).copy()
        self._agent_hi = np.broadcast_to(hi, (c.max_agents, len(AGENT_FEATURES))).copy()
        self._path_reach_m = np.float32(c.path_spacing_m * c.path_points + c.obs_range_m)

    def spaces(self) -> dict[str, spaces.Space]:
        c = self.config
        p = float(self._path_reach_m)
        return {
            "ego": spaces.Box(self._ego_lo, self._ego_hi, dtype=np.float32),
            "agents": spaces.Box(self._agent_lo, self._agent_hi, dtype=np.float32),
            "path": spaces.Box(-p, p, shape=(c.path_points, 2), dtype=np.float32),
        }

    def observe(
        self, ego: EgoView, agents: AgentFrame, observed: np.ndarray, env
    ) -> dict[str, np.ndarray]:
        c = self.config
        t = ego.local_from_world
        ego_vec = np.array(
            [
                ego.speed_mps,
                ego.accel_mps2,
                ego.length_m,
                ego.width_m,
                ego.speed_limit_mps,
                ego.entry_s_m - ego.s_m,
                ego.exit_s_m - ego.s_m,
                ego.goal_s_m - ego.s_m,
                ego.signal_state,
                ego.signal_dist_m,
            ],
            np.float32,
        )
        # the agent rows in the ego frame (rotations in NumPy; the rest compiled)
        xy = apply(t, agents.xy_m[observed])
        yaw = agents.yaw_rad[observed]  # = agents.velocity_mps[observed]
        v = agents.speed_mps[observed][:, None] * np.stack([np.cos(yaw), np.sin(yaw)], -1)
        vel = rotate(t, v)
        tab = fastgeom.agent_table(
            xy, vel, agents.yaw_rad, agents.length_m, agents.width_m, agents.agent_class,
            observed, ego.yaw_rad, VULNERABLE, self._agent_lo, self._agent_hi,
        )  # fmt: skip
        pts = fastgeom.points_at(  # = ego.path.point_at(s_m + spacing * arange), compiled
            ego.path.xy_m, ego.path.s_m, ego.s_m, c.path_spacing_m, c.path_points
        )
        p = self._path_reach_m
        return {
            "ego": np.clip(ego_vec, self._ego_lo, self._ego_hi),
            "agents": tab,
            "path": np.clip(apply(t, pts).astype(np.float32), -p, p),
        }


class Bev(ObservationType):
    """The sim's three BEV channels of the current frame, ego frame (see module doc)."""

    name = "bev"

    def __init__(self, config: IntersectionConfig) -> None:
        super().__init__(config)
        self._renderer = None

    def spaces(self) -> dict[str, spaces.Space]:
        n = self.config.bev_size_px
        return {"bev": spaces.Box(0.0, 1.0, shape=(3, n, n), dtype=np.float32)}

    def observe(
        self, ego: EgoView, agents: AgentFrame, observed: np.ndarray, env
    ) -> dict[str, np.ndarray]:
        if self._renderer is None:
            from envs.bev import BevRenderer

            self._renderer = BevRenderer.for_scenario(
                env.files, self.config.bev_size_px, self.config.bev_res_m
            )
        return {"bev": self._renderer.render(ego, agents)}


OBSERVATION_TYPES: dict[str, type[ObservationType]] = {Kinematics.name: Kinematics, Bev.name: Bev}
"""Registered observation types; add your own with :func:`register_observation_type`."""


def register_observation_type(cls: type[ObservationType]) -> type[ObservationType]:
    if not cls.name or cls.name in OBSERVATION_TYPES:
        raise ValueError(f"observation type name {cls.name!r} is empty or already registered")
    OBSERVATION_TYPES[cls.name] = cls
    return cls


def make_observation_types(
    names: tuple[str, ...], config: IntersectionConfig
) -> list[ObservationType]:
    """Instantiate the named observation types.

    Raises:
        KeyError: an unknown name (the message lists the known ones).
        ValueError: two types provide the same key.
    """
    out = []
    keys: set[str] = set()
    for n in names:
        if n not in OBSERVATION_TYPES:
            raise KeyError(f"unknown observation type {n!r}; known: {sorted(OBSERVATION_TYPES)}")
        o = OBSERVATION_TYPES[n](config)
        dup = keys & set(o.spaces())
        if dup:
            raise ValueError(f"observation type {n!r} repeats keys {sorted(dup)}")
        keys |= set(o.spaces())
        out.append(o)
    return out


def nearest_agents(
    ego_xy_m: np.ndarray, agents: AgentFrame, max_agents: int, range_m: float
) -> np.ndarray:
    """Rows of ``agents`` within ``range_m`` of the ego, nearest first, at most
    ``max_agents`` (compiled: :func:`envs.fastgeom.nearest`)."""
    if not agents.ids:
        return np.zeros(0, np.int64)
    return fastgeom.nearest(agents.xy_m, ego_xy_m, max_agents, range_m)


def nearest_agents_reference(
    ego_xy_m: np.ndarray, agents: AgentFrame, max_agents: int, range_m: float
) -> np.ndarray:
    """NumPy reference of :func:`nearest_agents` (same rows; the tests compare them)."""
    if not agents.ids:
        return np.zeros(0, np.int64)
    d = np.hypot(agents.xy_m[:, 0] - ego_xy_m[0], agents.xy_m[:, 1] - ego_xy_m[1])
    idx = np.flatnonzero(d <= range_m)
    return idx[np.argsort(d[idx], kind="stable")][:max_agents]
