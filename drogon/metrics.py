"""Trajectory and intention metrics: ADE/FDE at 1-4 s, best-of-K, accuracy, mAP.

Definitions (metres, 10 Hz frames ``t0+1 .. t0+delta``):

* An agent counts at horizon ``h`` seconds when its ground truth is valid at
  frame ``H = round(h / dt_s)``; its ADE@h is the mean error over its valid
  frames ``1..H``, its FDE@h the error at frame ``H``. Tables average over the
  agents that count at each horizon.
* Best-of-K (the paper's multi-modal protocol): per agent, the sample with the
  lowest ADE over the full horizon (all its valid frames) is selected, and its
  ADE/FDE are reported at every horizon.
* Intention accuracy: arg-max of the predicted distribution equals the label.
* mAP: mean over classes that have at least one positive of the average
  precision (area under the precision-recall curve, precision taken at each
  positive's rank: ``AP = sum_n (R_n - R_{n-1}) P_n``).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from sim.conventions import DT_S

HORIZONS_S: tuple[float, ...] = (1.0, 2.0, 3.0, 4.0)
"""Horizons of the paper's tables, seconds."""


def horizon_key(h_s: float) -> str:
    """JSON key of a horizon: ``4.0 -> "4.0"``."""
    return f"{float(h_s):.1f}"


def displacement_errors(pred_xy_m: np.ndarray, true_xy_m: np.ndarray) -> np.ndarray:
    """Euclidean errors ``(N, K, T, 2), (N, T, 2) -> (N, K, T)``."""
    return np.linalg.norm(np.asarray(pred_xy_m) - np.asarray(true_xy_m)[:, None], axis=-1)


def best_of_k(errors: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Index of the sample with the lowest full-horizon ADE: ``(N, K, T), (N, T) -> (N,)``."""
    v = valid[:, None, :].astype(np.float64)
    ade = (errors * v).sum(-1) / np.maximum(v.sum(-1), 1.0)  # (N, K)
    return ade.argmin(-1)


def ade_at(errors: np.ndarray, valid: np.ndarray, frames: int) -> tuple[np.ndarray, np.ndarray]:
    """Per-agent ADE up to ``frames`` and whether the agent counts: ``(N, T) -> (N,), (N,)``."""
    e, v = errors[:, :frames], valid[:, :frames].astype(np.float64)
    counts = valid[:, frames - 1].astype(bool)
    return (e * v).sum(-1) / np.maximum(v.sum(-1), 1.0), counts


def fde_at(errors: np.ndarray, valid: np.ndarray, frames: int) -> tuple[np.ndarray, np.ndarray]:
    """Per-agent FDE at ``frames`` and whether the agent counts."""
    return errors[:, frames - 1], valid[:, frames - 1].astype(bool)


def intention_accuracy(probs: np.ndarray, labels: np.ndarray) -> float:
    """Share of labelled agents (label >= 0) whose arg-max matches (NaN if none)."""
    ok = labels >= 0
    if not ok.any():
        return float("nan")
    return float((probs[ok].argmax(-1) == labels[ok]).mean())


def average_precision(scores: np.ndarray, positive: np.ndarray) -> float:
    """AP of one class (NaN without positives); ties are broken by input order."""
    positive = positive.astype(bool)
    if not positive.any():
        return float("nan")
    order = np.argsort(-scores, kind="stable")
    hits = positive[order].astype(np.float64)
    tp = np.cumsum(hits)
    precision = tp / np.arange(1, len(hits) + 1)
    return float((precision * hits).sum() / hits.sum())


def intention_map(probs: np.ndarray, labels: np.ndarray) -> float:
    """Mean AP over classes with at least one positive among labelled agents."""
    ok = labels >= 0
    if not ok.any():
        return float("nan")
    p, y = probs[ok], labels[ok]
    aps = [average_precision(p[:, g], y == g) for g in range(p.shape[1]) if (y == g).any()]
    return float(np.mean(aps))


METRICS: dict[str, Callable[..., object]] = {
    "ade": ade_at,
    "fde": fde_at,
    "intention_accuracy": intention_accuracy,
    "intention_map": intention_map,
}
"""name -> metric function."""


def get_metric(name: str) -> Callable[..., object]:
    if name not in METRICS:
        raise ValueError(f"unknown metric {name!r}; known: {sorted(METRICS)}")
    return METRICS[name]


class TrajectoryAccumulator:
    """Collects ADE/FDE sums over batches for one method.

    Args:
        dt_s: frame step of the trajectories.
        horizons_s: horizons to report.
    """

    def __init__(self, dt_s: float = DT_S, horizons_s: tuple[float, ...] = HORIZONS_S) -> None:
        self.dt_s = dt_s
        self.horizons_s = horizons_s
        self.sums = {h: np.zeros(2) for h in horizons_s}  # ade, fde
        self.counts = {h: 0 for h in horizons_s}
        self.probs: list[np.ndarray] = []
        self.labels: list[np.ndarray] = []

    def add(
        self,
        pred_xy_m: np.ndarray,
        true_xy_m: np.ndarray,
        valid: np.ndarray,
        intention: np.ndarray | None = None,
        labels: np.ndarray | None = None,
    ) -> None:
        """Add agents: ``pred (N, K, T, 2)`` or ``(N, T, 2)``, ``true (N, T, 2)``, ``valid (N, T)``."""
        pred = np.asarray(pred_xy_m, np.float64)
        if pred.ndim == 3:
            pred = pred[:, None]
        valid = np.asarray(valid, bool)
        err = displacement_errors(pred, true_xy_m)  # (N, K, T)
        pick = best_of_k(err, valid)
        e = err[np.arange(len(pick)), pick]  # (N, T)
        t = valid.shape[1]
        for h in self.horizons_s:
            frames = int(round(h / self.dt_s))
            if frames < 1 or frames > t:
                continue
            ade, ok = ade_at(e, valid, frames)
            fde, _ = fde_at(e, valid, frames)
            self.sums[h] += [ade[ok].sum(), fde[ok].sum()]
            self.counts[h] += int(ok.sum())
        if intention is not None and labels is not None:
            self.probs.append(np.asarray(intention, np.float64))
            self.labels.append(np.asarray(labels, np.int64))

    def result(self) -> dict:
        """``{"ade_m": {"1.0": ..}, "fde_m": {..}, "num_agents": {..}, intention_*}`` (None = n/a)."""
        ade, fde, num = {}, {}, {}
        for h in self.horizons_s:
            key = horizon_key(h)
            n = self.counts[h]
            ade[key] = float(self.sums[h][0] / n) if n else None
            fde[key] = float(self.sums[h][1] / n) if n else None
            num[key] = n
        out: dict = {"ade_m": ade, "fde_m": fde, "num_agents": num}
        if self.probs:
            p, y = np.concatenate(self.probs), np.concatenate(self.labels)
            acc, mean_ap = intention_accuracy(p, y), intention_map(p, y)
            out["intention_accuracy"] = None if np.isnan(acc) else acc
            out["intention_map"] = None if np.isnan(mean_ap) else mean_ap
        else:
            out["intention_accuracy"] = None
            out["intention_map"] = None
        return out
