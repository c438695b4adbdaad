"""highway-env's ``intersection-v0`` behind the drogon_sim interface.

:class:`HighwayIntersectionEnv` runs highway-env's intersection (its road, its IDM
traffic, its collision test) at 10 Hz and exposes exactly the observation and
action of ``drogon_sim/Intersection-v0``: the ``kinematics`` ``Dict`` (ego,
agents, path; ego frame, metres, m/s) and a ``Box(1,)`` acceleration. So the
planners of :mod:`envs.planners` and the predictors of :mod:`envs.predictors`
that need only the agents' history (``none``, ``const-vel``) run unchanged, with
:class:`envs.wrappers.PredictionObservation` on top, and the metrics of
:mod:`envs.metrics` are computed the same way. The oracle needs SUMO and is not
available here.

highway-env's frame is used as the world frame as it is (its y axis points down
on its screen, which changes no geometry). The ego keeps highway-env's lateral
controller (it follows its route's lanes); the acceleration sets its target speed
``v + a / KP_A`` for its proportional speed controller, which then accelerates by
``a`` (clipped to ``accel_range_mps2``). The junction is the ring of lanes from
``ir*`` to ``il*`` nodes; arrival is highway-env's own ``has_arrived``. The
drivable area is the union of its lanes (``lane_polygon`` of each lane's centre
line and width).
"""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from envs import metrics as M
from envs.config import IntersectionConfig
from envs.episode import CollisionEvent, EpisodeLog
from envs.geometry import box_corners
from envs.observations import SIGNAL_RANGE_M, EgoView, Kinematics, nearest_agents
from envs.road import DrivableArea, LanePath, lane_polygon
from envs.traffic import AgentFrame, History
from sim.conventions import DT_S, AgentClass

HIGHWAY_DEFAULTS = {
    "simulation_frequency": round(1 / DT_S),
    "policy_frequency": round(1 / DT_S),
    "duration": 30,
    "action": {"type": "DiscreteMetaAction", "longitudinal": True, "lateral": False},
}
"""highway-env settings the adapter needs (10 Hz like SUMO); users may add more."""
IDLE = 1
LANE_SAMPLE_M = 1.0


class _Clock:
    """The part of :class:`sim.runner.SumoSimulation` predictors read (the time)."""

    def __init__(self) -> None:
        self.time_s = 0.0


def _lane_points(lane, s0: float = 0.0, s1: float | None = None) -> np.ndarray:
    s1 = lane.length if s1 is None else s1
    s = np.arange(s0, s1, LANE_SAMPLE_M)
    s = np.append(s, s1)
    return np.array([lane.position(float(x), 0.0) for x in s], np.float64)


