"""``drogon-sim train`` and ``drogon-sim evaluate``."""

from __future__ import annotations

import json
import logging
import os
import shlex
import sys
from pathlib import Path

import click

from drogon.config import CONFIGS, VARIANTS

log = logging.getLogger(__name__)


def _threads(n: int | None) -> None:
    if n:
        import torch

        torch.set_num_threads(n)


@click.command("train")
@click.option("--data", required=True, help="Samples: a generate folder, .npz folder or KIND:PATH.")
@click.option(
    "--config", "size", default="small", show_default=True, type=click.Choice(sorted(CONFIGS))
)
@click.option("--variant", default="drogon", show_default=True, type=click.Choice(sorted(VARIANTS)))
@click.option(
    "--set",
    "overrides",
    multiple=True,
    metavar="KEY=VALUE",
    help="Override a config field (repeatable).",
)
@click.option(
    "--out",
    required=True,
    type=click.Path(file_okay=False),
    help="Run folder (resumed if it exists).",
)
@click.option("--device", default="auto", show_default=True, help="auto, cpu or cuda.")
@click.option("--threads", type=int, default=None, help="torch CPU threads (default: torch's).")
@click.option("--progress/--no-progress", default=True, show_default=True)
def train_cmd(data, size, variant, overrides, out, device, threads, progress):
    """Train DROGON (resumes from OUT/state.pt after an interruption).

    Under torchrun it trains with DistributedDataParallel, one process per GPU
    (or CPU process with gloo).
    """
    from drogon.config import make_config, parse_overrides
    from drogon.samples import load_samples
    from drogon.train import TrainError, train

    _threads(threads)
    try:
        cfg = make_config(size, variant, parse_overrides(list(overrides)))
        samples = load_samples(data)
    except (ValueError, FileNotFoundError) as exc:
        raise click.UsageError(str(exc)) from exc
    command = "drogon-sim " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    try:
        summary = train(
            cfg,
            samples,
            out,
            device=device,
            data_spec=str(data),
            command=command,
            progress=progress,
        )
    except (TrainError, ValueError, FileNotFoundError) as exc:
        raise click.ClickException(str(exc)) from exc
    if int(os.environ.get("RANK", "0")) == 0:
        click.echo(json.dumps({k: summary[k] for k in ("step", "model", "validation")}, indent=1))


