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
from scenarios.atomic import atomic_write_text
from sim.conventions import DT_S

log = logging.getLogger(__name__)


def _subset(samples, every: int, max_samples: int | None):
    """Every ``every``-th sample, then at most ``max_samples`` of them."""
    from drogon.splits import SubsetSequence

    if every > 1:
        samples = SubsetSequence(samples, list(range(0, len(samples), every)))
    if max_samples is not None and max_samples < len(samples):
        samples = SubsetSequence(samples, list(range(max_samples)))
    return samples


def _threads(n: int | None) -> None:
    if n:
        import torch

        torch.set_num_threads(n)


def sampling_options(f):
    """``--goal-temperature`` and ``--latent-scale``: DROGON's sampling settings
    (:class:`drogon.predictor.DrogonPredictor`), both 1 (the paper's) by default."""
    positive = click.FloatRange(min=0.0, min_open=True)
    f = click.option(
        "--latent-scale",
        type=positive,
        default=1.0,
        show_default=True,
        help="Best-K/Prob-K: draw z from N(0, s^2 I) instead of the prior N(0, I) (s > 1 "
        "spreads the samples of one intention wider). 1 = the paper's.",
    )(f)
    return click.option(
        "--goal-temperature",
        type=positive,
        default=1.0,
        show_default=True,
        help="Prob-K: allot the K samples in proportion to S_g^(1/T) instead of S_g (T > 1 "
        "gives less likely intentions samples of their own; weights stay S_g's). 1 = the "
        "paper's.",
    )(f)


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
@click.option(
    "--scene",
    default=None,
    help="ETH/UCY only (required there): the left-out scene of the fold to train "
    "(eth, hotel, univ, zara1, zara2), or a scene folder of your own under PATH/datasets "
    "(e.g. one written by `drogon-sim export --format ethucy`).",
)
@click.option(
    "--init-from",
    "init_from",
    default=None,
    type=click.Path(exists=True),
    help="Start a new run from these weights (a checkpoint or run folder of the same "
    "architecture), e.g. a pretrained model; ignored when OUT resumes.",
)
@click.option(
    "--min-peds",
    type=click.IntRange(1),
    default=None,
    help="ETH/UCY only: windows need this many complete pedestrians (default: the "
    "protocol's, 2); 1 suits sparse synthetic pedestrians for pretraining.",
)
def train_cmd(
    data, size, variant, overrides, out, device, threads, progress, scene, init_from, min_peds
):
    """Train DROGON (resumes from OUT/state.pt after an interruption).

    Under torchrun it trains with DistributedDataParallel, one process per GPU
    (or CPU process with gloo).

    With ``--data ethucy:PATH --scene NAME`` it trains the leave-one-out fold of
    NAME: the train split of the other four scenes, validated on their val split.
    tau, delta, dt_s and the BEV grid are read from the samples (a ``--set`` that
    contradicts them is an error), the fold settings of
    ``drogon.data.protocol.ETHUCY_FOLD_OVERRIDES`` are laid on ``--config``, and
    the model needs the samples' 25 grid goals (``--variant drogon-e``).
    """
    from drogon.config import make_config, parse_overrides
    from drogon.samples import load_samples
    from drogon.train import TrainError, train

    _threads(threads)
    if data.startswith("ethucy:"):
        _train_ethucy(
            data.split(":", 1)[1],
            scene,
            size,
            variant,
            overrides,
            out,
            device,
            progress,
            init_from,
            min_peds,
        )
        return
    if min_peds is not None:
        raise click.UsageError("--min-peds is for --data ethucy:PATH only")
    if scene is not None:
        raise click.UsageError("--scene is for --data ethucy:PATH only")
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
            init_from=init_from,
        )
    except (TrainError, ValueError, FileNotFoundError) as exc:  # CheckpointError too
        raise click.ClickException(str(exc)) from exc
    if int(os.environ.get("RANK", "0")) == 0:
        click.echo(json.dumps({k: summary[k] for k in ("step", "model", "validation")}, indent=1))


