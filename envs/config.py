"""The closed-loop environment's configuration (one frozen dataclass, strict loading)."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from scenarios.dictio import check_fields

SUMO_BACKENDS = ("auto", "libsumo", "traci")
"""Values of ``sumo_backend`` (the same as :data:`sim.runner.BACKENDS`)."""


class ConfigError(ValueError):
    """A configuration value or key is invalid; the message names it."""


def _pair(name: str, v: tuple[float, float], lo: float = -math.inf) -> None:
    if len(v) != 2 or not (lo <= v[0] <= v[1]) or not all(math.isfinite(x) for x in v):
        raise ConfigError(
            f"{name}={v!r}: expected a finite (low, high) pair with {lo} <= low <= high"
        )


@dataclass(frozen=True)
class IntersectionConfig:
    """Configuration of :class:`envs.intersection_env.IntersectionEnv`.

    Attributes:
        scenario: a preset name (``drogon-sim scenario list``), ``random:SEED`` (a
            sampled spec) or a built/imported scenario folder (``scenario.json``).
        cache_dir: where presets and sampled specs are built (default:
            ``$DROGON_SIM_CACHE`` or ``~/.cache/drogon-sim/scenarios``).
        action: action type name (:data:`envs.actions.ACTION_TYPES`).
        observation: observation type names (:data:`envs.observations.OBSERVATION_TYPES`);
            their keys are merged into one ``Dict`` observation.
        max_agents: N, the rows of the agents table (nearest first).
        obs_range_m: agents farther than this from the ego are not observed.
        path_points: points of the route-ahead polyline in the observation.
        path_spacing_m: arc-length step between those points.
        time_limit_s: simulated seconds after the ego's insertion before truncation.
        policy_period_steps: SUMO steps (0.1 s) per env step (1 = 10 Hz decisions).
        warmup_s: range the warm-up time is drawn from (traffic fills the net first).
        start_before_entry_m: range of the ego's start distance before the junction.
        start_speed_frac: range of the ego's start speed as a fraction of the speed limit.
        goal_after_exit_m: the ego arrives this far past the junction's exit.
        ego_origin_arm: fix the origin arm (absolute zone 1..n); None draws it.
        ego_dest_arm: fix the destination arm; None draws it.
        reckless_share: extra share of other drivers made to ignore right of way at
            departure (on top of the scenario's own); None adds none.
        offroad_terminate_m: terminate when a corner of the ego box is farther than
            this outside the drivable area.
        accel_range_mps2: (min, max) longitudinal acceleration; actions are clipped to it.
        target_speeds_mps: speeds of the discrete ``target_speed`` action.
        speed_gain_per_s: proportional gain of the target-speed controller (1/s).
        steer_max_rad: steering-angle bound of the ``acceleration_steering`` action.
        ego_length_m, ego_width_m: the ego's size.
        ego_max_speed_mps: the ego's top speed.
        history_frames: frames (10 Hz) of agent history kept for predictors.
        bev_size_px, bev_res_m: BEV grid for the ``bev`` observation.
        collision_reward, arrived_reward, progress_reward_per_m, jerk_penalty:
            reward terms (see the env docstring).
        gui: run ``sumo-gui`` through traci instead of libsumo.
        sumo_backend: ``"auto"`` (libsumo for the first env of a process, a
            labelled traci connection for every further one), ``"libsumo"``
            (refuse a second env in the process) or ``"traci"``
            (:data:`sim.runner.BACKENDS`).
        normalize_actions: continuous actions are in [-1, 1] (0 = no acceleration,
            no steering; -1 and 1 map to the bounds) instead of SI units.
        reuse_traffic: an unseeded ``reset()`` keeps the running simulation (the
            old ego is removed, a few seconds of traffic pass, a new ego is
            inserted) instead of restarting SUMO; a seeded reset always restarts.
    """

    scenario: str = "urban-4way-signal"
    cache_dir: str | None = None
    action: str = "acceleration"
    observation: tuple[str, ...] = ("kinematics",)
    max_agents: int = 16
    obs_range_m: float = 60.0
    path_points: int = 32
    path_spacing_m: float = 2.5
    time_limit_s: float = 30.0
    policy_period_steps: int = 1
    warmup_s: tuple[float, float] = (20.0, 40.0)
    start_before_entry_m: tuple[float, float] = (30.0, 60.0)
    start_speed_frac: tuple[float, float] = (0.5, 1.0)
    goal_after_exit_m: float = 30.0
    ego_origin_arm: int | None = None
    ego_dest_arm: int | None = None
    reckless_share: float | None = None
    offroad_terminate_m: float = 1.0
    accel_range_mps2: tuple[float, float] = (-8.0, 3.0)
    target_speeds_mps: tuple[float, ...] = (0.0, 4.5, 9.0)
    speed_gain_per_s: float = 1.5
    steer_max_rad: float = 0.5
    ego_length_m: float = 4.5
    ego_width_m: float = 1.8
    ego_max_speed_mps: float = 25.0
    history_frames: int = 10
    bev_size_px: int = 160
    bev_res_m: float = 0.5
    collision_reward: float = -5.0
    arrived_reward: float = 1.0
    progress_reward_per_m: float = 0.01
    jerk_penalty: float = 0.0
    gui: bool = False
    sumo_backend: str = "auto"
    normalize_actions: bool = False
    reuse_traffic: bool = True

    def __post_init__(self) -> None:
        if not self.scenario:
            raise ConfigError("scenario must name a preset, random:SEED or a folder")
        for name in (
            "max_agents",
            "path_points",
            "policy_period_steps",
            "history_frames",
            "bev_size_px",
        ):
            v = getattr(self, name)
            if not isinstance(v, int) or v < 1:
                raise ConfigError(f"{name}={v!r}: expected an integer >= 1")
        for name in (
            "obs_range_m",
            "path_spacing_m",
            "time_limit_s",
            "goal_after_exit_m",
            "offroad_terminate_m",
            "speed_gain_per_s",
            "steer_max_rad",
            "ego_length_m",
            "ego_width_m",
            "ego_max_speed_mps",
            "bev_res_m",
        ):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise ConfigError(f"{name}={v!r}: expected a finite number > 0")
        _pair("warmup_s", self.warmup_s, 0.0)
        _pair("start_before_entry_m", self.start_before_entry_m, 5.0)
        _pair("start_speed_frac", self.start_speed_frac, 0.0)
        _pair("accel_range_mps2", self.accel_range_mps2)
        if not (self.accel_range_mps2[0] < 0 < self.accel_range_mps2[1]):
            raise ConfigError(f"accel_range_mps2={self.accel_range_mps2!r}: expected min < 0 < max")
        if not self.target_speeds_mps or any(v < 0 for v in self.target_speeds_mps):
            raise ConfigError(f"target_speeds_mps={self.target_speeds_mps!r}: expected speeds >= 0")
        if not self.observation:
            raise ConfigError("observation must name at least one observation type")
        if self.reckless_share is not None and not 0.0 <= self.reckless_share <= 1.0:
            raise ConfigError(f"reckless_share={self.reckless_share!r}: expected 0..1 or None")
        if self.sumo_backend not in SUMO_BACKENDS:
            raise ConfigError(
                f"sumo_backend={self.sumo_backend!r}: expected one of {list(SUMO_BACKENDS)}"
            )
        for name in ("ego_origin_arm", "ego_dest_arm"):
            v = getattr(self, name)
            if v is not None and (not isinstance(v, int) or v < 1):
                raise ConfigError(f"{name}={v!r}: expected an arm zone >= 1 or None")

    @property
    def dt_s(self) -> float:
        """Simulated seconds per env step."""
        return 0.1 * self.policy_period_steps

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @staticmethod
    def from_dict(
        d: dict[str, Any] | None = None, *, where: str | None = None, **overrides: Any
    ) -> IntersectionConfig:
        """Build a config from a dict plus keyword overrides.

        ``where`` (e.g. ``"--env-config"``) says where ``d`` came from, for the message.

        Raises:
            ConfigError: an unknown key (the message lists the known ones) or a bad value.
        """
        merged = {**(d or {}), **overrides}
        check_fields(IntersectionConfig, merged, "config key(s)", where, ConfigError)
        out = {}
        for k, v in merged.items():
            out[k] = tuple(v) if isinstance(v, list) else v
        if isinstance(out.get("observation"), str):
            out["observation"] = tuple(
                s.strip() for s in out["observation"].split("+") if s.strip()
            )
        return IntersectionConfig(**out)

    @staticmethod
    def coerce(
        config: IntersectionConfig | dict[str, Any] | None, **overrides: Any
    ) -> IntersectionConfig:
        """A config from an instance, a dict or None, with keyword overrides."""
        if isinstance(config, IntersectionConfig):
            return (
                IntersectionConfig.from_dict(config.to_dict(), **overrides) if overrides else config
            )
        if config is not None and not isinstance(config, dict):
            raise ConfigError(
                f"config must be an IntersectionConfig or a dict, got {type(config).__name__}"
            )
        return IntersectionConfig.from_dict(config, **overrides)
