"""Gymnasium environments on SUMO intersections (``drogon_sim/Intersection-v0`` and kin).

:class:`SumoDrivingEnv` owns the loop (SUMO start, warm-up, ego insertion,
stepping, collision/off-road/arrival tests, the episode log); a concrete env fills
in the hooks :meth:`~SumoDrivingEnv._reward`, :meth:`~SumoDrivingEnv._is_terminated`
and :meth:`~SumoDrivingEnv._is_truncated`.
"""

from __future__ import annotations

import logging
from pathlib import Path

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from envs import metrics as M
from envs.actions import EgoCommand, make_action_type
from envs.config import IntersectionConfig
from envs.ego import EGO_ID, Ego, EgoInsertionError
from envs.ego_side import EgoSide
from envs.episode import EpisodeLog
from envs.observations import make_observation_types
from envs.road import road_map
from envs.scenario_source import demand_end_s, resolve_scenario
from envs.traffic import AgentBook, AgentFrame, History
from scenarios.dictio import check_keys
from sim.conventions import DT_S
from sim.runner import FrameState, SimulationAlreadyRunning, SumoError, SumoSimulation

log = logging.getLogger(__name__)

RECKLESS_PARAMS = {
    "junctionModel.jmIgnoreFoeProb": "0.6",
    "junctionModel.jmIgnoreFoeSpeed": "8",
    "junctionModel.jmIgnoreJunctionFoeProb": "0.5",
    "junctionModel.jmDriveAfterRedTime": "3",
}
"""Junction-model parameters given to the extra reckless drivers (``reckless_share``)."""
REUSE_GAP_S = (2.0, 6.0)
"""Range of the traffic time left between episodes that reuse the running simulation (s)."""
SUMO_EXTRA_ARGS = (
    "--end", "1e7", "--save-state.precision", "17", "--save-state.transportables", "true",
)  # fmt: skip
"""SUMO options of the env: no end time (episodes end by themselves); full-precision
saved states that hold the pedestrians too (SUMO leaves persons out of a saved state by
default), so the oracle's look-ahead (:mod:`sim.shadow`) starts from the exact state."""


class EnvError(RuntimeError):
    """The env cannot run (for example a second libsumo simulation in one process)."""