def _train_ethucy(
    path, scene, size, variant, overrides, out, device, progress, init_from, min_peds=None
) -> None:
    """One ETH/UCY leave-one-out fold, or a scene folder of one's own (see ``train_cmd``)."""
    from drogon.config import parse_overrides
    from drogon.data.ethucy import ETHUCY_SCENES
    from drogon.data.protocol import fold_config, fold_data_spec, load_fold
    from drogon.train import TrainError, train

    if scene is None:
        raise click.UsageError(
            f"ETH/UCY training needs --scene NAME, the left-out scene: one of {list(ETHUCY_SCENES)}"
        )
    try:
        from drogon.data.ethucy import EthUcyConfig

        fold = load_fold(path, scene, EthUcyConfig(min_peds=min_peds) if min_peds else None)
        cfg = fold_config(size, variant, parse_overrides(list(overrides)), fold[0])
    except (ValueError, FileNotFoundError) as exc:
        raise click.UsageError(str(exc)) from exc
    log.info("ETH/UCY fold %s: %d train / %d val windows", scene, *map(len, fold.splits.values()))
    command = "drogon-sim " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    try:
        summary = train(
            cfg,
            fold,
            out,
            device=device,
            data_spec=fold_data_spec(path, scene),
            command=command,
            progress=progress,
            splits=fold.splits,
            init_from=init_from,
        )
    except (TrainError, ValueError, FileNotFoundError) as exc:  # CheckpointError too
        raise click.ClickException(str(exc)) from exc
    click.echo(json.dumps({k: summary[k] for k in ("step", "model", "validation")}, indent=1))


@click.command("evaluate")
@click.option(
    "--ckpt",
    "ckpts",
    multiple=True,
    help="Checkpoint or run folder (repeatable). ETH/UCY: SCENE=CKPT per fold, a folder "
    "of <scene>/ run folders, or a checkpoint that records its fold.",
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
@click.option(
    "--every",
    type=click.IntRange(min=1),
    default=1,
    show_default=True,
    help="Evaluate every N-th scene (a subset spread over every intersection).",
)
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
    help="ETH/UCY only: leave-one-out scene(s) (eth, hotel, univ, zara1, zara2; default: "
    "all, or those the checkpoints cover).",
)
@click.option(
    "--sampling",
    default="prob",
    show_default=True,
    type=click.Choice(["prob", "best"]),
    help="ETH/UCY only: DROGON-Prob-K (intentions in proportion) or DROGON-Best-K.",
)
@sampling_options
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
    every,
    seed,
    agent_filter,
    threads,
    scenes,
    sampling,
    goal_temperature,
    latent_scale,
):
    """Print the single-modal and multi-modal (best-of-K) ADE/FDE tables at 1-4 s.

    With ``--data ethucy:PATH`` it runs the ETH/UCY protocol instead (obs 8, pred 12,
    leave-one-out, best-of-K minADE/minFDE per pedestrian, a row per scene and the
    average), each left-out scene with its own fold's checkpoint: ``--ckpt
    eth=RUN_ETH --ckpt hotel=RUN_HOTEL ...``, or ``--ckpt RUNS`` for a folder of
    ``RUNS/<scene>/model.safetensors`` (what ``bench/ethucy_folds.sh`` writes), or
    one run trained by ``train --data ethucy:PATH --scene NAME`` (it records NAME).
    A checkpoint is refused for a scene that was in its training data. Const-Vel is
    beside it unless ``--no-baseline``.
    """
    if data.startswith("ethucy:"):
        _threads(threads)
        _evaluate_ethucy(
            data.split(":", 1)[1],
            ckpts,
            predictors,
            baseline,
            scenes,
            k,
            json_path,
            seed,
            sampling,
            device,
            goal_temperature,
            latent_scale,
        )
        return
    from drogon.checkpoint import CheckpointError, read_metadata, training_split
    from drogon.evaluate import checkpoint_methods, const_vel_method, evaluate, markdown_tables
    from drogon.samples import load_samples
    from drogon.splits import SubsetSequence, split_indices

    _threads(threads)
    if not ckpts and not predictors:
        raise click.UsageError("give at least one --ckpt or --predictor const-vel")
    try:
        stored = [read_metadata(c) for c in ckpts]
    except (CheckpointError, FileNotFoundError, ValueError) as exc:
        raise click.UsageError(str(exc)) from exc
    cfgs = [c for c, _ in stored]
    seeds = {training_split(meta) for _, meta in stored}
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
            from drogon.splits import scenario_of

            n_scen = len({scenario_of(samples, i) for i in range(len(samples))})
            where = f" ({n_scen} intersection(s))"
            raise click.ClickException(
                f"the {split} split of {data}{where} is empty (split seed {seed_split}, "
                f"fractions {tuple(fractions)}): the by-intersection split keeps whole "
                "intersections apart, so a dataset with few of them can leave a split "
                "empty; pass --split all to evaluate on every sample of a held-out dataset, "
                "or --split-seed to draw another split"
            )
        samples = SubsetSequence(samples, idx)
    samples = _subset(samples, every, max_samples)
    delta = cfgs[0].delta if cfgs else 40
    dt = cfgs[0].dt_s if cfgs else DT_S
    methods = []
    if predictors or baseline:
        methods.append(const_vel_method(delta, dt))
    names: set[str] = set()
    for path in ckpts:
        kw = {
            "k": k, "device": device, "seed": seed, "goal_temperature": goal_temperature,
            "latent_scale": latent_scale,
        }  # fmt: skip
        rows = checkpoint_methods(path, **kw)
        if rows[0].name in names:  # two runs of one variant: tell them apart by folder
            label = Path(path).stem if Path(path).is_file() else Path(path).name
            rows = checkpoint_methods(path, name=f"{rows[0].name} ({label})", **kw)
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
        atomic_write_text(p, json.dumps(results, indent=1, sort_keys=True))
        click.echo(f"wrote {p}")


