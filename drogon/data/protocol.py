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
from typing import Any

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


# --- DROGON-E folds ----------------------------------------------------------------

ETHUCY_FOLD_OVERRIDES: dict[str, Any] = {
    "out_size_px": 40,
    "out_step": 3,
    "heatmap_sigma_m": 1.0,
    "goal_anchor": "agent",
    "max_agents": 16,
    "batch_size": 8,
    "max_steps": 900,
    "warmup_steps": 50,
    "lr": 2e-3,
    "ckpt_every": 100,
    "eval_every": 300,
    "val_batches": 10,
    "cache_samples": False,
}
"""Model/training settings laid on the ``--config`` size for an ETH/UCY fold.

Sized for five folds in about 25 minutes of a 2-core CPU (0.15-0.25 s a step):
heatmaps on a 40 x 40 grid of 1 m cells (40 m BEV) every 3rd frame (1.2 s, 4
heatmaps for the 4.8 s horizon), a 1 m (one cell) target sigma, goals as 2 m
cells around the agent, 16 agents a scene in training, 900 steps of 8 windows
(about 3 epochs of a fold). Samples are rebuilt from the tracks (about 1 ms
each) instead of cached. The data-layout fields come from the
samples (:func:`data_fields`), not from here.
"""

# DrogonConfig field -> SceneSample meta key of the ETH/UCY reader
_META_FIELDS = {
    "tau": "tau",
    "delta": "delta",
    "dt_s": "dt_s",
    "grid_size_px": "bev_size_px",
    "grid_res_m": "bev_res_m",
    "goal_cell_m": "goal_cell_m",
}


class FoldConfigError(ValueError):
    """A model config does not fit the ETH/UCY samples it is trained or evaluated on."""


def data_fields(sample: SceneSample) -> dict[str, Any]:
    """The DrogonConfig fields a sample's layout fixes (tau, delta, dt_s, grid, goal cell)."""
    meta = sample.meta
    missing = [k for k in _META_FIELDS.values() if k not in meta]
    if missing:
        raise FoldConfigError(f"sample meta lacks {missing}; is it an ETH/UCY sample?")
    return {f: meta[k] for f, k in _META_FIELDS.items()}


def check_config_for_sample(cfg: Any, sample: SceneSample, what: str = "the model") -> None:
    """Raise :class:`FoldConfigError` naming every field of ``cfg`` (a
    :class:`~drogon.config.ModelConfig`) that the sample contradicts.

    Checks tau/delta (array shapes and meta), dt_s, BEV size and resolution, and
    that the goals are the samples' G = 25 agent-anchored grid goals (DROGON-E) when
    the model has an intention stage.
    """
    want = data_fields(sample)
    want["tau"], want["delta"] = sample.past_xy_m.shape[1], sample.future_xy_m.shape[1]
    if sample.bev.shape[-1]:
        want["grid_size_px"] = sample.bev.shape[-1]
    bad = []
    for name, value in want.items():
        have = getattr(cfg, name)
        same = abs(have - value) < 1e-9 if isinstance(value, float) else have == value
        if not same and not (name == "goal_cell_m" and not cfg.goal_grid):
            bad.append(f"{name}={have!r} (the samples have {value!r})")
    if cfg.use_intention:
        g = int(sample.meta.get("num_goals", 25))
        if not cfg.goal_grid or cfg.goal_anchor != "agent" or cfg.num_goals != g:
            bad.append(
                f"goals goal_grid={cfg.goal_grid}, goal_anchor={cfg.goal_anchor!r}, "
                f"num_goals={cfg.num_goals} (the samples have {g} agent-anchored grid goals: "
                "use --variant drogon-e)"
            )
    if bad:
        raise FoldConfigError(f"{what} does not fit the ETH/UCY samples: " + "; ".join(bad))


def fold_config(size: str, variant: str, overrides: dict[str, Any], sample: SceneSample) -> Any:
    """The DrogonConfig of one fold: ``size`` + variant + :data:`ETHUCY_FOLD_OVERRIDES` +
    the sample's layout (:func:`data_fields`) + ``overrides`` (``--set``).

    Raises:
        FoldConfigError: an override contradicts the data layout, or the result
            does not fit the samples (e.g. a variant without grid goals).
        ValueError: an invalid config (from :class:`drogon.config.DrogonConfig`).
    """
    from drogon.config import make_config

    data = data_fields(sample)
    clash = [
        f"{k}={overrides[k]!r} (the samples have {v!r})"
        for k, v in data.items()
        if k in overrides and overrides[k] != v
    ]
    if clash:
        raise FoldConfigError(
            "--set contradicts the ETH/UCY data layout: " + "; ".join(clash) + "; drop it "
            "(tau, delta, dt_s and the BEV grid are read from the samples)"
        )
    cfg = make_config(size, variant, {**ETHUCY_FOLD_OVERRIDES, **data, **overrides})
    check_config_for_sample(cfg.model, sample, f"config {size}/{variant}")
    return cfg


