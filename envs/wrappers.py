"""Wrappers that put predictions in front of the planner.

:class:`PredictionObservation` asks a predictor (:mod:`envs.predictors`) for the
futures of the observed agents every ``1 / replan_hz`` simulated seconds and adds
them to the ``Dict`` observation. Rows line up with the ``agents`` rows of the
kinematics observation (row i of ``pred_xy`` is the agent in row i of
``agents``). Between replans the last prediction is re-indexed to the current
time (its first entries dropped, the tail marked invalid); agents that entered
the view since the last replan have invalid rows.

Added keys (float32):

=============== ============ ==================================================
key             shape        contents
=============== ============ ==================================================
pred_xy         (N, K, T, 2) future centres at now + 0.1 s .. now + T * 0.1 s;
                             ego frame at the observation time (``frame="ego"``,
                             x forward, y left) or world frame (``frame="world"``),
                             metres
pred_valid      (N, T)       1 where the entry is a prediction, else 0
pred_weights    (N, K)       sample probabilities (rows sum to 1; uniform if invalid)
pred_intention  (N, 5)       zone distribution relative to the ego (0 middle,
                             1 = the ego's approach arm, then clockwise)
pred_age_s      (1,)         seconds since the prediction was made
=============== ============ ==================================================
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from envs.geometry import apply
from envs.predictors import EnvPredictor, WorldPrediction, make_env_predictor
from sim.conventions import DT_S, NUM_ZONES

FRAMES = ("ego", "world")


class WrapperArgumentError(ValueError):
    """A wrapper argument is invalid; the message names it."""


class PredictionObservation(gym.Wrapper):
    """Add a predictor's output to the observation at a replanning rate.

    Args:
        env: a drogon_sim env (or a wrapper around one) with the ``kinematics`` observation.
        predictor: a registered name (``none``, ``const-vel``, ``oracle``, ``drogon``)
            or an :class:`envs.predictors.EnvPredictor`.
        replan_hz: predictions per simulated second (> 0, at most 10).
        num_samples: K.
        horizon_steps: T, 10 Hz steps ahead (1..100).
        frame: ``"ego"`` or ``"world"`` for ``pred_xy``.
        predictor_kwargs: passed to the predictor's builder.
    """

    def __init__(
        self,
        env: gym.Env,
        predictor: str | EnvPredictor = "const-vel",
        replan_hz: float = 2.0,
        num_samples: int = 6,
        horizon_steps: int = 40,
        frame: str = "ego",
        predictor_kwargs: dict | None = None,
    ) -> None:
        super().__init__(env)
        if (
            not isinstance(replan_hz, int | float)
            or not math.isfinite(replan_hz)
            or not 0 < replan_hz <= 10
        ):
            raise WrapperArgumentError(f"replan_hz={replan_hz!r}: expected a number in (0, 10]")
        if not isinstance(num_samples, int) or num_samples < 1:
            raise WrapperArgumentError(f"num_samples={num_samples!r}: expected an integer >= 1")
        if not isinstance(horizon_steps, int) or not 1 <= horizon_steps <= 100:
            raise WrapperArgumentError(
                f"horizon_steps={horizon_steps!r}: expected an integer in 1..100"
            )
        if frame not in FRAMES:
            raise WrapperArgumentError(f"frame={frame!r}: expected one of {FRAMES}")
        base = env.observation_space
        if not isinstance(base, spaces.Dict) or "agents" not in base.spaces:
            raise WrapperArgumentError(
                "PredictionObservation needs an env with the 'kinematics' observation (Dict with 'agents')"
            )
        self.predictor = (
            make_env_predictor(predictor, **(predictor_kwargs or {}))
            if isinstance(predictor, str)
            else predictor
        )
        if not hasattr(self.predictor, "predict"):
            raise WrapperArgumentError(f"predictor {predictor!r} has no predict() method")
        self.replan_hz = float(replan_hz)
        self.num_samples = num_samples
        self.horizon_steps = horizon_steps
        self.frame = frame
        n = base.spaces["agents"].shape[0]
        k, t = num_samples, horizon_steps
        box = lambda *shape: spaces.Box(-np.inf, np.inf, shape=shape, dtype=np.float32)  # noqa: E731
        self.observation_space = spaces.Dict(
            {
                **base.spaces,
                "pred_xy": box(n, k, t, 2),
                "pred_valid": spaces.Box(0.0, 1.0, shape=(n, t), dtype=np.float32),
                "pred_weights": spaces.Box(0.0, 1.0, shape=(n, k), dtype=np.float32),
                "pred_intention": spaces.Box(0.0, 1.0, shape=(n, NUM_ZONES), dtype=np.float32),
                "pred_age_s": spaces.Box(0.0, np.inf, shape=(1,), dtype=np.float32),
            }
        )
        self._n = n
        self._last: WorldPrediction | None = None
        self._rows_key: tuple | None = None
        self._pred_rows: tuple = (None, {})
        self._rows_val: tuple[np.ndarray, np.ndarray] = (np.zeros(0, np.int64),) * 2
        self.replans = 0

    # ------------------------------------------------------------------ gym API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        self._last = None
        return self._augment(obs), info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        if terminated or truncated:  # no more decisions: keep the last prediction
            return self._augment(obs, replan=False), reward, terminated, truncated, info
        return self._augment(obs), reward, terminated, truncated, info

    def close(self):
        close = getattr(self.predictor, "close", None)
        if close is not None:  # e.g. the oracle's shadow simulation
            close()
        return super().close()

    # ------------------------------------------------------------------ predictions
    def _due(self, now_s: float) -> bool:
        if self._last is None:
            return True
        return now_s - self._last.time_s >= 1.0 / self.replan_hz - 1e-6

    def _rows(self, pred: WorldPrediction, ids: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray]:
        """Observation rows ``rr`` of the agents ``ids`` that ``pred`` holds a valid
        prediction for, and their rows ``ii`` in ``pred`` (kept while neither changes)."""
        key = self._rows_key
        if key is not None and key[0] is pred and key[1] == ids:
            return self._rows_val
        if self._pred_rows[0] is not pred:  # pred's valid rows by agent id
            valid = pred.valid.tolist()
            every = {v: i for i, v in enumerate(pred.agent_ids)}
            rows = {v: i for v, i in every.items() if valid[i]}
            self._pred_rows = (pred, rows)
        row = self._pred_rows[1]
        pairs = [(r, row[vid]) for r, vid in enumerate(ids) if vid in row]
        rr = np.fromiter((a for a, _ in pairs), np.int64, len(pairs))
        ii = np.fromiter((b for _, b in pairs), np.int64, len(pairs))
        self._rows_key, self._rows_val = (pred, ids), (rr, ii)
        return rr, ii

    def _augment(self, obs: dict, replan: bool = True) -> dict:
        u = self.env.unwrapped
        now = u.sim.time_s if u.sim is not None else 0.0
        ids = tuple(u.observed_ids)
        if replan and (self._due(now) or self._last is None):
            self._last = self.predictor.predict(u, ids, self.num_samples, self.horizon_steps)
            self.replans += 1
            u.render_overlays["prediction"] = self._last
        pred = self._last
        n, k, t = self._n, self.num_samples, self.horizon_steps
        xy = np.zeros((n, k, t, 2), np.float32)
        valid = np.zeros((n, t), np.float32)
        weights = np.full((n, k), 1.0 / k, np.float32)
        intention = np.full((n, NUM_ZONES), 1.0 / NUM_ZONES, np.float32)
        age = 0.0
        if pred is not None:
            age = max(now - pred.time_s, 0.0)
            shift = int(round(age / DT_S))
            rr, ii = self._rows(pred, ids[:n])
            if len(rr) and shift < t:
                seg = pred.xy_m[ii, :, shift:]  # (M, K, T - shift, 2)
                if self.frame == "ego":
                    seg = apply(u._last_view.local_from_world, seg)
                xy[rr, :, : t - shift] = seg
                valid[rr, : t - shift] = 1.0
                weights[rr] = pred.weights[ii]
                intention[rr] = pred.intention[ii]
        return {
            **obs,
            "pred_xy": xy,
            "pred_valid": valid,
            "pred_weights": weights,
            "pred_intention": intention,
            "pred_age_s": np.array([age], np.float32),
        }


def with_predictions(
    env: gym.Env, predictor: str | EnvPredictor = "const-vel", **kwargs
) -> gym.Env:
    """``PredictionObservation(env, predictor, **kwargs)`` (a shorthand)."""
    return PredictionObservation(env, predictor, **kwargs)
