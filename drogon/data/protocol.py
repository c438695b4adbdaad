"""The ETH/UCY evaluation protocol: best-of-K minADE/minFDE per pedestrian, per scene.

Every target pedestrian of every window counts once; a scene's figure is the
mean over its test split's pedestrians; the average is the mean of the five
scene figures (not weighted by pedestrian count), as the literature reports.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
from tqdm import tqdm

from drogon.data.ethucy import ETHUCY_SCENES, EthUcyConfig, load_ethucy
from sim.sample import SceneSample

log = logging.getLogger(__name__)

BEST_OF_K = 20
"""Samples per pedestrian in the standard protocol."""

PredictFn = Callable[[SceneSample], np.ndarray]
"""A sample -> ``(N, K, delta, 2)`` (or ``(N, delta, 2)``) predictions in its local frame."""


def const_vel_xy(past_xy_m: np.ndarray, past_valid: np.ndarray, delta: int) -> np.ndarray:
    """Constant velocity from the last observed step.

    The velocity is the difference of the last two valid observed positions
    divided by their step gap; an agent with one valid position stands still.

    Args:
        past_xy_m: ``(N, tau, 2)`` positions, metres, any frame.
        past_valid: ``(N, tau)`` bool.
        delta: future steps to predict.

    Returns:
        ``(N, delta, 2)`` float64 positions at t0+1 .. t0+delta.
    """
    from drogon.predictor import last_velocity_mps

    past_valid = np.asarray(past_valid, bool)
    tau = past_valid.shape[1]
    vel, p_last = last_velocity_mps(past_xy_m, past_valid, dt_s=1.0)  # metres per step
    last = np.where(past_valid, np.arange(tau), -1).max(axis=1)
    # Steps from the last valid observation to t0 + k.
    steps = (tau - 1 - np.maximum(last, 0))[:, None] + np.arange(1, delta + 1)[None]  # (N, delta)
    return p_last[:, None] + vel[:, None] * steps[..., None]


def const_vel_predict(sample: SceneSample) -> np.ndarray:
    """:data:`PredictFn` of the Const-Vel baseline: ``(N, 1, delta, 2)``."""
    delta = sample.future_xy_m.shape[1]
    return const_vel_xy(sample.past_xy_m, sample.past_valid, delta)[:, None]


def min_ade_fde(
    pred_xy_m: np.ndarray, true_xy_m: np.ndarray, valid: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Best-of-K ADE and FDE per agent, each minimised over the K samples on its own.

    Args:
        pred_xy_m: ``(N, K, T, 2)`` predicted positions.
        true_xy_m: ``(N, T, 2)`` ground truth, same frame.
        valid: ``(N, T)`` bool; ADE averages valid steps, FDE uses the last valid one.

    Returns:
        ``(ade (N,), fde (N,))`` float64 metres; NaN-free (agents without a valid
        step get 0 and should be excluded by the caller).
    """
    pred = np.asarray(pred_xy_m, np.float64)
    true = np.asarray(true_xy_m, np.float64)
    if pred.ndim != 4 or pred.shape[0] != true.shape[0] or pred.shape[2:] != true.shape[1:]:
        raise ValueError(
            f"predictions must be (N, K, T, 2) matching truth (N, T, 2); got {pred.shape} vs {true.shape}"
        )
    n, _, t, _ = pred.shape
    valid = np.ones((n, t), bool) if valid is None else np.asarray(valid, bool)
    err = np.linalg.norm(pred - true[:, None], axis=-1)  # (N, K, T)
    cnt = np.maximum(valid.sum(axis=1), 1)[:, None]
    ade = (err * valid[:, None]).sum(axis=-1) / cnt  # (N, K)
    last = np.where(valid, np.arange(t), -1).max(axis=1)
    fde = err[np.arange(n), :, np.maximum(last, 0)]  # (N, K)
    return ade.min(axis=1), fde.min(axis=1)


@dataclass(frozen=True)
class SceneResult:
    """Protocol figures of one scene.

    Attributes:
        scene: scene name (or ``"average"``).
        ade_m: mean best-of-K ADE over pedestrians, metres.
        fde_m: mean best-of-K FDE over pedestrians, metres.
        num_peds: pedestrians (target-windows) evaluated.
        num_windows: windows (SceneSamples) evaluated.
    """

    scene: str
    ade_m: float
    fde_m: float
    num_peds: int
    num_windows: int