class FoldSamples(Sequence):
    """A fold's train and val windows as one sequence, with their split indices.

    Attributes:
        parts: ``{"train": EthUcyScenes, "val": EthUcyScenes}``.
        splits: ``{"train": [0 .. n_train-1], "val": [n_train .. n-1]}`` for
            :func:`drogon.train.train`.
    """

    def __init__(self, train: Sequence[SceneSample], val: Sequence[SceneSample]) -> None:
        self.parts = {"train": train, "val": val}
        n = len(train)
        self.splits = {"train": list(range(n)), "val": list(range(n, n + len(val)))}

    def __len__(self) -> int:
        return len(self.parts["train"]) + len(self.parts["val"])

    def _locate(self, i: int) -> tuple[str, int]:
        n = len(self.parts["train"])
        if not 0 <= i < len(self):
            raise IndexError(f"FoldSamples index {i} out of range for {len(self)} windows")
        return ("train", i) if i < n else ("val", i - n)

    def __getitem__(self, i: int) -> SceneSample:  # type: ignore[override]
        split, j = self._locate(int(i))
        return self.parts[split][j]

    def scenario_of(self, i: int) -> str:
        """``"<split>/<file>"`` of window ``i`` (the source file of ETH/UCY windows)."""
        split, j = self._locate(int(i))
        part = self.parts[split]
        w = part.windows[j]  # type: ignore[attr-defined]
        return f"{split}/{Path(part.tracks[w.file_index].path).name}"  # type: ignore[attr-defined]


def load_fold(path: str | Path, scene: str, config: EthUcyConfig | None = None) -> FoldSamples:
    """The train + val windows of the fold that leaves ``scene`` out, or of a scene folder
    of one's own (``PATH/datasets/<scene>/{train,val}``, e.g. synthetic pedestrians written
    by ``drogon-sim export --format ethucy``)."""
    own = any((Path(path) / base / scene).is_dir() for base in (".", "datasets"))
    if scene not in ETHUCY_SCENES and not own:
        raise ValueError(
            f"unknown ETH/UCY scene {scene!r}: not one of {list(ETHUCY_SCENES)} and no folder "
            f"{Path(path) / 'datasets' / scene}"
        )
    fold = FoldSamples(
        load_ethucy(path, scene, "train", config), load_ethucy(path, scene, "val", config)
    )
    if not fold.splits["train"]:
        raise ValueError(f"the {scene} fold of {path} has no training windows")
    return fold


def fold_data_spec(path: str | Path, scene: str) -> str:
    """``ethucy:PATH#SCENE``: the data spec a fold's checkpoint records (its left-out scene)."""
    return f"ethucy:{path}#{scene}"


def fold_of(meta: dict[str, Any]) -> str | None:
    """The left-out scene a checkpoint's meta records (:func:`fold_data_spec`), if any."""
    spec = str(meta.get("data", ""))
    if spec.startswith("ethucy:") and "#" in spec:
        return spec.rsplit("#", 1)[1] or None
    return None


def fold_checkpoints(entries: Sequence[str], scenes: Sequence[str] = ()) -> dict[str, Path]:
    """Resolve ``--ckpt`` entries to one checkpoint per left-out scene.

    Each entry is ``SCENE=PATH``, a folder holding ``<scene>/model.safetensors``
    run folders (e.g. the one ``bench/ethucy_folds.sh`` writes), or one checkpoint
    (file or run folder) whose recorded fold names the scene; a checkpoint without
    a recorded fold is taken for the single ``--scene`` given.

    Raises:
        ValueError: unknown scene, a scene given twice, or an unplaceable checkpoint.
        FileNotFoundError: a path without a checkpoint.
    """
    from drogon.checkpoint import MODEL_FILE, read_metadata, resolve_model_path

    out: dict[str, Path] = {}

    def put(scene: str, p: Path, entry: str) -> None:
        if scene not in ETHUCY_SCENES:
            raise ValueError(
                f"--ckpt {entry}: unknown ETH/UCY scene {scene!r}; known: {list(ETHUCY_SCENES)}"
            )
        if scene in out:
            raise ValueError(f"--ckpt {entry}: scene {scene} already has checkpoint {out[scene]}")
        fold = fold_of(read_metadata(p)[1])
        if fold is not None and fold != scene:
            raise ValueError(
                f"--ckpt {entry}: {p} was trained on the fold that leaves {fold} out, so "
                f"{scene} is in its training data; give it for {fold} only"
            )
        out[scene] = p

    for entry in entries:
        name, eq, rest = entry.partition("=")
        if eq and name in ETHUCY_SCENES or (eq and not Path(entry).exists()):
            put(name, resolve_model_path(rest), entry)
            continue
        p = Path(entry)
        subs = [s for s in ETHUCY_SCENES if (p / s / MODEL_FILE).is_file()]
        if p.is_dir() and not (p / MODEL_FILE).is_file() and subs:
            for s in subs:
                put(s, p / s / MODEL_FILE, entry)
            continue
        model = resolve_model_path(p)
        fold = fold_of(read_metadata(model)[1])
        if fold is None:
            if len(scenes) != 1:
                raise ValueError(
                    f"--ckpt {entry} records no ETH/UCY fold; write SCENE={entry} or give "
                    "exactly one --scene"
                )
            fold = scenes[0]
        put(fold, model, entry)
    return out