class HighwayIntersectionEnv(gym.Env):
    """highway-env ``intersection-v0`` with drogon_sim's observation, action and metrics.

    Args:
        config: :class:`envs.config.IntersectionConfig` fields used here:
            ``max_agents``, ``obs_range_m``, ``path_points``, ``path_spacing_m``,
            ``accel_range_mps2``, ``history_frames``, ``time_limit_s`` (highway-env's
            ``duration``) and the reward terms.
        highway_config: extra highway-env configuration.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        config: IntersectionConfig | dict | None = None,
        highway_config: dict | None = None,
        render_mode: str | None = None,
    ) -> None:
        import highway_env  # noqa: F401 - registers intersection-v0

        self.config = IntersectionConfig.coerce(config)
        hw = {**HIGHWAY_DEFAULTS, "duration": self.config.time_limit_s, **(highway_config or {})}
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            self.hw = gym.make("intersection-v0", config=hw, render_mode=render_mode)
        self.render_mode = render_mode
        self.kin = Kinematics(self.config)
        self.observation_space = spaces.Dict(self.kin.spaces())
        lo, hi = self.config.accel_range_mps2
        self.action_space = spaces.Box(np.float32(lo), np.float32(hi), shape=(1,), dtype=np.float32)
        self.sim = _Clock()
        self.history = History(self.config.history_frames)
        self.render_overlays: dict = {}
        self.observed_ids: tuple[str, ...] = ()
        self.episode = EpisodeLog()
        self._ids: dict[int, str] = {}
        self._entry: dict[str, float] = {}
        self.drivable: DrivableArea | None = None

    # ------------------------------------------------------------------ helpers
    @property
    def _u(self):
        return self.hw.unwrapped

    def _id(self, vehicle) -> str:
        key = id(vehicle)
        if key not in self._ids:
            self._ids[key] = f"hw_{len(self._ids)}"
        return self._ids[key]

    def _build_route(self) -> None:
        u = self._u
        v = u.vehicle
        net = u.road.network
        pts, lanes = [], []
        self._entry_s = self._exit_s = None
        acc = 0.0
        route = [v.lane_index] + [r for r in (v.route or []) if r[:2] != v.lane_index[:2]]
        for idx in route:
            idx = (idx[0], idx[1], idx[2] if idx[2] is not None else 0)
            lane = net.get_lane(idx)
            p = _lane_points(lane)
            if idx[0].startswith("ir") and idx[1].startswith("il"):
                self._entry_s, self._exit_s = acc, acc + lane.length
            pts.append(p if not pts else p[1:])
            lanes.append(str(idx))
            acc += lane.length
        self.path = LanePath.from_points(np.concatenate(pts), tuple(lanes))
        if self._entry_s is None:
            self._entry_s, self._exit_s = 0.0, 0.0
        self._goal_s = min(self._exit_s + 25.0, self.path.length_m - 1.0)
        self._s = float(self.path.project(np.asarray(v.position, np.float64))[0])
        self._s0 = self._s
        if self.drivable is None:
            polys = [
                lane_polygon(_lane_points(ln), ln.width_at(0.0))
                for tos in net.graph.values()
                for lanes_ in tos.values()
                for ln in lanes_
            ]
            allp = np.concatenate(polys)
            self.drivable = DrivableArea.from_polygons(
                polys, np.stack([allp.min(0), allp.max(0)]), 0.25
            )

    def _agents(self) -> AgentFrame:
        u = self._u
        others = [o for o in u.road.vehicles if o is not u.vehicle]
        n = len(others)
        xy = np.array([o.position for o in others], np.float64).reshape(n, 2)
        return AgentFrame(
            time_s=self.sim.time_s,
            ids=tuple(self._id(o) for o in others),
            xy_m=xy,
            yaw_rad=np.array([o.heading for o in others], np.float64),
            speed_mps=np.array([o.speed for o in others], np.float64),
            length_m=np.array([o.LENGTH for o in others], np.float64),
            width_m=np.array([o.WIDTH for o in others], np.float64),
            height_m=np.full(n, 1.5),
            agent_class=np.full(n, int(AgentClass.CAR), np.int64),
            road_ids=tuple(str(o.lane_index) for o in others),
        )

    def ego_view(self) -> EgoView:
        v = self._u.vehicle
        lane = v.lane
        limit = float(getattr(lane, "speed_limit", None) or 10.0)
        return EgoView(
            xy_m=np.asarray(v.position, np.float64),
            yaw_rad=float(v.heading),
            speed_mps=float(v.speed),
            accel_mps2=self._accel,
            length_m=float(v.LENGTH),
            width_m=float(v.WIDTH),
            speed_limit_mps=limit,
            s_m=self._s,
            entry_s_m=self._entry_s,
            exit_s_m=self._exit_s,
            goal_s_m=self._goal_s,
            signal_state=0.0,
            signal_dist_m=SIGNAL_RANGE_M,
            path=self.path,
        )

    def _observe(self) -> dict:
        self.agents = self._agents()
        view = self.ego_view()
        self._last_view = view
        idx = nearest_agents(
            view.xy_m, self.agents, self.config.max_agents, self.config.obs_range_m
        )
        self.observed_ids = tuple(self.agents.ids[i] for i in idx)
        return self.kin.observe(view, self.agents, idx, self)

    def _record(self) -> float:
        v = self._u.vehicle
        ag = self.agents
        for vid, road in zip(ag.ids, ag.road_ids, strict=True):
            if "'ir" in road and "'il" in road:
                self._entry.setdefault(vid, self.sim.time_s)
        if str(v.lane_index[0]).startswith("ir"):
            self._entry.setdefault("ego", self.sim.time_s)
        corners = box_corners(np.asarray(v.position), v.heading, v.LENGTH, v.WIDTH)
        off = float(self.drivable.distance_outside_m(corners).max())
        ttc = M.time_to_collision_s(
            np.asarray(v.position, np.float64),
            float(v.heading),
            float(v.speed),
            (v.LENGTH, v.WIDTH),
            ag.xy_m,
            ag.yaw_rad,
            ag.speed_mps,
            ag.length_m,
            ag.width_m,
        )
        self.episode.append(
            round(self.sim.time_s, 6),
            (float(v.position[0]), float(v.position[1])),
            float(v.heading),
            float(v.speed),
            self._accel,
            self._s - self._s0,
            off,
            ttc,
            self.ego_view().speed_limit_mps,
        )
        return off

    # ------------------------------------------------------------------ gym API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        hw_seed = int(self.np_random.integers(0, 2**31 - 1))
        self.hw.reset(seed=hw_seed)
        self.sim.time_s = 0.0
        self._ids, self._entry = {}, {}
        self._accel = 0.0
        self.history.clear()
        self.render_overlays = {}
        self._build_route()
        obs = self._observe()
        self.history.push(self.agents, self._ego_pose())
        self.episode = EpisodeLog(
            scenario="highway-env-intersection", seed=seed, route_length_m=self._goal_s - self._s0
        )
        self._record()
        self._done = False
        return obs, {"time_s": 0.0, "termination": ""}

    def _ego_pose(self):
        v = self._u.vehicle
        return (float(v.position[0]), float(v.position[1]), float(v.heading), float(v.speed))

    def step(self, action):
        from envs.actions import make_action_type

        if getattr(self, "_done", True):
            raise RuntimeError(
                "step() called before reset() or after the episode ended; call reset()"
            )
        cmd = make_action_type("acceleration", self.config).command(action, 0.0)
        v = self._u.vehicle
        v0 = float(v.speed)
        v.target_speed = max(v0 + cmd.accel_mps2 / v.KP_A, 0.0)
        _, _, hw_term, hw_trunc, _ = self.hw.step(IDLE)
        self.sim.time_s = round(self.sim.time_s + DT_S, 6)
        self._accel = (float(v.speed) - v0) / DT_S
        self._s = self.path.project_near(v.position, self._s - 5.0, self._s + 15.0)[0]
        obs = self._observe()
        self.history.push(self.agents, self._ego_pose())
        off = self._record()
        termination = ""
        if v.crashed:
            termination = "collision"
            other = (
                min(
                    self.agents.ids,
                    key=lambda i: np.linalg.norm(
                        self.agents.xy_m[self.agents.ids.index(i)] - v.position
                    ),
                )
                if self.agents.ids
                else ""
            )
            if other:
                k = self.agents.ids.index(other)
                fault, kind = M.ego_at_fault(
                    np.asarray(v.position),
                    float(v.heading),
                    v0,
                    self.agents.xy_m[k],
                    float(self.agents.yaw_rad[k]),
                    self._entry.get("ego"),
                    self._entry.get(other),
                )
                self.episode.collisions.append(
                    CollisionEvent(
                        self.sim.time_s, other, int(AgentClass.CAR), fault, kind, "geometry"
                    )
                )
        elif off > self.config.offroad_terminate_m:
            termination = "offroad"
        elif self._u.has_arrived(v) or self._s >= self._goal_s:
            termination = "arrived"
            self.episode.arrival_time_s = self.sim.time_s
        truncated = not termination and (
            hw_trunc or self.sim.time_s >= self.config.time_limit_s - 1e-6
        )
        terminated = bool(termination) or (hw_term and not truncated and not termination)
        if terminated and not termination:
            termination = "arrived" if self._u.has_arrived(v) else "ego_lost"
        self.episode.termination = termination or ("time_limit" if truncated else "")
        c = self.config
        reward = c.progress_reward_per_m * (
            self.episode.progress_m[-1] - self.episode.progress_m[-2]
        )
        reward += c.arrived_reward if termination == "arrived" else 0.0
        reward += c.collision_reward if termination in ("collision", "offroad") else 0.0
        self._done = terminated or truncated
        info = {
            "time_s": self.sim.time_s,
            "termination": termination,
            "speed_mps": float(v.speed),
            "agent_ids": self.observed_ids,
            "action_clipped": cmd.clipped,
        }
        if self._done:
            info["metrics"] = M.episode_metrics(self.episode)
            info["episode_log"] = self.episode
        return obs, float(reward), terminated, truncated, info

    def render(self):
        return self.hw.render()

    def close(self) -> None:
        if self.hw is not None:
            self.hw.close()


def make_highway_env(
    predictor: str | None = "const-vel", config: dict | None = None, **wrapper_kwargs
) -> gym.Env:
    """The adapter, wrapped with predictions (``predictor=None`` for none)."""
    env = HighwayIntersectionEnv(config)
    if predictor is None:
        return env
    if predictor == "oracle":
        raise ValueError(
            "the oracle predictor needs SUMO; on highway-env use 'none', 'const-vel' or 'drogon'"
        )
    from envs.wrappers import PredictionObservation

    return PredictionObservation(env, predictor, **wrapper_kwargs)
