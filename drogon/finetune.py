"""Finetuning: continue a trained checkpoint on other data (``drogon-sim finetune``).

The run's config is the checkpoint's model config (:func:`drogon.checkpoint.read_metadata`)
with the pretraining run's loss, training and run sections (kept in the
checkpoint's meta; the size's defaults where a checkpoint has none), and the
finetuning options applied on top: ``--set KEY=VALUE`` overrides, the stages to
freeze (:data:`drogon.stages.STAGES`), the learning rate, its schedule and
warm-up, the number of steps. The data-selection fields of the pretraining run
(``include_``/``exclude_scenarios``, ``include_``/``exclude_controls``) are not
inherited: they described the pretraining data, not this one.

Training is :func:`drogon.train.train` with ``init_from`` set to the checkpoint,
so everything about it holds here too: ``OUT/state.pt`` makes the same command
resume after a kill (the weights then come from the run folder, not the
checkpoint), TensorBoard scalars, DDP under ``torchrun``. Frozen stages are left
out of the optimiser and kept in eval mode.

Any sample source works (``hid:PATH``, ``h3d:PATH``, a generate folder ...).
Sources without a cheap scenario index (H3D renders a sample to learn its
scenario) are read once into memory first, so the by-scenario split does not
render every sample twice.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import shlex
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import click

from drogon.config import CONFIGS, LR_SCHEDULES, DrogonConfig, ModelConfig, parse_overrides
from drogon.samples import CachedSamples
from drogon.stages import STAGES, check_stage_names

log = logging.getLogger(__name__)

SELECTION_FIELDS = (
    "include_scenarios",
    "exclude_scenarios",
    "include_controls",
    "exclude_controls",
)
"""Config fields that select the pretraining data; reset for finetuning."""


class FinetuneError(ValueError):
    """Finetuning cannot start: a bad option or a checkpoint that does not fit."""


def finetune_config(
    ckpt: str | Path,
    overrides: dict[str, Any] | None = None,
    freeze: Sequence[str] = (),
    lr: float | None = None,
    schedule: str | None = None,
    warmup_steps: int | None = None,
    steps: int | None = None,
) -> DrogonConfig:
    """The finetuning run's config: the checkpoint's config with the options applied.

    Args:
        ckpt: model checkpoint (``model.safetensors``) or run folder.
        overrides: config fields to replace (as ``--set``).
        freeze: stage names to freeze (replaces the checkpoint's ``freeze``).
        lr: peak learning rate (None: the checkpoint's).
        schedule: ``cosine``, ``step`` or ``constant`` (None: the checkpoint's).
        warmup_steps: linear warm-up steps (None: the checkpoint's).
        steps: optimiser steps of this run (None: the checkpoint's ``max_steps``).

    Raises:
        FinetuneError: unknown stage, or overrides that change the architecture.
        FileNotFoundError, CheckpointError: no readable checkpoint at ``ckpt``.
    """
    from drogon.checkpoint import read_metadata

    check_stage_names(freeze)
    if schedule is not None and schedule not in LR_SCHEDULES:
        raise FinetuneError(f"unknown schedule {schedule!r}; known: {list(LR_SCHEDULES)}")
    model, meta = read_metadata(ckpt)
    base = pretraining_config(model, meta)
    changes: dict[str, Any] = {k: () for k in SELECTION_FIELDS}
    changes["freeze"] = tuple(freeze)
    for key, value in (
        ("lr", lr),
        ("lr_schedule", schedule),
        ("warmup_steps", warmup_steps),
        ("max_steps", steps),
    ):
        if value is not None:
            changes[key] = value
    changes.update(overrides or {})
    try:
        cfg = base.replace(**changes)
    except (TypeError, ValueError) as exc:
        raise FinetuneError(str(exc)) from exc
    check_architecture(model, cfg.model, ckpt)
    return cfg


def pretraining_config(model: ModelConfig, meta: dict[str, Any]) -> DrogonConfig:
    """The run config a checkpoint was trained with: its model config, and the other
    sections from its meta's ``config`` (the size's defaults where it has none)."""
    size = CONFIGS.get(model.name, CONFIGS["small"])
    stored = meta.get("config")
    if isinstance(stored, dict):
        try:
            size = DrogonConfig.from_dict(stored)
        except (TypeError, ValueError) as exc:
            log.warning("ignoring the checkpoint's stored run config (%s)", exc)
    return dataclasses.replace(size, model=model)


def check_architecture(base: ModelConfig, cfg: ModelConfig, ckpt: str | Path) -> None:
    """Raise :class:`FinetuneError` if ``cfg`` builds other weights than ``base``."""
    from drogon.model import Drogon

    def shapes(c: ModelConfig) -> dict[str, tuple[int, ...]]:
        return {k: tuple(v.shape) for k, v in Drogon(c).state_dict().items()}

    a, b = shapes(base), shapes(cfg)
    if a == b:
        return
    changed = {k for k in a.keys() | b.keys() if a.get(k) != b.get(k)}
    da, db = base.to_dict(), cfg.to_dict()
    fields = sorted(k for k in da if da[k] != db[k])
    raise FinetuneError(
        f"the finetuning config changes the architecture of {ckpt} ({len(changed)} weight "
        f"tensor(s) differ, e.g. {sorted(changed)[:3]}; changed fields: "
        + ", ".join(f"{k}: {da[k]!r} -> {db[k]!r}" for k in fields)
        + "); finetuning keeps the checkpoint's architecture: drop those --set overrides"
    )


class _ReadOnce(CachedSamples):
    """Every sample read once up front; ``scenario_of`` from the cached meta."""

    def __init__(self, base: Sequence, progress: bool = True) -> None:
        super().__init__(base)
        from tqdm import tqdm

        for i in tqdm(range(len(base)), desc="read samples", unit="scene", disable=not progress):
            self[i]

    def scenario_of(self, i: int) -> str:
        return str(self._store[i][2].get("scenario", ""))


def open_samples(spec: str, progress: bool = True) -> Sequence:
    """:func:`drogon.samples.load_samples`, read into memory when it has no scenario index."""
    from drogon.samples import load_samples

    samples = load_samples(spec)
    if not len(samples):
        raise FinetuneError(f"{spec} holds no samples")
    if callable(getattr(samples, "scenario_of", None)):
        return samples
    return _ReadOnce(samples, progress)


def finetune(
    ckpt: str | Path,
    samples: Sequence,
    out_dir: str | Path,
    cfg: DrogonConfig | None = None,
    device: str = "auto",
    data_spec: str = "",
    command: str = "",
    progress: bool = True,
    stop_after_steps: int | None = None,
) -> dict[str, Any]:
    """Finetune ``ckpt`` on ``samples`` into ``out_dir`` (resumes if it holds a run).

    Args:
        ckpt: the starting checkpoint.
        samples: the finetuning samples (split by scenario with the config's split).
        out_dir: run folder.
        cfg: the run's config (default: :func:`finetune_config` of ``ckpt``).
        stop_after_steps: end this session early (checkpointed), as in ``train``.

    Returns:
        :func:`drogon.train.train`'s summary.
    """
    from drogon.train import train

    cfg = cfg or finetune_config(ckpt)
    log.info(
        "finetuning %s: freeze %s, lr %g (%s, warm-up %d), %d steps",
        ckpt,
        list(cfg.train.freeze) or "nothing",
        cfg.train.lr,
        cfg.train.lr_schedule,
        cfg.train.warmup_steps,
        cfg.run.max_steps,
    )
    return train(
        cfg,
        samples,
        out_dir,
        device=device,
        data_spec=data_spec,
        command=command,
        progress=progress,
        stop_after_steps=stop_after_steps,
        init_from=ckpt,
    )


def _stage_list(values: tuple[str, ...]) -> list[str]:
    return [s.strip() for v in values for s in v.split(",") if s.strip()]


@click.command("finetune")
@click.option(
    "--from",
    "ckpt",
    required=True,
    type=click.Path(exists=True),
    help="Checkpoint (model.safetensors) or run folder to start from.",
)
@click.option("--data", required=True, help="Samples: hid:PATH, h3d:PATH, a generate folder ...")
@click.option(
    "--out",
    required=True,
    type=click.Path(file_okay=False),
    help="Run folder (resumed if it exists).",
)
@click.option(
    "--freeze",
    "freeze",
    multiple=True,
    metavar="STAGES",
    help=f"Stages not to train, comma-separated or repeated: {', '.join(STAGES)}.",
)
@click.option("--lr", type=float, default=None, help="Peak learning rate (default: checkpoint's).")
@click.option(
    "--schedule",
    type=click.Choice(LR_SCHEDULES),
    default=None,
    help="Learning-rate schedule after the warm-up (default: checkpoint's).",
)
@click.option("--warmup-steps", type=int, default=None, help="Warm-up steps (default: ckpt's).")
@click.option("--steps", type=int, default=None, help="Steps of this run (default: ckpt's).")
@click.option(
    "--set",
    "overrides",
    multiple=True,
    metavar="KEY=VALUE",
    help="Override a config field (repeatable; not the architecture).",
)
@click.option("--device", default="auto", show_default=True, help="auto, cpu or cuda.")
@click.option("--threads", type=int, default=None, help="torch CPU threads (default: torch's).")
@click.option("--progress/--no-progress", default=True, show_default=True)
def finetune_cmd(
    ckpt, data, out, freeze, lr, schedule, warmup_steps, steps, overrides, device, threads, progress
):
    """Finetune a DROGON checkpoint on other data (resumes from OUT/state.pt).

    Example: drogon-sim finetune --from checkpoints/drogon-small --data hid:data/hid
    --out runs/ft --freeze stems --lr 5e-4 --steps 600
    """
    import os

    from drogon.checkpoint import CheckpointError
    from drogon.train import TrainError

    if threads:
        import torch

        torch.set_num_threads(threads)
    try:
        cfg = finetune_config(
            ckpt,
            parse_overrides(list(overrides)),
            freeze=_stage_list(freeze),
            lr=lr,
            schedule=schedule,
            warmup_steps=warmup_steps,
            steps=steps,
        )
    except (ValueError, FileNotFoundError) as exc:  # FinetuneError, StageError, CheckpointError
        raise click.UsageError(str(exc)) from exc
    try:
        samples = open_samples(data, progress=progress)
    except (ValueError, FileNotFoundError) as exc:
        raise click.UsageError(str(exc)) from exc
    command = "drogon-sim " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    try:
        summary = finetune(
            ckpt,
            samples,
            out,
            cfg,
            device=device,
            data_spec=str(data),
            command=command,
            progress=progress,
        )
    except (TrainError, CheckpointError, ValueError, FileNotFoundError) as exc:
        raise click.ClickException(str(exc)) from exc
    if int(os.environ.get("RANK", "0")) == 0:
        keys = ("step", "model", "validation")
        click.echo(json.dumps({k: summary[k] for k in keys}, indent=1))


__all__ = [
    "FinetuneError",
    "SELECTION_FIELDS",
    "check_architecture",
    "finetune",
    "finetune_cmd",
    "finetune_config",
    "open_samples",
    "pretraining_config",
]