class SumoDrivingEnv(EgoSide, gym.Env):
    """Base class: one SUMO simulation, one ego, hooks for reward and termination; its own
    scene (:class:`envs.ego_side.EgoSide`)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        config: IntersectionConfig | dict | None = None,
        render_mode: str | None = None,
        **overrides,
    ) -> None:
        self.config = IntersectionConfig.coerce(config, **overrides)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode={render_mode!r}: expected one of {self.metadata['render_modes']} or None"
            )
        self.render_mode = render_mode
        self.files = resolve_scenario(self.config.scenario, self.config.cache_dir)
        self.road = road_map(str(self.files.root))
        self.action_type = make_action_type(self.config.action, self.config)
        self.obs_types = make_observation_types(tuple(self.config.observation), self.config)
        self.action_space = self.action_type.space
        self.observation_space = spaces.Dict(
            {k: v for o in self.obs_types for k, v in o.spaces().items()}
        )
        self.sim: SumoSimulation | None = None
        self.ego = Ego(self.road, self.config)
        self.book = AgentBook()
        self.history = History(self.config.history_frames)
        self.agents: AgentFrame | None = None
        self.observed_ids: tuple[str, ...] = ()
        self.episode = EpisodeLog()
        self.render_overlays: dict = {}
        self.entry_time: dict[str, float] = {}
        self.junction_prefix = f":{self.files.junction_id}_"
        self._t0 = 0.0
        self._done = True
        self._seed: int | None = None
        self._demand_end_s = demand_end_s(Path(self.files.sumocfg))
        junction = self.road.net.junctions.get(self.files.junction_id)
        self.junction_control = junction.type if junction is not None else ""
        self.has_tls = bool(self.road.net.tls_ids)
        self._begin_ego_side()

    @property
    def scene(self) -> SumoDrivingEnv:
        """The intersection the ego drives in (:class:`envs.ego_side.EgoSide`): the env."""
        return self

    # ------------------------------------------------------------------ hooks
    def _reward(self, progress_delta_m: float, termination: str) -> float:
        raise NotImplementedError

    def _is_terminated(self, collided: bool, offroad_m: float) -> str:
        """The termination reason ("" while the episode goes on)."""
        raise NotImplementedError

    def _is_truncated(self) -> bool:
        raise NotImplementedError

    # ------------------------------------------------------------------ gym API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if options:
            check_keys(options, ("origin_arm", "dest_arm"), "reset option(s)", "reset(options=...)")
        self._seed = seed
        rng = self.np_random
        self.history.clear()
        self.entry_time = {}
        self.render_overlays = {}
        self._begin_ego_side()
        if options:
            self.ego.config = IntersectionConfig.coerce(
                self.config,
                ego_origin_arm=options.get("origin_arm", self.config.ego_origin_arm),
                ego_dest_arm=options.get("dest_arm", self.config.ego_dest_arm),
            )
        else:
            self.ego.config = self.config
        budget_s = self.config.time_limit_s + self.config.warmup_s[1] + 10.0
        reuse = (
            seed is None
            and self.config.reuse_traffic
            and self.sim is not None
            and self.sim.time_s + budget_s < self._demand_end_s
        )
        try:
            self._prepare_traffic(rng, reuse)
            self.ego.insert(
                self.sim, rng, lambda f: self._observe_traffic(f, rng, ego_present=False)
            )
        except EgoInsertionError:
            if not reuse:
                raise
            # The running traffic jammed every start: begin again with fresh traffic.
            log.info("no room for the ego in the running traffic; restarting SUMO")
            self.history.clear()
            self.entry_time = {}
            self._prepare_traffic(rng, False)
            self.ego.insert(
                self.sim, rng, lambda f: self._observe_traffic(f, rng, ego_present=False)
            )
        self.history.ego[-1] = self.ego_pose()
        self._t0 = self.sim.time_s
        self._done = False
        self.episode = EpisodeLog(
            scenario=self.files.name,
            seed=seed,
            route=(self.ego.route.origin_arm, self.ego.route.dest_arm),
            route_length_m=self.ego.route_length_m,
            junction_control=self.junction_control,
        )
        self._note_entry(EGO_ID, self.ego.state.road_id)
        self.log_step(offroad_m=self.offroad_m())
        return self.ego_observation(), self._info(termination="", clipped=False)

    def step(self, action):
        if self._done or self.sim is None:
            raise EnvError("step() called before reset() or after the episode ended; call reset()")
        cmd = self.action_type.command(action, self.ego.state.speed_mps)
        s_before = self.ego.s_m
        termination = ""
        for _ in range(self.config.policy_period_steps):
            if cmd.target_speed_mps is not None:
                cmd = self.action_type.command(action, self.ego.state.speed_mps)
            try:
                termination = self._sim_step(cmd)
            except SumoError as exc:  # the episode ends; the next reset restarts SUMO
                log.warning("SUMO failed during the episode: %s", exc)
                self._close_sim()
                termination = self.episode.termination = "sumo_error"
                self.episode.error = str(exc)
            if termination:
                break
        truncated = not termination and self._is_truncated()
        if truncated:
            self.episode.termination = "time_limit"
        terminated = bool(termination)
        reward = self._reward(self.ego.s_m - s_before, termination)
        if self.config.jerk_penalty:
            reward -= self.config.jerk_penalty * abs(self.ego.state.jerk_mps3) * self.config.dt_s
        self._done = terminated or truncated
        info = self._info(termination=termination, clipped=cmd.clipped)
        if self._done:
            info["metrics"] = M.episode_metrics(self.episode)
            info["episode_log"] = self.episode
            if self.episode.error:
                info["error"] = self.episode.error
        return self.ego_observation(), float(reward), terminated, truncated, info

    def _prepare_traffic(self, rng: np.random.Generator, reuse: bool) -> None:
        """Restart SUMO and warm it up, or (``reuse``) keep it and leave a short gap."""
        if reuse:  # take the old ego out and let a drawn gap of traffic pass
            if EGO_ID in self.sim.api.vehicle.getIDList():
                self.sim.api.vehicle.unsubscribe(EGO_ID)
                self.sim.api.vehicle.remove(EGO_ID)
                self._observe_traffic(self.sim.step(), rng, ego_present=False)
            n_warm = int(round(float(rng.uniform(*REUSE_GAP_S)) / DT_S))
        else:
            self._start_sumo(rng)
            n_warm = int(round(float(rng.uniform(*self.config.warmup_s)) / DT_S))
        n_fast = max(n_warm - self.config.history_frames, 0)
        if n_fast:  # one libsumo call; only the last frames are stepped and kept
            known = set(self.book.static)
            self.sim.fast_forward(round(self.sim.time_s + n_fast * DT_S, 6))
            self.book.static.update(self.sim.known_agents())
            self._reckless_ids(sorted(set(self.book.static) - known), rng)
        for _ in range(n_warm - n_fast):
            self._observe_traffic(self.sim.step(), rng, ego_present=False)

    def _start_sumo(self, rng: np.random.Generator) -> None:
        self._close_sim()
        sumo_seed = int(rng.integers(0, 2**31 - 1))
        self.sim = SumoSimulation(
            Path(self.files.sumocfg),
            seed=sumo_seed,
            gui=self.config.gui,
            extra_args=SUMO_EXTRA_ARGS,
            backend=self.config.sumo_backend,
        )
        try:
            self.sim.start()
        except SimulationAlreadyRunning as exc:
            self.sim = None
            raise EnvError(
                f"{exc}. With sumo_backend='libsumo' each drogon_sim env needs its own "
                "process: use sumo_backend='auto' (further envs run on traci) or "
                "gymnasium.make_vec(id, num_envs=N, vectorization_mode='async')."
            ) from exc
        self.book = AgentBook()

    def render(self):
        if self.render_mode != "rgb_array" or self.ego.state is None or self.agents is None:
            return None
        from envs.render import render_topdown

        return render_topdown(self)

    def close(self) -> None:
        """Close SUMO (idempotent)."""
        self._close_sim()
        self._done = True

    def _close_sim(self) -> None:
        sim, self.sim = self.sim, None
        if sim is not None:
            sim.close()

    def __del__(self) -> None:  # a forgotten close() must not keep libsumo busy
        try:
            self._close_sim()
        except Exception:  # noqa: BLE001
            pass

    # ------------------------------------------------------------------ one SUMO step
    def _sim_step(self, cmd: EgoCommand) -> str:
        sim = self.sim
        self.ego.apply(sim, cmd)
        frame = sim.step()
        self._observe_traffic(frame, self.np_random, ego_present=True)
        if not self.ego.update(sim, frame):
            self.history.ego[-1] = None
            self.episode.termination = "ego_lost"
            return "ego_lost"
        self.history.ego[-1] = self.ego_pose()
        self._note_entry(EGO_ID, self.ego.state.road_id)
        collided = self.record_collisions(frame)
        offroad = self.offroad_m()
        self.log_step(offroad)
        reason = self._is_terminated(collided, offroad)
        if reason:
            self.episode.termination = reason
            if reason == "arrived":
                self.episode.arrival_time_s = round(sim.time_s - self._t0, 6)
        return reason

    def _reckless(self, frame: FrameState, rng: np.random.Generator) -> None:
        if self.config.reckless_share:
            self._reckless_ids([st.agent_id for st in frame.departed], rng)

    def _reckless_ids(self, ids: list[str], rng: np.random.Generator) -> None:
        share = self.config.reckless_share
        if not share:
            return
        for vid in ids:
            st = self.book.static.get(vid)
            if st is not None and not st.is_person and vid != EGO_ID and rng.random() < share:
                for k, v in RECKLESS_PARAMS.items():
                    self.sim.api.vehicle.setParameter(vid, k, v)

    def _observe_traffic(
        self, frame: FrameState, rng: np.random.Generator, ego_present: bool
    ) -> None:
        self.book.update(frame)
        self._reckless(frame, rng)
        self.agents = self.book.frame(frame, EGO_ID)
        for vid, road in zip(self.agents.ids, self.agents.road_ids, strict=True):
            if road.startswith(self.junction_prefix) and vid not in self.entry_time:
                self.entry_time[vid] = frame.time_s
        self.history.push(self.agents, None)

    def _note_entry(self, vid: str, road: str) -> None:
        if road.startswith(self.junction_prefix) and vid not in self.entry_time:
            self.entry_time[vid] = self.sim.time_s

    def _info(self, termination: str, clipped: bool) -> dict:
        st = self.ego.state
        return {
            "time_s": round(self.sim.time_s - self._t0, 6) if self.sim else 0.0,
            "speed_mps": st.speed_mps,
            "progress_m": self.ego.progress_m,
            "route": (self.ego.route.origin_arm, self.ego.route.dest_arm),
            "termination": termination,
            "collision": bool(self.episode.collisions),
            "action_clipped": clipped,
            "agent_ids": self.observed_ids,
        }


class IntersectionEnv(SumoDrivingEnv):
    """Drive the ego through a SUMO intersection among SUMO traffic.

    ## Description
    The ego (a car, 4.5 x 1.8 m) enters on a random arm 30-60 m before the
    junction and must cross it to a random other arm, among SUMO traffic with a
    spread of driver behaviour including drivers who ignore right of way. SUMO's
    safety checks are off for the ego: it does not brake for anyone, so the
    planner's mistakes are real collisions.

    ## Observation Space
    A ``Dict`` made of the configured observation types (``config.observation``,
    :mod:`envs.observations`). The default ``kinematics`` type gives three
    float32 ``Box`` entries in the ego frame (origin at the ego's centre, x along
    its heading, y to its left); values beyond the bounds are clipped to them:

    | Key | Shape | Index | Observation | Min | Max | Unit |
    |-----|-------|-------|-------------|-----|-----|------|
    | ego | (10,) | 0 | speed | 0 | max(ego_max_speed_mps, 70) | m/s |
    | | | 1 | acceleration (measured) | -15 | 15 | m/s^2 |
    | | | 2, 3 | length, width | 0 | 25, 5 | m |
    | | | 4 | lane speed limit | 0 | 70 | m/s |
    | | | 5 | distance to the junction entry (negative once past) | -1000 | 1000 | m |
    | | | 6 | distance to the junction exit | -1000 | 1000 | m |
    | | | 7 | distance to the goal | -1000 | 1000 | m |
    | | | 8 | next signal: 0 none/green, 0.5 yellow, 1 red or an all-way stop not yet stopped at | 0 | 1 | - |
    | | | 9 | front bumper to that stop line (100 if none) | 0 | 100 | m |
    | agents | (N, 10) | 0 | present (0/1); absent rows are all 0 | 0 | 1 | - |
    | | | 1, 2 | x, y of the centre | -obs_range_m | obs_range_m | m |
    | | | 3, 4 | vx, vy | -70 | 70 | m/s |
    | | | 5, 6 | cos, sin of the heading relative to the ego | -1 | 1 | - |
    | | | 7, 8 | length, width | 0 | 25, 5 | m |
    | | | 9 | vulnerable road user (0/1) | 0 | 1 | - |
    | path | (M, 2) | | route-ahead points every ``path_spacing_m`` | -R | R | m |

    N = ``max_agents`` (nearest first, within ``obs_range_m``), M =
    ``path_points``, R = ``path_spacing_m * path_points + obs_range_m``. The
    ``bev`` type adds ``bev`` ``(3, H, W)`` in [0, 1] (max height, intensity,
    density).

    ## Action Space
    By ``config.action`` (:mod:`envs.actions`): ``acceleration`` ``Box(1,)`` in
    m/s^2 (default [-8, 3]); ``target_speed`` ``Discrete(3)`` (0, 4.5, 9 m/s, as
    highway-env's intersection); ``acceleration_steering`` ``Box(2,)``
    (m/s^2, rad). ``normalize_actions=True`` makes the continuous ones
    ``Box(-1, 1)`` (0 = no acceleration; -1/1 = the bounds). Out-of-range values
    are clipped (``info["action_clipped"]``); NaN/inf or a wrong shape raise
    :class:`envs.actions.ActionError`.

    ## Reward
    ``progress_reward_per_m`` per metre along the route, ``arrived_reward`` on
    arrival, ``collision_reward`` on a collision or leaving the road, minus
    ``jerk_penalty * |jerk| * dt``.

    ## Starting State
    SUMO is restarted with a seed drawn from ``self.np_random``, warmed up for
    ``warmup_s`` (drawn), then the ego's route, start distance and start speed
    (``start_speed_frac`` of the limit) are drawn; everything comes from
    ``self.np_random``, so ``reset(seed=s)`` is reproducible.

    ## Episode End
    Terminated on a collision, on leaving the drivable area by more than
    ``offroad_terminate_m``, on arrival (``goal_after_exit_m`` past the junction),
    if SUMO removed the ego (``ego_lost``) or if SUMO failed (``sumo_error``, the
    message in ``info["error"]``; the next reset restarts SUMO). Truncated after
    ``time_limit_s``. The final ``info`` carries ``metrics``
    (:func:`envs.metrics.episode_metrics`, intersection infractions included) and
    the ``episode_log``.

    ## Arguments
    ``gymnasium.make("drogon_sim/Intersection-v0", config={...}, **overrides)``
    with the fields of :class:`envs.config.IntersectionConfig` (unknown keys are
    rejected by name); ``render_mode="rgb_array"`` gives a top-down picture.
    The first env of a process runs on libsumo, every further one on its own
    labelled traci connection (``sumo_backend``); for speed, use
    ``gymnasium.make_vec(..., vectorization_mode="async")`` for several.

    ## Version History
    * v0: initial version; finite observation bounds, normalized actions,
      infractions and several envs per process added without changing the id.
    """

    def _reward(self, progress_delta_m: float, termination: str) -> float:
        c = self.config
        r = c.progress_reward_per_m * progress_delta_m
        if termination == "arrived":
            r += c.arrived_reward
        elif termination in ("collision", "offroad"):
            r += c.collision_reward
        return r

    def _is_terminated(self, collided: bool, offroad_m: float) -> str:
        if collided:
            return "collision"
        if offroad_m > self.config.offroad_terminate_m:
            return "offroad"
        if self.ego.s_m >= self.ego.goal_s_m:
            return "arrived"
        return ""

    def _is_truncated(self) -> bool:
        return self.sim.time_s - self._t0 >= self.config.time_limit_s - 1e-6
