"""Planners: policies from the env's ``Dict`` observation to an acceleration (a registry).

Every planner is a gymnasium-style policy: ``reset()`` at the start of an episode
and ``act(obs) -> action`` (``Box(1,)`` acceleration, m/s^2), reading only the
observation (ego frame), so the same planner runs on SUMO and on highway-env.

* ``idm`` (:class:`IdmPlanner`): prediction-blind Intelligent Driver Model along
  the route. Its leader is the nearest agent whose centre lies within
  :data:`LANE_HALF_WIDTH_M` of the path ahead and that moves along it; a red (or
  yellow) signal ahead is a standing leader at the stop line. It does not look at
  crossing traffic, so it does not yield.
* ``prediction`` (:class:`PredictionAwarePlanner`): scores constant-acceleration
  speed profiles (``-6 .. +2 m/s^2`` by default) over the prediction horizon
  against the predicted futures: a profile's risk is the probability, under the
  predictor's sample weights, that some agent comes within the safety margin of
  the ego; it takes the fastest profile with risk <= ``max_risk`` (capped by
  IDM's acceleration, so it also follows its leader and the speed limit), else
  the least risky one. Agents without a valid prediction are assumed to keep
  their current velocity.
* ``policy`` (:class:`ModelPolicy`): a trained model with ``predict(obs,
  deterministic=True)`` (stable-baselines3), e.g. PPO trained on the env.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from envs.observations import AGENT_FEATURES, EGO_FEATURES

_E = {k: i for i, k in enumerate(EGO_FEATURES)}
_A = {k: i for i, k in enumerate(AGENT_FEATURES)}
LANE_HALF_WIDTH_M = 1.8
"""An agent this close to the path ahead (laterally) is in the ego's lane (m)."""
SAME_DIRECTION_COS = math.cos(math.radians(45.0))
"""Agents heading within 45 deg of the path's direction count as leaders."""


# ---------------------------------------------------------------------- path helpers
def path_arclength(path: np.ndarray) -> np.ndarray:
    """``(M, 2)`` polyline -> ``(M,)`` arc length from its first point."""
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])


def along_path(path: np.ndarray, s: np.ndarray, s_m: np.ndarray) -> np.ndarray:
    """Points at arc lengths ``s_m`` (``(...)`` -> ``(..., 2)``), straight past the end."""
    i = np.clip(np.searchsorted(s, s_m, side="right") - 1, 0, len(s) - 2)
    seg = np.maximum(s[i + 1] - s[i], 1e-9)
    t = (s_m - s[i]) / seg
    return path[i] + t[..., None] * (path[i + 1] - path[i])