def _evaluate_ethucy(
    path,
    ckpts,
    predictors,
    baseline,
    scenes,
    k,
    json_path,
    seed,
    sampling,
    device,
    goal_temperature=1.0,
    latent_scale=1.0,
) -> None:
    """ETH/UCY leave-one-out table: Const-Vel and/or DROGON-E with one checkpoint per fold."""
    from drogon.checkpoint import CheckpointError, read_metadata
    from drogon.config import VARIANT_TITLES
    from drogon.data.ethucy import ETHUCY_SCENES
    from drogon.data.protocol import (
        const_vel_predict,
        evaluate_ethucy,
        fold_checkpoints,
        format_table,
        results_as_dicts,
        trajectory_only,
    )
    from drogon.sampling import sampling_label

    unknown = sorted(set(scenes) - set(ETHUCY_SCENES))
    if unknown:
        raise click.UsageError(f"unknown ETH/UCY scene(s) {unknown}; known: {list(ETHUCY_SCENES)}")
    try:
        folds = fold_checkpoints(ckpts, scenes)
        cfgs = {sc: read_metadata(p)[0] for sc, p in folds.items()}
    except (CheckpointError, FileNotFoundError, ValueError) as exc:
        raise click.UsageError(str(exc)) from exc
    if scenes:
        missing = [sc for sc in scenes if ckpts and sc not in folds]
        if missing:
            raise click.UsageError(
                f"no checkpoint for scene(s) {missing}; the --ckpt entries cover "
                f"{sorted(folds) or 'none'} (give SCENE=CKPT)"
            )
    else:
        scenes = tuple(sc for sc in ETHUCY_SCENES if sc in folds) if folds else ETHUCY_SCENES
    scenes = tuple(scenes)
    titles = sorted({VARIANT_TITLES.get(c.variant, c.variant) for c in cfgs.values()})
    name = f"{'/'.join(titles)} {sampling.title()}-{k}" if titles else ""
    if name:
        name += sampling_label(goal_temperature if sampling == "prob" else 1.0, latent_scale)
    columns = {}
    try:
        if folds:
            columns[name] = evaluate_ethucy(
                path,
                _fold_predict(
                    folds, sampling, seed, device, path, k, goal_temperature, latent_scale
                ),
                scenes,
                k=k,
                per_scene=True,
            )
        if predictors or baseline or not folds:
            columns["Const-Vel"] = evaluate_ethucy(
                path, const_vel_predict, scenes, trajectory_only(), k=k, progress=False
            )
    except (FileNotFoundError, ValueError) as exc:
        raise click.ClickException(str(exc)) from exc
    click.echo(format_table(columns))
    if json_path:
        result = {
            "protocol": "ETH/UCY leave-one-out, obs 8 / pred 12 (0.4 s), best-of-K per pedestrian",
            "k": k,
            "sampling": sampling if folds else None,
            "goal_temperature": goal_temperature if folds else None,
            "latent_scale": latent_scale if folds else None,
            "seed": seed,
            "checkpoints": {sc: str(p) for sc, p in folds.items()},
            "columns": {n: results_as_dicts(rows) for n, rows in columns.items()},
        }
        p = Path(json_path)
        p.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(p, json.dumps(result, indent=1))
        click.echo(f"wrote {p}")


