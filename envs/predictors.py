"""Predictors as the closed loop uses them (a registry: name -> builder).

An :class:`EnvPredictor` looks at the live env (its agent history, its SUMO
simulation for the oracle) and returns a :class:`WorldPrediction` for a list of
agent ids: K weighted futures per agent at 10 Hz from the current time, in the
**world frame**. The drogon predictors (:mod:`drogon.predictor`) sit behind
adapters here; the oracle is in :mod:`envs.oracle`.

Registered: ``none`` (no predictions), ``const-vel`` (drogon's constant-velocity
baseline), ``oracle`` (SUMO's own futures), ``drogon`` (a trained checkpoint, by
default the shipped ``checkpoints/drogon-small``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np

from sim.conventions import DT_S

NUM_ZONES = 5
"""Size of the intention distribution (G = 5: the middle plus up to four arms)."""
DEFAULT_CHECKPOINT = Path(__file__).resolve().parent.parent / "checkpoints" / "drogon-small"
"""The DROGON checkpoint used when none is given."""


@dataclass(frozen=True)
class WorldPrediction:
    """K weighted futures per agent, from the current step on.

    Attributes:
        agent_ids: ``(N,)`` the agents, in the order asked for.
        xy_m: ``(N, K, T, 2)`` float32 centres at now + 0.1 s .. now + T * 0.1 s,
            world frame, metres (zeros where not valid).
        weights: ``(N, K)`` float32, rows summing to 1.
        intention: ``(N, G)`` float32 distribution over the zones relative to the
            ego (0 = middle, 1 = the ego's approach arm, then clockwise), G = 5.
        valid: ``(N,)`` bool, agents that were predicted.
        time_s: simulation time the prediction was made at.
    """

    agent_ids: tuple[str, ...]
    xy_m: np.ndarray
    weights: np.ndarray
    intention: np.ndarray
    valid: np.ndarray
    time_s: float

    @staticmethod
    def empty(ids: tuple[str, ...], k: int, t: int, time_s: float) -> WorldPrediction:
        n = len(ids)
        return WorldPrediction(
            ids,
            np.zeros((n, k, t, 2), np.float32),
            np.full((n, k), 1.0 / k, np.float32),
            np.full((n, NUM_ZONES), 1.0 / NUM_ZONES, np.float32),
            np.zeros(n, bool),
            time_s,
        )


class EnvPredictor(Protocol):
    """Anything that predicts the env's agents."""

    name: str

    def predict(
        self, env, agent_ids: tuple[str, ...], num_samples: int, horizon_steps: int
    ) -> WorldPrediction: ...


def resample_time(xy: np.ndarray, dt_s: float, horizon_steps: int) -> tuple[np.ndarray, np.ndarray]:
    """Resample ``(..., T_in, 2)`` positions at ``dt_s`` onto the 10 Hz grid.

    Returns:
        ``(..., horizon_steps, 2)`` positions (linear interpolation, constant past the
        last input frame) and ``(horizon_steps,)`` bool, True where covered by the input.
    """
    t_in = dt_s * np.arange(1, xy.shape[-2] + 1)
    t_out = DT_S * np.arange(1, horizon_steps + 1)
    if math.isclose(dt_s, DT_S) and xy.shape[-2] >= horizon_steps:
        return xy[..., :horizon_steps, :], np.ones(horizon_steps, bool)
    flat = xy.reshape(-1, xy.shape[-2], 2)
    out = np.empty((flat.shape[0], horizon_steps, 2), np.float32)
    for c in range(2):
        for i in range(flat.shape[0]):
            out[i, :, c] = np.interp(t_out, t_in, flat[i, :, c])
    return out.reshape(*xy.shape[:-2], horizon_steps, 2), t_out <= t_in[-1] + 1e-9


def pad_intention(p: np.ndarray) -> np.ndarray:
    """Pad or fold an ``(N, G')`` intention distribution to G = :data:`NUM_ZONES`."""
    n, g = p.shape
    if g == NUM_ZONES:
        return p.astype(np.float32)
    out = np.zeros((n, NUM_ZONES), np.float32)
    m = min(g, NUM_ZONES)
    out[:, :m] = p[:, :m]
    s = out.sum(axis=1, keepdims=True)
    return np.where(s > 0, out / np.maximum(s, 1e-12), 1.0 / NUM_ZONES).astype(np.float32)


# ---------------------------------------------------------------------- predictors
class NoPredictor:
    """No predictions: every row invalid (planners fall back to their own assumption)."""

    name = "none"

    def predict(self, env, agent_ids, num_samples, horizon_steps) -> WorldPrediction:
        return WorldPrediction.empty(tuple(agent_ids), num_samples, horizon_steps, env.sim.time_s)


class ConstVelEnvPredictor:
    """drogon's :class:`~drogon.predictor.ConstVelPredictor` on the env's agent history
    (world frame: the local frame of the scene is the world itself)."""

    name = "const-vel"

    def __init__(self, history_frames: int = 5) -> None:
        from drogon.predictor import ConstVelPredictor

        self.history_frames = history_frames
        self._impl = ConstVelPredictor
        self._cache: dict[int, object] = {}

    def predict(self, env, agent_ids, num_samples, horizon_steps) -> WorldPrediction:
        from sim.sample import SceneSample

        ids = tuple(agent_ids)
        if not ids:
            return WorldPrediction.empty(ids, num_samples, horizon_steps, env.sim.time_s)
        tau = min(self.history_frames, env.history.max_frames)
        xy, _, valid = env.history.tracks(list(ids), tau)
        impl = self._cache.setdefault(
            horizon_steps, self._impl(delta=horizon_steps, dt_s=DT_S, num_goals=NUM_ZONES)
        )
        n = len(ids)
        z = np.zeros(0, np.float32)
        scene = SceneSample(
            bev=z,
            static_map=z,
            nondrivable=z,
            past_xy_m=xy.astype(np.float32),
            past_valid=valid,
            future_xy_m=np.zeros((n, 0, 2), np.float32),
            future_valid=np.zeros((n, 0), bool),
            zone=np.zeros(n, np.int64),
            dest_zone=np.full(n, -1, np.int64),
            agent_class=np.zeros(n, np.int64),
            world_from_local=np.eye(3),
            meta={},
        )
        p = impl.predict(scene, k=num_samples)
        return WorldPrediction(
            ids, p.trajectories_m, p.weights, pad_intention(p.intention), p.valid, env.sim.time_s
        )


def _make_none(**_: object) -> NoPredictor:
    return NoPredictor()


def _make_const_vel(**kw: object) -> ConstVelEnvPredictor:
    return ConstVelEnvPredictor(**kw)


def _make_oracle(**kw: object):
    from envs.oracle import OraclePredictor

    return OraclePredictor(**kw)


def _make_drogon(checkpoint: str | Path | None = None, **kw: object):
    from envs.drogon_adapter import DrogonEnvPredictor

    path = Path(checkpoint) if checkpoint else DEFAULT_CHECKPOINT
    if not path.exists():
        raise FileNotFoundError(
            f"DROGON checkpoint {path} does not exist; train one (`drogon-sim train`) or pass "
            "checkpoint=PATH"
        )
    return DrogonEnvPredictor(path, **kw)


ENV_PREDICTORS: dict[str, Callable[..., EnvPredictor]] = {
    "none": _make_none,
    "const-vel": _make_const_vel,
    "oracle": _make_oracle,
    "drogon": _make_drogon,
}
"""name -> builder(**kwargs); add your own with :func:`register_predictor`."""


def register_predictor(name: str, builder: Callable[..., EnvPredictor]) -> None:
    if name in ENV_PREDICTORS:
        raise ValueError(f"predictor {name!r} is already registered")
    ENV_PREDICTORS[name] = builder


def make_env_predictor(name: str, **kwargs: object) -> EnvPredictor:
    """Build a registered predictor.

    Raises:
        KeyError: unknown name (the message lists the known ones).
    """
    if name not in ENV_PREDICTORS:
        raise KeyError(f"unknown predictor {name!r}; known: {sorted(ENV_PREDICTORS)}")
    return ENV_PREDICTORS[name](**kwargs)
