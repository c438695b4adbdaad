"""The ``Predictor`` API the closed-loop envs use: scene history -> K futures per agent.

A predictor takes a :class:`sim.sample.SceneSample` (only its history is read:
``bev``, ``static_map``, ``past_xy_m``, ``past_valid``; the future fields may be
empty) and returns a :class:`Prediction` for *every* agent row of the sample,
with ``valid`` telling which rows were predicted (those observed at t0).

Implementations: :class:`DrogonPredictor` (a trained checkpoint; Stage 1 once
per scene, all agents and samples in one decode) and :class:`ConstVelPredictor`.
:data:`PREDICTORS` maps names to classes; :func:`make_predictor` builds one.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np
import torch

from sim.conventions import DT_S, NUM_ZONES, transform_points
from sim.sample import SceneSample


@dataclass(frozen=True)
class Prediction:
    """K weighted futures per agent of one scene.

    Attributes:
        trajectories_m: ``(N, K, delta, 2)`` float32 positions at t0+1 .. t0+delta,
            metres, in the sample's local frame (zeros where not ``valid``).
        weights: ``(N, K)`` float32 sample probabilities, each row summing to 1.
        intention: ``(N, G)`` float32 intention distribution (uniform when the
            predictor has none).
        valid: ``(N,)`` bool, agents that were predicted.
        dt_s: time between trajectory frames.
    """

    trajectories_m: np.ndarray
    weights: np.ndarray
    intention: np.ndarray
    valid: np.ndarray
    dt_s: float = DT_S

    @property
    def num_samples(self) -> int:
        return int(self.trajectories_m.shape[1])

    def to_world(self, world_from_local: np.ndarray) -> Prediction:
        """The same prediction with trajectories in the world frame (3x3 transform)."""
        xy = transform_points(np.asarray(world_from_local), self.trajectories_m)
        return dataclasses.replace(self, trajectories_m=xy.astype(np.float32))


@runtime_checkable
class Predictor(Protocol):
    """Anything that predicts K futures for the agents of a scene."""

    name: str

    def predict(self, scene: SceneSample, k: int = 20) -> Prediction: ...


def last_velocity_mps(
    past_xy_m: np.ndarray, past_valid: np.ndarray, dt_s: float
) -> tuple[np.ndarray, np.ndarray]:
    """Velocity from the last two valid past positions (divided by their frame gap).

    Returns:
        ``(velocity (N, 2) m/s, last position (N, 2))``; agents with one valid
        position get zero velocity.
    """
    past_xy_m = np.asarray(past_xy_m, np.float64)
    past_valid = np.asarray(past_valid, bool)
    n, tau = past_valid.shape
    idx = np.where(past_valid, np.arange(tau), -1)
    last = idx.max(axis=1)
    prev = np.where(idx < last[:, None], idx, -1).max(axis=1)
    rows = np.arange(n)
    p_last = past_xy_m[rows, np.maximum(last, 0)]
    p_prev = past_xy_m[rows, np.maximum(prev, 0)]
    gap = np.maximum(last - prev, 1)[:, None] * dt_s
    vel = np.where((prev >= 0)[:, None], (p_last - p_prev) / gap, 0.0)
    return vel, p_last


class ConstVelPredictor:
    """Constant velocity from the last observed step (Schoeller et al., as the paper's baseline).

    All K samples are identical copies with weight 1/K (a deterministic
    baseline: its best-of-K equals its single-modal error).

    Args:
        delta: frames to predict.
        dt_s: frame step.
        num_goals: size of the (uniform) intention distribution.
    """

    name = "const-vel"

    def __init__(self, delta: int = 40, dt_s: float = DT_S, num_goals: int = NUM_ZONES) -> None:
        self.delta = delta
        self.dt_s = dt_s
        self.num_goals = num_goals

    def predict(self, scene: SceneSample, k: int = 20) -> Prediction:
        vel, last = last_velocity_mps(scene.past_xy_m, scene.past_valid, self.dt_s)
        pv = np.asarray(scene.past_valid, bool)
        tau = pv.shape[1]
        idx = np.where(pv, np.arange(tau), -1).max(axis=1)
        # time from the last valid observation to each future frame
        steps = (tau - 1 - idx)[:, None] + np.arange(1, self.delta + 1)[None]  # (N, delta)
        traj = last[:, None] + vel[:, None] * (steps[..., None] * self.dt_s)  # (N, delta, 2)
        valid = pv[:, -1]
        traj = np.where(valid[:, None, None], traj, 0.0)
        n = len(valid)
        return Prediction(
            trajectories_m=np.repeat(traj[:, None], k, axis=1).astype(np.float32),
            weights=np.full((n, k), 1.0 / k, np.float32),
            intention=np.full((n, self.num_goals), 1.0 / self.num_goals, np.float32),
            valid=valid,
            dt_s=self.dt_s,
        )


class DrogonPredictor:
    """A trained DROGON model behind the Predictor API.

    Args:
        model: a :class:`drogon.model.Drogon` (put in eval mode).
        mode: ``prob`` (DROGON-Prob-K, default), ``best`` (DROGON-Best-K) or
            ``single`` (z = 0 on the arg-max intention, K copies).
        device: torch device.
        seed: seed of the z samples (each call restarts from it: same scene, same output).
        goal_temperature: ``prob``: the K samples are allotted to the intentions in
            proportion to ``S_g^(1/T)``, their weights staying ``S_g``'s
            (:func:`drogon.sampling.allot_goals`); 1 = the paper's DROGON-Prob-K.
        latent_scale: ``best``/``prob``: z is drawn from ``N(0, s^2 I)`` rather than the
            prior (:meth:`drogon.model.Drogon.predict`); 1 = the paper's.
    """

    name = "drogon"

    def __init__(
        self,
        model,
        mode: str = "prob",
        device: str | torch.device = "cpu",
        seed: int = 0,
        goal_temperature: float = 1.0,
        latent_scale: float = 1.0,
    ) -> None:
        from drogon.sampling import SAMPLING_MODES, check_goal_temperature, check_latent_scale

        if mode not in SAMPLING_MODES:
            raise ValueError(f"unknown sampling mode {mode!r}; known: {list(SAMPLING_MODES)}")
        self.goal_temperature = check_goal_temperature(goal_temperature)
        self.latent_scale = check_latent_scale(latent_scale)
        self.model = model.to(device).eval()
        self.cfg = model.cfg
        self.mode = mode
        self.device = torch.device(device)
        self.seed = seed

    @classmethod
    def from_checkpoint(
        cls,
        path: str | Path,
        mode: str = "prob",
        device: str | torch.device = "cpu",
        seed: int = 0,
        goal_temperature: float = 1.0,
        latent_scale: float = 1.0,
    ) -> DrogonPredictor:
        """Load ``model.safetensors`` (or a run folder holding it)."""
        from drogon.checkpoint import load_model

        model, _ = load_model(path, device)
        return cls(
            model, mode=mode, device=device, seed=seed, goal_temperature=goal_temperature,
            latent_scale=latent_scale,
        )  # fmt: skip

    def _check(self, scene: SceneSample) -> SceneSample:
        cfg = self.cfg
        tau = scene.past_xy_m.shape[1]
        if tau != cfg.tau or scene.bev.shape[0] != cfg.tau:
            raise ValueError(
                f"scene has tau={tau} past frames (bev {scene.bev.shape[0]}), the model needs "
                f"tau={cfg.tau}"
            )
        if scene.bev.shape[-1] != cfg.grid_size_px or scene.bev.shape[-2] != cfg.grid_size_px:
            raise ValueError(
                f"scene raster {scene.bev.shape[-2:]} differs from the model's "
                f"{cfg.grid_size_px}x{cfg.grid_size_px}"
            )
        n = scene.num_agents
        if scene.future_xy_m.shape != (n, cfg.delta, 2):
            scene = dataclasses.replace(
                scene,
                future_xy_m=np.zeros((n, cfg.delta, 2), np.float32),
                future_valid=np.zeros((n, cfg.delta), bool),
            )
        return scene

    def predict(self, scene: SceneSample, k: int = 20) -> Prediction:
        return self.predict_many([scene], k)[0]

    def predict_many(
        self, scenes: Sequence[SceneSample], k: int = 20, mode: str | None = None
    ) -> list[Prediction]:
        """Predict several scenes in one batch (Stage 1 once per scene)."""
        from drogon.batching import collate_scenes

        scenes = [self._check(s) for s in scenes]
        batch = collate_scenes(scenes).to(self.device)
        gen = torch.Generator(device=self.device).manual_seed(self.seed)
        out = self.model.predict(
            batch, k=k, mode=mode or self.mode, generator=gen,
            goal_temperature=self.goal_temperature, latent_scale=self.latent_scale,
        )  # fmt: skip
        traj = out["trajectories_m"].float().cpu().numpy()
        weights = out["weights"].float().cpu().numpy()
        probs = out["intention"].float().cpu().numpy()
        scene_idx, slot = out["scene"].cpu().numpy(), out["slot"].cpu().numpy()
        g, delta = self.cfg.num_goals, self.cfg.delta
        result = []
        for i, s in enumerate(scenes):
            n = s.num_agents
            rows = np.flatnonzero(scene_idx == i)
            t = np.zeros((n, k, delta, 2), np.float32)
            w = np.full((n, k), 1.0 / k, np.float32)
            p = np.full((n, g), 1.0 / g, np.float32)
            valid = np.zeros(n, bool)
            t[slot[rows]] = traj[rows]
            w[slot[rows]] = weights[rows]
            p[slot[rows]] = probs[rows]
            valid[slot[rows]] = True
            result.append(Prediction(t, w, p, valid, self.cfg.dt_s))
        return result


PREDICTORS: dict[str, type] = {"drogon": DrogonPredictor, "const-vel": ConstVelPredictor}
"""name -> predictor class (the envs add an oracle)."""


def make_predictor(name: str, **kwargs) -> Predictor:
    """Build a registered predictor; ``drogon`` needs ``checkpoint=PATH``.

    Raises:
        ValueError: unknown name (the message lists the known ones).
    """
    if name not in PREDICTORS:
        raise ValueError(f"unknown predictor {name!r}; known: {sorted(PREDICTORS)}")
    cls = PREDICTORS[name]
    if cls is DrogonPredictor:
        if "checkpoint" not in kwargs:
            raise ValueError("predictor 'drogon' needs checkpoint=PATH")
        ckpt = kwargs.pop("checkpoint")
        return DrogonPredictor.from_checkpoint(ckpt, **kwargs)
    return cls(**kwargs)