def project_on_path(
    path: np.ndarray, s: np.ndarray, xy: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Project ``(A, 2)`` points: arc length ``(A,)``, lateral distance ``(A,)`` and the
    path's unit tangent there ``(A, 2)``."""
    a, d = path[:-1], np.diff(path, axis=0)  # (S, 2)
    ll = np.maximum(np.einsum("sk,sk->s", d, d), 1e-12)
    rel = xy[:, None, :] - a[None]  # (A, S, 2)
    t = np.clip(np.einsum("ask,sk->as", rel, d) / ll, 0.0, 1.0)
    foot = a[None] + t[..., None] * d[None]
    dist = np.linalg.norm(xy[:, None, :] - foot, axis=-1)  # (A, S)
    k = np.argmin(dist, axis=1)
    rows = np.arange(len(xy))
    tan = d[k] / np.sqrt(ll[k])[:, None]
    return s[k] + t[rows, k] * np.sqrt(ll[k]), dist[rows, k], tan


# ---------------------------------------------------------------------- IDM
@dataclass(frozen=True)
class IdmParams:
    """Intelligent Driver Model parameters.

    Attributes:
        accel_mps2: maximum acceleration a.
        comfort_decel_mps2: comfortable deceleration b.
        headway_s: desired time headway T.
        min_gap_m: jam distance s0 (bumper to bumper).
        delta: acceleration exponent.
        max_decel_mps2: the output is clipped to ``-max_decel_mps2``.
        speed_limit_factor: desired speed = factor x lane limit.
    """

    accel_mps2: float = 2.0
    comfort_decel_mps2: float = 3.0
    headway_s: float = 1.2
    min_gap_m: float = 2.5
    delta: float = 4.0
    max_decel_mps2: float = 8.0
    speed_limit_factor: float = 1.0


def idm_accel(v: float, v0: float, gap_m: float | None, v_lead: float, p: IdmParams) -> float:
    """IDM acceleration for speed ``v``, desired speed ``v0``, a leader ``gap_m`` ahead
    (bumper to bumper; None = free road) driving at ``v_lead``."""
    free = 1.0 - (v / max(v0, 0.1)) ** p.delta
    if gap_m is None:
        return float(np.clip(p.accel_mps2 * free, -p.max_decel_mps2, p.accel_mps2))
    s_star = p.min_gap_m + max(
        0.0,
        v * p.headway_s + v * (v - v_lead) / (2 * math.sqrt(p.accel_mps2 * p.comfort_decel_mps2)),
    )
    a = p.accel_mps2 * (free - (s_star / max(gap_m, 0.1)) ** 2)
    return float(np.clip(a, -p.max_decel_mps2, p.accel_mps2))


def leader(obs: dict) -> tuple[float | None, float]:
    """The nearest in-lane agent ahead along the path: (gap m bumper to bumper, speed
    along the path m/s); (None, 0) for a free road. A red/yellow signal is a standing
    leader at its stop line."""
    ego, ag, path = obs["ego"], obs["agents"], obs["path"].astype(np.float64)
    s = path_arclength(path)
    gap, v_lead = None, 0.0
    rows = np.flatnonzero(ag[:, _A["present"]] > 0.5)
    if rows.size:
        xy = ag[rows][:, [_A["x_m"], _A["y_m"]]].astype(np.float64)
        sa, lat, tan = project_on_path(path, s, xy)
        head = ag[rows][:, [_A["cos_h"], _A["sin_h"]]].astype(np.float64)
        along = np.einsum("ak,ak->a", head, tan)
        ok = (sa > 0.0) & (lat < LANE_HALF_WIDTH_M) & (along > SAME_DIRECTION_COS) & (sa < s[-1])
        if ok.any():
            j = np.flatnonzero(ok)[np.argmin(sa[ok])]
            half = 0.5 * (ego[_E["length_m"]] + ag[rows[j], _A["length_m"]])
            gap = float(sa[j] - half)
            vel = ag[rows[j], [_A["vx_mps"], _A["vy_mps"]]]
            v_lead = float(max(np.dot(vel, tan[j]), 0.0))
    if ego[_E["signal_state"]] > 0.25:
        g = float(ego[_E["signal_dist_m"]]) - 0.5 * float(ego[_E["length_m"]])
        if g > -1.0 and (gap is None or g < gap):
            gap, v_lead = max(g, 0.1), 0.0
    return gap, v_lead


class Planner:
    """Base class: ``reset()`` then ``act(obs) -> np.ndarray`` of shape (1,)."""

    name = ""
    needs_predictions = False

    def reset(self) -> None:
        pass

    def act(self, obs: dict) -> np.ndarray:
        raise NotImplementedError

    def __call__(self, obs: dict) -> np.ndarray:
        return self.act(obs)


class IdmPlanner(Planner):
    """Prediction-blind IDM follower along the route (see the module docstring)."""

    name = "idm"

    def __init__(self, params: IdmParams | None = None) -> None:
        self.params = params or IdmParams()

    def accel(self, obs: dict) -> float:
        ego = obs["ego"]
        v = float(ego[_E["speed_mps"]])
        v0 = self.params.speed_limit_factor * float(ego[_E["speed_limit_mps"]])
        gap, v_lead = leader(obs)
        return idm_accel(v, v0, gap, v_lead, self.params)

    def act(self, obs: dict) -> np.ndarray:
        return np.array([self.accel(obs)], np.float32)


# ---------------------------------------------------------------------- prediction-aware
@dataclass(frozen=True)
class PredictionPlannerParams:
    """Parameters of :class:`PredictionAwarePlanner`.

    Attributes:
        accels_mps2: candidate constant accelerations.
        horizon_steps: 10 Hz steps scored (<= the prediction horizon).
        safety_margin_m: extra clearance between the ego's and an agent's discs.
        max_risk: highest acceptable collision probability of a profile.
        ignore_behind_m: agents this far behind the ego's centre that drive the
            same way (followers) are not scored.
    """

    accels_mps2: tuple[float, ...] = (-6.0, -4.0, -3.0, -2.0, -1.0, 0.0, 1.0, 2.0)
    horizon_steps: int = 30
    safety_margin_m: float = 1.0
    max_risk: float = 0.1
    ignore_behind_m: float = 2.0


def _disc_offsets(length: np.ndarray) -> np.ndarray:
    return np.asarray(length, np.float64)[..., None] * np.array([-1 / 3, 0.0, 1 / 3])


class PredictionAwarePlanner(Planner):
    """Scores speed profiles against predicted futures (see the module docstring)."""

    name = "prediction"
    needs_predictions = True

    def __init__(
        self, params: PredictionPlannerParams | None = None, idm: IdmParams | None = None
    ) -> None:
        self.params = params or PredictionPlannerParams()
        self.idm = IdmPlanner(idm)
        self.last_risks: dict[float, float] = {}

    def profile_risks(self, obs: dict) -> dict[float, float]:
        """Collision probability of every candidate acceleration."""
        p = self.params
        if "pred_xy" not in obs:
            raise KeyError(
                "the prediction planner needs predictions: wrap the env in PredictionObservation"
            )
        ego, ag = obs["ego"], obs["agents"]
        path = obs["path"].astype(np.float64)
        s_path = path_arclength(path)
        n, k, t_pred, _ = obs["pred_xy"].shape
        t_n = min(p.horizon_steps, t_pred)
        times = 0.1 * np.arange(1, t_n + 1)  # (T,)
        accs = np.asarray(p.accels_mps2, np.float64)  # (C,)
        risks = dict.fromkeys((float(a) for a in accs), 0.0)
        v = float(ego[_E["speed_mps"]])
        e_len, e_wid = float(ego[_E["length_m"]]), float(ego[_E["width_m"]])
        e_r = math.hypot(e_len / 6.0, e_wid / 2.0)
        # The ego's candidate centres along the path: (C, T) arc lengths, no reversing.
        t_stop = np.where(accs < 0, v / np.maximum(-accs, 1e-9), np.inf)
        tt = np.minimum(times[None], t_stop[:, None])
        st = v * tt + 0.5 * accs[:, None] * tt**2  # (C, T)
        e_xy = along_path(path, s_path, st)  # (C, T, 2)
        e_next = along_path(path, s_path, st + 0.5)
        e_dir = (e_next - e_xy) / np.maximum(
            np.linalg.norm(e_next - e_xy, axis=-1, keepdims=True), 1e-9
        )
        # Agents: drop absent ones and followers (behind, same direction).
        present = ag[:, _A["present"]] > 0.5
        same_dir = ag[:, _A["cos_h"]] > SAME_DIRECTION_COS
        behind = ag[:, _A["x_m"]] < -p.ignore_behind_m
        pos0 = ag[:, [_A["x_m"], _A["y_m"]]].astype(np.float64)
        pred = obs["pred_xy"][:, :, :t_n].astype(np.float64)  # (N, K, T, 2)
        pvalid = obs["pred_valid"][:, :t_n] > 0.5  # (N, T)
        # Agents without a valid prediction keep their current velocity.
        cv = pos0[:, None] + times[None, :, None] * ag[:, None, [_A["vx_mps"], _A["vy_mps"]]]
        fut = np.where(pvalid[:, None, :, None], pred, cv[:, None])  # (N, K, T, 2)
        reach = (
            0.5 * (e_len + ag[:, _A["length_m"]])
            + 0.5 * (e_wid + ag[:, _A["width_m"]])
            + p.safety_margin_m
        )
        lo, hi = e_xy.reshape(-1, 2).min(0), e_xy.reshape(-1, 2).max(0)
        f_lo, f_hi = fut.min(axis=(1, 2)), fut.max(axis=(1, 2))  # (N, 2)
        near = np.all((f_lo <= hi + reach[:, None]) & (f_hi >= lo - reach[:, None]), axis=1)
        sel = np.flatnonzero(present & ~(same_dir & behind) & near)
        if sel.size == 0:
            self.last_risks = risks
            return risks
        fut, w = fut[sel], obs["pred_weights"][sel].astype(np.float64)
        if k > 1 and np.all(np.ptp(fut, axis=1) < 1e-6):  # identical samples: score one
            fut, w = fut[:, :1], w.sum(axis=1, keepdims=True)
        step = np.diff(
            np.concatenate([np.repeat(pos0[sel][:, None, None], fut.shape[1], 1), fut], axis=2),
            axis=2,
        )
        norm = np.linalg.norm(step, axis=-1, keepdims=True)
        h0 = ag[sel][:, None, None, [_A["cos_h"], _A["sin_h"]]]
        f_dir = np.where(norm > 0.05, step / np.maximum(norm, 1e-9), h0)  # (n, K, T, 2)
        a_off = _disc_offsets(ag[sel, _A["length_m"]])  # (n, 3)
        a_r = np.hypot(ag[sel, _A["length_m"]] / 6.0, ag[sel, _A["width_m"]] / 2.0)  # (n,)
        a_disc = (
            fut[..., None, :] + a_off[:, None, None, :, None] * f_dir[..., None, :]
        )  # (n, K, T, 3, 2)
        e_off = _disc_offsets(np.float64(e_len))  # (3,)
        e_disc = (
            e_xy[:, :, None, :] + e_off[None, None, :, None] * e_dir[:, :, None, :]
        )  # (C, T, 3, 2)
        diff = (
            a_disc[None, :, :, :, :, None, :] - e_disc[:, None, None, :, None, :, :]
        )  # (C, n, K, T, 3, 3, 2)
        d2 = np.einsum("...k,...k->...", diff, diff)
        lim = (a_r + e_r + p.safety_margin_m) ** 2  # (n,)
        hit = (d2 < lim[None, :, None, None, None, None]).any(axis=(3, 4, 5))  # (C, n, K)
        p_agent = np.clip(np.einsum("nk,cnk->cn", w, hit.astype(np.float64)), 0.0, 1.0)  # (C, n)
        risk = 1.0 - np.prod(1.0 - p_agent, axis=1)  # (C,)
        risks = {float(a): float(r) for a, r in zip(accs, risk, strict=True)}
        self.last_risks = risks
        return risks

    def act(self, obs: dict) -> np.ndarray:
        a_idm = self.idm.accel(obs)
        risks = self.profile_risks(obs)
        p = self.params
        safe = [a for a, r in risks.items() if r <= p.max_risk]
        if safe:
            a = min(max(safe), a_idm)
        else:
            a = min(min(risks, key=lambda x: (risks[x], x)), a_idm)
        return np.array([a], np.float32)


class ModelPolicy(Planner):
    """A trained policy with ``predict(obs, deterministic=True) -> (action, state)``,
    e.g. a stable-baselines3 model, or a path to a saved SB3 PPO ``.zip``."""

    name = "policy"

    def __init__(self, model=None, path: str | None = None) -> None:
        if model is None:
            if path is None:
                raise ValueError(
                    "ModelPolicy needs a model or path=PATH to a saved stable-baselines3 model"
                )
            from stable_baselines3 import PPO

            model = PPO.load(path, device="cpu")
        self.model = model

    def act(self, obs: dict) -> np.ndarray:
        a, _ = self.model.predict(obs, deterministic=True)
        return np.asarray(a, np.float32).reshape(-1)


PLANNERS: dict[str, Callable[..., Planner]] = {
    IdmPlanner.name: IdmPlanner,
    PredictionAwarePlanner.name: PredictionAwarePlanner,
    ModelPolicy.name: ModelPolicy,
}
"""name -> planner class; add your own with :func:`register_planner`."""


def register_planner(name: str, factory: Callable[..., Planner]) -> None:
    if name in PLANNERS:
        raise ValueError(f"planner {name!r} is already registered")
    PLANNERS[name] = factory


def make_planner(name: str, **kwargs) -> Planner:
    """Build a registered planner.

    Raises:
        KeyError: unknown name (the message lists the known ones).
    """
    if name not in PLANNERS:
        raise KeyError(f"unknown planner {name!r}; known: {sorted(PLANNERS)}")
    return PLANNERS[name](**kwargs)
