"""What a closed-loop predictor returns: :class:`WorldPrediction` and its helpers.

Both sides of the predictor registry import this module: :mod:`envs.predictors`
(the registry and the simple predictors) and the predictors it builds lazily
(:mod:`envs.oracle`, :mod:`envs.drogon_adapter`), so none of them imports another.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim.conventions import DT_S, NUM_ZONES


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


def const_vel_prediction(
    env, agent_ids, num_samples: int, horizon_steps: int, history_frames: int = 5
) -> WorldPrediction:
    """drogon's :class:`~drogon.predictor.ConstVelPredictor` on the env's agent history
    (the last ``history_frames`` frames; world frame: the scene's local frame is the
    world itself). :class:`envs.predictors.ConstVelEnvPredictor` is this function;
    the DROGON adapter hands agents that leave its grid to it."""
    from envs import fastgeom

    ids = tuple(agent_ids)
    if not ids:
        return WorldPrediction.empty(ids, num_samples, horizon_steps, env.sim.time_s)
    tau = min(history_frames, env.history.max_frames)
    xy, _, valid = env.history.tracks(list(ids), tau)
    n, k = len(ids), num_samples
    # = ConstVelPredictor(horizon_steps).predict(a scene of these tracks), compiled
    traj = fastgeom.const_vel(xy.astype(np.float32), valid, horizon_steps, DT_S, k)
    return WorldPrediction(
        ids,
        traj,
        np.full((n, k), 1.0 / k, np.float32),
        np.full((n, NUM_ZONES), 1.0 / NUM_ZONES, np.float32),
        valid[:, -1].copy(),
        env.sim.time_s,
    )