def _fold_predict(folds, sampling, seed, device, path, k, goal_temperature=1.0, latent_scale=1.0):
    """``scene -> predict`` loading that fold's checkpoint, checked against the test samples."""
    from drogon.data.ethucy import load_ethucy
    from drogon.data.protocol import check_config_for_sample
    from drogon.predictor import DrogonPredictor

    def for_scene(scene):
        pred = DrogonPredictor.from_checkpoint(
            folds[scene], mode=sampling, device=device, seed=seed,
            goal_temperature=goal_temperature, latent_scale=latent_scale,
        )  # fmt: skip
        test = load_ethucy(path, scene, "test")
        if len(test):
            check_config_for_sample(pred.cfg, test[0], f"checkpoint {folds[scene]}")
        log.info("%s: %s", scene, folds[scene])
        return lambda s: pred.predict(s, k).trajectories_m

    return for_scene


@click.command("latent")
@click.option("--ckpt", required=True, help="Checkpoint (file or run folder) with a CVAE.")
@click.option("--data", required=True, help="Samples: a generate folder or .npz folder.")
@click.option(
    "--split",
    default="all",
    show_default=True,
    type=click.Choice(["train", "val", "test", "all"]),
    help="Which split of --data (the checkpoint's split seed); all for a held-out dataset.",
)
@click.option("--k", "k", default=20, show_default=True, help="Samples of z per agent.")
@click.option("--max-samples", type=int, default=None, help="Use at most this many scenes.")
@click.option("--every", type=click.IntRange(min=1), default=1, help="Use every N-th scene.")
@click.option("--json", "json_path", type=click.Path(dir_okay=False), default=None)
@click.option("--png", "png_path", type=click.Path(dir_okay=False), default=None)
@click.option("--threads", type=int, default=None)
def latent_cmd(ckpt, data, split, k, max_samples, every, json_path, png_path, threads) -> None:
    """Is the CVAE latent used? KL per latent dimension and the spread of K samples.

    Example: drogon-sim latent --ckpt checkpoints/drogon-small --data data/test30
    --json bench/results/latent.json --png docs/img/latent_spread.png
    """
    from drogon.checkpoint import CheckpointError, load_model, training_split
    from drogon.latent import latent_report, spread_figure
    from drogon.samples import load_samples
    from drogon.splits import SubsetSequence, split_indices

    _threads(threads)
    try:
        model, meta = load_model(ckpt)
        samples = load_samples(data)
    except (CheckpointError, FileNotFoundError, ValueError) as exc:
        raise click.UsageError(str(exc)) from exc
    if split != "all":
        idx = split_indices(samples, *training_split(meta))[split]
        if not idx:
            raise click.ClickException(f"the {split} split of {data} is empty; pass --split all")
        samples = SubsetSequence(samples, idx)
    samples = _subset(samples, every, max_samples)
    try:
        rep = latent_report(model, samples, k=k)
    except ValueError as exc:
        raise click.UsageError(str(exc)) from exc
    kl = ", ".join(f"{v:.2f}" for v in rep["kl_per_dim_nats"])
    click.echo(f"KL per latent dimension (nats): {kl}")
    click.echo(f"total {rep['kl_total_nats']:.2f} nats, {rep['active_dims']} active dimensions")
    for h, v in rep["spread_m"].items():
        g = rep["best_of_k_gain"][h]
        click.echo(f"{h} s: spread {v:.2f} m, best-of-{k} / single FDE {g:.3f}")
    if json_path:
        p = Path(json_path)
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(json.dumps({"ckpt": str(ckpt), "data": str(data), **rep}, indent=1))
        click.echo(f"wrote {p}")
    if png_path:
        click.echo(f"wrote {spread_figure(model, samples, png_path, k=k)}")


@click.command("curve")
@click.argument("runs", nargs=-1, required=True, type=click.Path(exists=True, file_okay=False))
@click.option("--png", "png_path", required=True, type=click.Path(dir_okay=False))
@click.option("--json", "json_path", type=click.Path(dir_okay=False), default=None)
def curve_cmd(runs, png_path, json_path) -> None:
    """Learning curves of training runs (from their TensorBoard logs) as a PNG.

    Example: drogon-sim curve runs/drogon-small --png docs/img/learning_curve.png
    """
    from drogon.curves import plot_curves, read_scalars

    data = {str(r): read_scalars(r) for r in runs}
    click.echo(f"wrote {plot_curves(data, png_path)}")
    if json_path:
        p = Path(json_path)
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(json.dumps(data, indent=1))
        click.echo(f"wrote {p}")
