"""Several egos through one SUMO intersection at once: a PettingZoo ``ParallelEnv``.

:class:`MultiEgoIntersectionEnv` puts N egos (:data:`MIN_EGOS`..:data:`MAX_EGOS`)
into one simulation, each on its own route, with its own observation, action,
reward and episode log; each sees the others as ordinary agents. The per-ego
bookkeeping (:class:`EgoSlot`) is the single-ego env's (:class:`envs.ego.Ego`,
:class:`envs.ego_side.EgoSide`: the collision, off-road, TTC and at-fault tests, the
infraction rows, the observation; the observation and action types), so an ego's metrics
mean the same here.

An ego whose episode ends (collision, off-road, arrival, lost, time limit) is taken
out of SUMO and out of ``agents``; an action for it is refused by name.
"""

from __future__ import annotations

import logging
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv

from envs import metrics as M
from envs.actions import make_action_type
from envs.config import IntersectionConfig
from envs.ego import Ego
from envs.ego_side import EgoSide
from envs.episode import EpisodeLog
from envs.intersection_env import RECKLESS_PARAMS, SUMO_EXTRA_ARGS, EnvError
from envs.observations import make_observation_types
from envs.road import road_map
from envs.scenario_source import resolve_scenario
from envs.traffic import AgentBook, AgentFrame, History
from scenarios.dictio import unknown_keys_message
from sim.conventions import DT_S
from sim.runner import FrameState, SumoError, SumoSimulation

log = logging.getLogger(__name__)

MIN_EGOS = 2
MAX_EGOS = 8
"""Bounds of ``num_egos``."""
SAME_ARM_OFFSET_M = 35.0
"""A second (third, ...) ego on the same arm starts this much farther back (m)."""
RESET_OPTIONS = ("routes",)
"""Known ``reset(options=...)`` keys: ``routes`` maps an agent name to its
(origin arm, destination arm)."""


class EgoSlot(EgoSide, gym.Env):
    """One ego of the multi-ego env, with the attributes predictors and the prediction
    wrapper read from a single-ego env (``sim``, ``history``, ``agents``, ``road``,
    ``observed_ids``, ``files``, ``render_overlays``): wrap it in
    :class:`envs.wrappers.PredictionObservation` to compute its predictions. It is
    stepped only through :class:`MultiEgoIntersectionEnv`.

    Attributes:
        name: the agent name (``ego_0`` ...).
        ego: the :class:`envs.ego.Ego` (SUMO id ``drogon_ego_<i>``).
        episode: its :class:`envs.episode.EpisodeLog`.
        agents: the latest frame of every other agent (other egos included).
        history: its agents' history (for predictors).
        done: its episode has ended (``episode.termination`` says why).
    """

    def __init__(self, name: str, env: MultiEgoIntersectionEnv, index: int) -> None:
        self.name = name
        self.multi = env
        self.config = env.config
        self.files = env.files
        self.ego = Ego(env.road, env.config, vid=f"drogon_ego_{index}")
        self.observation_space = env.observation_space(name)
        self.action_space = env.action_space(name)
        self.history = History(env.config.history_frames)
        self.episode = EpisodeLog()
        self.agents: AgentFrame | None = None
        self.observed_ids: tuple[str, ...] = ()
        self.render_overlays: dict = {}
        self.done = True
        self._t0 = 0.0
        self._begin_ego_side()

    @property
    def sim(self) -> SumoSimulation | None:
        return self.multi.sim

    @property
    def scene(self) -> MultiEgoIntersectionEnv:
        """The intersection the ego drives in (:class:`envs.ego_side.EgoSide`): the
        multi-ego env."""
        return self.multi

    @property
    def road(self):
        """The scenario's :class:`envs.road.RoadMap` (the multi-ego env's)."""
        return self.multi.road

    def reset(self, *, seed=None, options=None):  # noqa: D102 - see the class docstring
        raise EnvError(f"{self.name} is reset through MultiEgoIntersectionEnv.reset()")

    def step(self, action):  # noqa: D102
        raise EnvError(f"{self.name} is stepped through MultiEgoIntersectionEnv.step()")

    # ------------------------------------------------------------------ per-step rows
    def begin(self, t0: float) -> None:
        m = self.multi
        self.done = False
        self._begin_ego_side()
        self.episode = EpisodeLog(
            scenario=m.files.name,
            seed=m.seed,
            route=(self.ego.route.origin_arm, self.ego.route.dest_arm),
            route_length_m=self.ego.route_length_m,
            junction_control=m.junction_control,
        )
        self._t0 = t0

    def see(self, frame: FrameState) -> None:
        """The other agents of ``frame`` (this ego excluded), into the history."""
        self.agents = self.multi.book.frame(frame, self.ego.vid)
        self.history.push(self.agents, self.ego_pose() if self.ego.state is not None else None)