def evaluate_samples(
    samples: Sequence[SceneSample],
    predict: PredictFn,
    k: int = BEST_OF_K,
    scene: str = "",
    progress: bool = True,
) -> SceneResult:
    """Best-of-``k`` minADE/minFDE over every target of every sample.

    Raises:
        ValueError: a prediction with more than ``k`` samples or a wrong shape.
    """
    ades, fdes = [], []
    for s in tqdm(samples, desc=f"eval {scene}", disable=not progress, leave=False):
        pred = np.asarray(predict(s))
        if pred.ndim == 3:
            pred = pred[:, None]
        if pred.shape[1] > k:
            raise ValueError(
                f"prediction has {pred.shape[1]} samples per agent; best-of-{k} allows <= {k}"
            )
        ok = s.future_valid.any(axis=1)
        a, f = min_ade_fde(pred, s.future_xy_m, s.future_valid)
        ades.append(a[ok])
        fdes.append(f[ok])
    ade = np.concatenate(ades) if ades else np.zeros(0)
    fde = np.concatenate(fdes) if fdes else np.zeros(0)
    return SceneResult(
        scene,
        float(ade.mean()) if ade.size else float("nan"),
        float(fde.mean()) if fde.size else float("nan"),
        int(ade.size),
        len(samples),
    )


def evaluate_ethucy(
    path: str | Path,
    predict: PredictFn | Callable[[str], PredictFn] = const_vel_predict,
    scenes: Sequence[str] = ETHUCY_SCENES,
    config: EthUcyConfig | None = None,
    k: int = BEST_OF_K,
    per_scene: bool = False,
    progress: bool = True,
) -> list[SceneResult]:
    """Run the leave-one-out protocol on each scene's test split.

    Args:
        path: ETH/UCY ``datasets`` folder (see :func:`drogon.data.ethucy.load_ethucy`).
        predict: a :data:`PredictFn`, or (``per_scene=True``) a function
            ``scene -> PredictFn`` (e.g. loading that fold's checkpoint).
        scenes: scenes to evaluate.
        config: sample config; Const-Vel needs no BEV, pass ``rasterize=False``
            to skip it.
        k: best-of-K.

    Returns:
        One :class:`SceneResult` per scene, then the ``"average"`` row (mean of
        the scene figures) when more than one scene was evaluated.
    """
    config = config or EthUcyConfig()
    out = []
    for scene in scenes:
        samples = load_ethucy(path, scene, "test", config)
        fn = predict(scene) if per_scene else predict  # type: ignore[operator]
        res = evaluate_samples(samples, fn, k=k, scene=scene, progress=progress)
        log.info("%s: ADE %.3f FDE %.3f over %d peds", scene, res.ade_m, res.fde_m, res.num_peds)
        out.append(res)
    if len(out) > 1:
        out.append(average_row(out))
    return out


def average_row(results: Sequence[SceneResult]) -> SceneResult:
    """The literature's average: unweighted mean of the scene figures."""
    return SceneResult(
        "average",
        float(np.mean([r.ade_m for r in results])),
        float(np.mean([r.fde_m for r in results])),
        int(sum(r.num_peds for r in results)),
        int(sum(r.num_windows for r in results)),
    )


def format_table(columns: dict[str, Sequence[SceneResult]]) -> str:
    """A plain-text table, one row per scene, ``ADE / FDE`` per named method column."""
    names = list(columns)
    scenes = [r.scene for r in next(iter(columns.values()))]
    head = f"{'scene':<10}" + "".join(f"{n:>18}" for n in names) + f"{'peds':>8}{'windows':>9}"
    lines = [head, "-" * len(head)]
    for i, sc in enumerate(scenes):
        cells = "".join(f"{columns[n][i].ade_m:>9.3f} /{columns[n][i].fde_m:>6.3f} " for n in names)
        first = columns[names[0]][i]
        lines.append(f"{sc:<10}{cells}{first.num_peds:>8}{first.num_windows:>9}")
    return "\n".join(lines)


def results_as_dicts(results: Sequence[SceneResult]) -> list[dict]:
    """JSON-able rows."""
    return [asdict(r) for r in results]


def trajectory_only(config: EthUcyConfig | None = None) -> EthUcyConfig:
    """``config`` without BEV rasterization (for trajectory-only predictors)."""
    return replace(config or EthUcyConfig(), rasterize=False)