@click.command("evaluate")
@click.option(
    "--ckpt",
    "ckpts",
    multiple=True,
    type=click.Path(exists=True),
    help="Checkpoint or run folder (repeatable).",
)
@click.option(
    "--predictor",
    "predictors",
    multiple=True,
    type=click.Choice(["const-vel"]),
    help="Baseline predictor (repeatable).",
)
@click.option(
    "--baseline/--no-baseline",
    default=True,
    show_default=True,
    help="Add Const-Vel beside checkpoints.",
)
@click.option("--data", required=True, help="Samples: a generate folder, .npz folder or KIND:PATH.")
@click.option(
    "--split", default="test", show_default=True, type=click.Choice(["train", "val", "test", "all"])
)
@click.option(
    "--split-seed", type=int, default=None, help="Default: the checkpoint's (0 without one)."
)
@click.option("--k", "k", default=20, show_default=True, help="Samples for the multi-modal table.")
@click.option(
    "--json",
    "json_path",
    type=click.Path(dir_okay=False),
    default=None,
    help="Write results as JSON.",
)
@click.option("--device", default="cpu", show_default=True)
@click.option("--batch-size", default=8, show_default=True)
@click.option("--max-samples", type=int, default=None, help="Evaluate at most this many scenes.")
@click.option("--seed", default=0, show_default=True, help="Seed of the z samples.")
@click.option(
    "--agents",
    "agent_filter",
    default="in-grid",
    show_default=True,
    type=click.Choice(["in-grid", "all"]),
    help="in-grid: agents whose ground truth stays inside the BEV; all: every agent.",
)
@click.option("--threads", type=int, default=None)
@click.option(
    "--scene",
    "scenes",
    multiple=True,
    help="ETH/UCY only: leave-one-out scene(s) (eth, hotel, univ, zara1, zara2; default all).",
)
def evaluate_cmd(
    ckpts,
    predictors,
    baseline,
    data,
    split,
    split_seed,
    k,
    json_path,
    device,
    batch_size,
    max_samples,
    seed,
    agent_filter,
    threads,
    scenes,
):
    """Print the single-modal and multi-modal (best-of-K) ADE/FDE tables at 1-4 s.

    With ``--data ethucy:PATH`` it runs the ETH/UCY protocol instead (obs 8, pred 12,
    leave-one-out, best-of-K minADE/minFDE per pedestrian, a row per scene).
    """
    if data.startswith("ethucy:"):
        _evaluate_ethucy(data.split(":", 1)[1], ckpts, predictors, scenes, k, json_path, seed)
        return
    from drogon.checkpoint import CheckpointError, read_metadata
    from drogon.evaluate import checkpoint_methods, const_vel_method, evaluate, markdown_tables
    from drogon.samples import load_samples
    from drogon.splits import SubsetSequence, split_indices

    _threads(threads)
    if not ckpts and not predictors:
        raise click.UsageError("give at least one --ckpt or --predictor const-vel")
    try:
        cfgs = [read_metadata(c)[0] for c in ckpts]
    except (CheckpointError, FileNotFoundError, ValueError) as exc:
        raise click.UsageError(str(exc)) from exc
    seeds = {(c.split_seed, c.split_fractions) for c in cfgs}
    if split_seed is None and len(seeds) > 1:
        raise click.UsageError(
            f"the checkpoints were trained on different splits {sorted(seeds)}; "
            "pass --split-seed to pick one"
        )
    seed_split, fractions = seeds.pop() if seeds else (0, (0.8, 0.1, 0.1))
    if split_seed is not None:
        seed_split = split_seed
    try:
        samples = load_samples(data)
    except (ValueError, FileNotFoundError) as exc:
        raise click.UsageError(str(exc)) from exc
    if split != "all":
        idx = split_indices(samples, seed_split, fractions)[split]
        if not idx:
            raise click.ClickException(
                f"the {split} split of {data} is empty (split seed {seed_split})"
            )
        samples = SubsetSequence(samples, idx)
    if max_samples is not None and max_samples < len(samples):
        samples = SubsetSequence(samples, list(range(max_samples)))
    delta = cfgs[0].delta if cfgs else 40
    dt = cfgs[0].dt_s if cfgs else 0.1
    methods = []
    if predictors or baseline:
        methods.append(const_vel_method(delta, dt))
    names: set[str] = set()
    for path in ckpts:
        rows = checkpoint_methods(path, k=k, device=device, seed=seed)
        if rows[0].name in names:  # two runs of one variant: tell them apart by folder
            label = Path(path).stem if Path(path).is_file() else Path(path).name
            rows = checkpoint_methods(
                path, k=k, device=device, seed=seed, name=f"{rows[0].name} ({label})"
            )
        names.update(r.name for r in rows)
        methods.extend(rows)
    half = 0.5 * cfgs[0].extent_m if cfgs else 40.0
    results = evaluate(
        methods, samples, batch_size=batch_size, dt_s=dt, agents=agent_filter, half_extent_m=half
    )
    click.echo(markdown_tables(results, k))
    if json_path:
        p = Path(json_path)
        p.parent.mkdir(parents=True, exist_ok=True)
        tmp = p.with_name(p.name + ".tmp")
        tmp.write_text(json.dumps(results, indent=1, sort_keys=True))
        os.replace(tmp, p)
        click.echo(f"wrote {p}")


def _evaluate_ethucy(path, ckpts, predictors, scenes, k, json_path, seed) -> None:
    """ETH/UCY leave-one-out table for Const-Vel and/or DROGON-E checkpoints (one per fold)."""
    from drogon.data.ethucy import ETHUCY_SCENES
    from drogon.data.protocol import (
        const_vel_predict,
        evaluate_ethucy,
        format_table,
        results_as_dicts,
        trajectory_only,
    )

    scenes = tuple(scenes) or tuple(ETHUCY_SCENES)
    unknown = sorted(set(scenes) - set(ETHUCY_SCENES))
    if unknown:
        raise click.UsageError(f"unknown ETH/UCY scene(s) {unknown}; known: {list(ETHUCY_SCENES)}")
    columns = {}
    try:
        if predictors or not ckpts:
            columns["Const-Vel"] = evaluate_ethucy(
                path, const_vel_predict, scenes, trajectory_only(), k=k, progress=False
            )
        for ckpt in ckpts:
            from drogon.predictor import DrogonPredictor

            pred = DrogonPredictor.from_checkpoint(ckpt, mode="prob", seed=seed)
            columns[Path(ckpt).stem] = evaluate_ethucy(
                path, lambda s, p=pred: p.predict(s, k).trajectories_m, scenes, k=k, progress=False
            )
    except (FileNotFoundError, ValueError) as exc:
        raise click.ClickException(str(exc)) from exc
    click.echo(format_table(columns))
    if json_path:
        Path(json_path).write_text(
            json.dumps({name: results_as_dicts(rows) for name, rows in columns.items()}, indent=1)
        )