class MultiEgoIntersectionEnv(ParallelEnv):
    """N egos drive through one SUMO intersection at once (PettingZoo ``ParallelEnv``).

    ## Description
    As ``drogon_sim/Intersection-v0`` (:class:`envs.intersection_env.IntersectionEnv`),
    with ``num_egos`` egos at once. Their origin arms are spread over the arms in
    a drawn order (a second ego on an arm starts :data:`SAME_ARM_OFFSET_M`
    farther back), their destinations drawn; SUMO drives each ego safely until
    all are in the net, then the actions take over (safety checks off).

    ## Agents
    ``ego_0`` .. ``ego_{N-1}`` (``possible_agents``); SUMO ids ``drogon_ego_<i>``.

    ## Observation and Action Spaces
    Per agent, those of the single-ego env with the same config (the kinematics
    table in :class:`envs.intersection_env.IntersectionEnv`); the other egos
    appear in each ego's ``agents`` rows.

    ## Reward, Episode End
    Per agent, as the single-ego env. An agent's episode ends on its collision,
    leaving the road, arrival, loss, a SUMO failure (``sumo_error``: every live
    agent ends) or the time limit (truncation); its vehicle then leaves SUMO and
    it leaves ``agents``. Its final ``info`` carries ``metrics`` and
    ``episode_log``.

    ## Arguments
    ``MultiEgoIntersectionEnv(config=None, num_egos=2, **overrides)``: config as
    :class:`envs.config.IntersectionConfig` (unknown keys refused by name);
    ``num_egos`` in [:data:`MIN_EGOS`, :data:`MAX_EGOS`]. ``reset(seed, options)``
    takes ``options={"routes": {"ego_0": (origin_arm, dest_arm), ...}}``; other
    option keys are named in a warning and ignored (PettingZoo's API test passes
    one).
    """

    metadata = {"render_modes": [], "name": "drogon_sim_multi_intersection_v0"}

    def __init__(
        self,
        config: IntersectionConfig | dict | None = None,
        num_egos: int = 2,
        render_mode: str | None = None,
        **overrides,
    ) -> None:
        if not isinstance(num_egos, int) or not MIN_EGOS <= num_egos <= MAX_EGOS:
            raise ValueError(
                f"num_egos={num_egos!r}: expected an integer in [{MIN_EGOS}, {MAX_EGOS}]"
            )
        if render_mode is not None:
            raise ValueError(f"render_mode={render_mode!r}: this env has no render modes")
        self.config = IntersectionConfig.coerce(config, **overrides)
        self.render_mode = None
        self.num_egos = num_egos
        self.files = resolve_scenario(self.config.scenario, self.config.cache_dir)
        self.road = road_map(str(self.files.root))
        self.action_type = make_action_type(self.config.action, self.config)
        self.obs_types = make_observation_types(tuple(self.config.observation), self.config)
        self._obs_space = spaces.Dict({k: v for o in self.obs_types for k, v in o.spaces().items()})
        self._act_space = self.action_type.space
        self.possible_agents = [f"ego_{i}" for i in range(num_egos)]
        self.agents: list[str] = []
        self.slots = {a: EgoSlot(a, self, i) for i, a in enumerate(self.possible_agents)}
        junction = self.road.net.junctions.get(self.files.junction_id)
        self.junction_control = junction.type if junction is not None else ""
        self.junction_prefix = f":{self.files.junction_id}_"
        self.has_tls = bool(self.road.net.tls_ids)
        self.sim: SumoSimulation | None = None
        self.book = AgentBook()
        self.entry_time: dict[str, float] = {}
        self.seed: int | None = None
        self.np_random, _ = seeding.np_random(None)
        self._t0 = 0.0
        self._running = False

    # ------------------------------------------------------------------ spaces
    def observation_space(self, agent: str) -> spaces.Space:
        """The agent's observation space (the same object for every call and agent)."""
        self._check_name(agent)
        return self._obs_space

    def action_space(self, agent: str) -> spaces.Space:
        """The agent's action space (the same object for every call and agent)."""
        self._check_name(agent)
        return self._act_space

    def _check_name(self, agent: str) -> None:
        if agent not in self.possible_agents:
            raise KeyError(f"unknown agent {agent!r}; agents: {self.possible_agents}")

    # ------------------------------------------------------------------ API
    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self.np_random, _ = seeding.np_random(seed)
        self.seed = seed
        routes = {}
        if options:
            unknown = [k for k in options if k not in RESET_OPTIONS]
            if unknown:  # warned, not raised: PettingZoo's API test passes options of its own
                msg = unknown_keys_message(unknown, RESET_OPTIONS, "reset option(s)", "reset")
                warnings.warn(f"{msg} (ignored)", stacklevel=2)
            routes = dict(options.get("routes") or {})
            for a in routes:
                self._check_name(a)
        rng = self.np_random
        self._running = False
        self._start_sumo(rng)
        self._warm_up(rng)
        self._insert_egos(rng, routes)
        self._t0 = self.sim.time_s
        self._running = True
        self.agents = list(self.possible_agents)
        obs, infos = {}, {}
        for a in self.agents:
            s = self.slots[a]
            s.begin(self._t0)
            self._note_entry(s.ego.vid, s.ego.state.road_id)
            s.log_step(s.offroad_m())
            obs[a] = s.ego_observation()
            infos[a] = self._info(s, "")
        return obs, infos

    def step(self, actions: dict):
        if self.sim is None or not self.agents:
            raise EnvError("step() called before reset() or after every agent finished")
        self._check_actions(actions)
        live = list(self.agents)
        cmds = {a: self.action_type.command(actions[a], self.slots[a].ego.state.speed_mps)
                for a in live}  # fmt: skip
        s_before = {a: self.slots[a].ego.s_m for a in live}
        reasons = dict.fromkeys(live, "")
        for _ in range(self.config.policy_period_steps):
            going = [a for a in live if not reasons[a]]
            if not going:
                break
            try:
                for a in going:
                    c = cmds[a]
                    if c.target_speed_mps is not None:
                        c = self.action_type.command(actions[a], self.slots[a].ego.state.speed_mps)
                    self.slots[a].ego.apply(self.sim, c)
                frame = self.sim.step()
            except SumoError as exc:
                log.warning("SUMO failed during the episode: %s", exc)
                for a in going:
                    reasons[a] = self.slots[a].episode.termination = "sumo_error"
                    self.slots[a].episode.error = str(exc)
                self._close_sim()
                break
            self._observe_traffic(frame, rng=self.np_random)
            for a in going:
                reasons[a] = self._ego_step(self.slots[a], frame)
        obs, rewards, terms, truncs, infos = {}, {}, {}, {}, {}
        for a in live:
            s = self.slots[a]
            trunc = not reasons[a] and self.sim is not None and self._time_up()
            if trunc:
                s.episode.termination = "time_limit"
            rewards[a] = self._reward(s, s.ego.s_m - s_before[a], reasons[a])
            terms[a], truncs[a] = bool(reasons[a]), bool(trunc)
            obs[a] = s.ego_observation()
            infos[a] = self._info(s, reasons[a])
            if terms[a] or truncs[a]:
                s.done = True
                infos[a]["metrics"] = M.episode_metrics(s.episode)
                infos[a]["episode_log"] = s.episode
                if s.episode.error:
                    infos[a]["error"] = s.episode.error
                self._remove(s)
        self.agents = [a for a in self.agents if not self.slots[a].done]
        return obs, rewards, terms, truncs, infos

    def render(self) -> None:
        return None

    def close(self) -> None:
        """Close SUMO (idempotent)."""
        self._close_sim()
        self.agents = []

    def state(self) -> np.ndarray:
        raise NotImplementedError("no global state: use each agent's observation")

    # ------------------------------------------------------------------ internals
    def _check_actions(self, actions: dict) -> None:
        if not isinstance(actions, dict):
            raise TypeError(f"actions must be a dict agent -> action, got {type(actions).__name__}")
        for a in actions:
            if a not in self.possible_agents:
                raise KeyError(f"unknown agent {a!r}; agents: {self.possible_agents}")
            if a not in self.agents:
                raise ValueError(
                    f"agent {a!r} is done ({self.slots[a].episode.termination}) and takes no "
                    f"action; live agents: {self.agents}"
                )
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise ValueError(f"no action for live agent(s) {missing}")

    def _start_sumo(self, rng: np.random.Generator) -> None:
        self._close_sim()
        self.sim = SumoSimulation(
            Path(self.files.sumocfg),
            seed=int(rng.integers(0, 2**31 - 1)),
            gui=self.config.gui,
            extra_args=SUMO_EXTRA_ARGS,
            backend=self.config.sumo_backend,
        )
        self.sim.start()
        self.book = AgentBook()
        self.entry_time = {}
        for s in self.slots.values():
            s.history.clear()
            s.ego.state = None
            s.agents = None
            s.done = True

    def _warm_up(self, rng: np.random.Generator) -> None:
        n_warm = int(round(float(rng.uniform(*self.config.warmup_s)) / DT_S))
        n_fast = max(n_warm - self.config.history_frames, 0)
        if n_fast:
            known = set(self.book.static)
            self.sim.fast_forward(round(self.sim.time_s + n_fast * DT_S, 6))
            self.book.static.update(self.sim.known_agents())
            self._reckless(sorted(set(self.book.static) - known), rng)
        for _ in range(n_warm - n_fast):
            self._observe_traffic(self.sim.step(), rng)

    def _insert_egos(self, rng: np.random.Generator, routes: dict) -> None:
        arms = [int(a) for a in rng.permutation(self.road.origin_arms)]
        lo, hi = self.config.start_before_entry_m
        inserted: list[EgoSlot] = []

        def on_frame(frame: FrameState) -> None:
            self._observe_traffic(frame, rng)
            for s in inserted:
                s.ego.update(self.sim, frame)

        for i, a in enumerate(self.possible_agents):
            s = self.slots[a]
            arm = arms[i % len(arms)]
            back = SAME_ARM_OFFSET_M * (i // len(arms))
            route = None
            if a in routes:
                o, d = routes[a]
                match = [r for r in self.road.routes if (r.origin_arm, r.dest_arm) == (o, d)]
                if not match:
                    known = [(r.origin_arm, r.dest_arm) for r in self.road.routes]
                    raise ValueError(f"routes[{a!r}]={(o, d)!r}: not a route; routes: {known}")
                route, back = (
                    match[0],
                    SAME_ARM_OFFSET_M * sum(1 for p in inserted if p.ego.route.origin_arm == o),
                )
            else:
                cand = self.road.routes_from(arm)
                route = cand[int(rng.integers(len(cand)))]
            s.ego.config = IntersectionConfig.coerce(
                self.config, start_before_entry_m=(lo + back, hi + back)
            )
            s.ego.insert(self.sim, rng, on_frame, manual=False, route=route)
            inserted.append(s)
        for s in inserted:
            s.ego.take_control(self.sim)
            s.history.ego[-1] = s.ego_pose()

    def _observe_traffic(self, frame: FrameState, rng: np.random.Generator) -> None:
        self.book.update(frame)
        self._reckless([st.agent_id for st in frame.departed], rng)
        self._last_frame = frame
        for vid, road in zip(frame.ids, frame.road_ids, strict=True):
            if road.startswith(self.junction_prefix) and vid not in self.entry_time:
                self.entry_time[vid] = frame.time_s
        for s in self.slots.values():
            if not s.done or not self._running:  # finished egos see no more
                s.see(frame)

    def _reckless(self, ids: list[str], rng: np.random.Generator) -> None:
        share = self.config.reckless_share
        if not share:
            return
        egos = {s.ego.vid for s in self.slots.values()}
        for vid in ids:
            st = self.book.static.get(vid)
            if st is not None and not st.is_person and vid not in egos and rng.random() < share:
                for k, v in RECKLESS_PARAMS.items():
                    self.sim.api.vehicle.setParameter(vid, k, v)

    def _note_entry(self, vid: str, road: str) -> None:
        if road.startswith(self.junction_prefix) and vid not in self.entry_time:
            self.entry_time[vid] = self.sim.time_s

    def _ego_step(self, s: EgoSlot, frame: FrameState) -> str:
        if not s.ego.update(self.sim, frame):
            s.history.ego[-1] = None
            s.episode.termination = "ego_lost"
            return "ego_lost"
        s.history.ego[-1] = s.ego_pose()
        self._note_entry(s.ego.vid, s.ego.state.road_id)
        collided = s.record_collisions(frame)
        offroad = s.offroad_m()
        s.log_step(offroad)
        reason = ""
        if collided:
            reason = "collision"
        elif offroad > self.config.offroad_terminate_m:
            reason = "offroad"
        elif s.ego.s_m >= s.ego.goal_s_m:
            reason = "arrived"
            s.episode.arrival_time_s = round(self.sim.time_s - self._t0, 6)
        if reason:
            s.episode.termination = reason
        return reason

    def _time_up(self) -> bool:
        return self.sim.time_s - self._t0 >= self.config.time_limit_s - 1e-6

    def _reward(self, s: EgoSlot, progress_delta_m: float, termination: str) -> float:
        c = self.config
        r = c.progress_reward_per_m * progress_delta_m
        if termination == "arrived":
            r += c.arrived_reward
        elif termination in ("collision", "offroad"):
            r += c.collision_reward
        if c.jerk_penalty and s.ego.state is not None:
            r -= c.jerk_penalty * abs(s.ego.state.jerk_mps3) * c.dt_s
        return float(r)

    def _remove(self, s: EgoSlot) -> None:
        if self.sim is None:
            return
        try:
            if s.ego.vid in self.sim.api.vehicle.getIDList():
                self.sim.api.vehicle.unsubscribe(s.ego.vid)
                self.sim.api.vehicle.remove(s.ego.vid)
        except Exception as exc:  # noqa: BLE001 - the vehicle may be gone already
            log.debug("could not remove %s: %s", s.ego.vid, exc)

    def _info(self, s: EgoSlot, termination: str) -> dict:
        st = s.ego.state
        return {
            "time_s": round(self.sim.time_s - self._t0, 6) if self.sim else 0.0,
            "speed_mps": st.speed_mps,
            "progress_m": s.ego.progress_m,
            "route": (s.ego.route.origin_arm, s.ego.route.dest_arm),
            "termination": termination,
            "collision": bool(s.episode.collisions),
            "agent_ids": s.observed_ids,
        }

    def _close_sim(self) -> None:
        sim, self.sim = self.sim, None
        if sim is not None:
            sim.close()

    def __del__(self) -> None:
        try:
            self._close_sim()
        except Exception:  # noqa: BLE001
            pass


def parallel_env(config: IntersectionConfig | dict | None = None, num_egos: int = 2, **kw):
    """PettingZoo-style constructor: ``parallel_env(config, num_egos=N)``."""
    return MultiEgoIntersectionEnv(config, num_egos=num_egos, **kw)
