"""``drogon-sim generate``, ``stats`` and ``render``."""

from __future__ import annotations

import json
from pathlib import Path

import click

from sim.dataset import DatasetError


def _config_from(config_file: str | None, sets: tuple[str, ...], rasterizer: str | None):
    from sim.generate import GenerateConfig

    d: dict = {}
    if config_file:
        try:
            d = json.loads(Path(config_file).read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise click.BadParameter(f"cannot read config {config_file}: {exc}") from exc
    for item in sets:
        if "=" not in item:
            raise click.BadParameter(
                f"--set expects key=value (e.g. record.duration_s=30), got {item!r}"
            )
        key, value = item.split("=", 1)
        try:
            v = json.loads(value)
        except json.JSONDecodeError:
            v = value
        node = d
        parts = key.split(".")
        for p in parts[:-1]:
            node = node.setdefault(p, {})
        node[parts[-1]] = v
    if rasterizer:
        d["rasterizer"] = rasterizer
    where = " + ".join([*([config_file] if config_file else []), *(["--set"] if sets else [])])
    try:
        return GenerateConfig.from_dict(d, where=where or None)
    except (TypeError, ValueError) as exc:
        raise click.BadParameter(str(exc)) from exc


@click.command()
@click.option(
    "--scenarios",
    "scenario_spec",
    required=True,
    help=(
        "Comma-separated presets, random:N (N sampled intersections from --seed) and "
        "scenario folders, in any mix, e.g. random:24,urban-4way-signal,scen/imported."
    ),
)
@click.option("--episodes", type=int, required=True, help="Number of episodes (one shard each).")
@click.option("--out", type=click.Path(file_okay=False), required=True, help="Dataset folder.")
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--workers", type=int, default=1, show_default=True, help="Parallel SUMO processes.")
@click.option("--backend", type=click.Choice(["local", "ray"]), default="local", show_default=True)
@click.option("--ray-address", default=None, help="Address of a running Ray cluster.")
@click.option(
    "--rasterizer",
    type=click.Choice(["lidar", "analytic", "none"]),
    default=None,
    help="BEV source (default lidar).",
)
@click.option(
    "--config",
    "config_file",
    type=click.Path(dir_okay=False),
    default=None,
    help="JSON file with GenerateConfig fields.",
)
@click.option("--set", "sets", multiple=True, help="Override a config field: key=value.")
@click.option("--overwrite", is_flag=True, help="Replace a dataset made with another config.")
def generate(
    scenario_spec,
    episodes,
    out,
    seed,
    workers,
    backend,
    ray_address,
    rasterizer,
    config_file,
    sets,
    overwrite,
) -> None:
    """Generate a synthetic dataset: SUMO episodes -> tracks -> LiDAR BEV samples.

    Example: drogon-sim generate --scenarios urban-4way-signal,t-junction --episodes 8
    --out data/demo --seed 0 --workers 2

    The same command and seed give the same bytes in every file (a resumed run too);
    timings go to generate.log beside the data.
    """
    from sim.generate import generate as run

    cfg = _config_from(config_file, sets, rasterizer)
    try:
        summary = run(
            scenario_spec,
            episodes,
            out,
            seed=seed,
            workers=workers,
            config=cfg,
            backend=backend,
            ray_address=ray_address,
            overwrite=overwrite,
        )
    except (DatasetError, FileNotFoundError, ValueError) as exc:
        raise click.ClickException(str(exc)) from exc
    click.echo(
        f"{out}: {summary['episodes']} episodes ({summary['episodes_generated_now']} generated "
        f"now in {summary['wall_s']:.1f} s), {summary['frames']:,} frames, "
        f"{summary['samples']:,} samples, {summary['agent_samples']:,} agent samples\n"
        f"content hash {summary['content_hash']}"
    )


@click.command()
@click.argument("dataset", type=click.Path(exists=True, file_okay=False))
@click.option("--json", "json_path", type=click.Path(dir_okay=False), default=None)
def stats(dataset, json_path) -> None:
    """Print a dataset table: scenarios, frames, tracks per class, zones, interactions.

    Example: drogon-sim stats data/demo --json data/demo/stats.json
    """
    from sim.stats import dataset_stats, stats_markdown, write_json

    try:
        s = dataset_stats(dataset)
    except DatasetError as exc:
        raise click.ClickException(str(exc)) from exc
    click.echo(stats_markdown(s))
    if json_path:
        write_json(s, json_path)


@click.command()
@click.argument("dataset", type=click.Path(exists=True, file_okay=False))
@click.option("--sample", "sample_index", type=int, default=None, help="Sample index to draw.")
@click.option("--png", type=click.Path(dir_okay=False), default=None)
@click.option("--episode", type=int, default=None, help="Episode to animate.")
@click.option("--gif", type=click.Path(dir_okay=False), default=None)
def render(dataset, sample_index, png, episode, gif) -> None:
    """Draw a sample (BEV channels, M, D with zones, tracks) or animate an episode.

    Example: drogon-sim render data/demo --sample 0 --png sample0.png
    """
    from sim.render import render_episode_gif, render_sample_png

    if (sample_index is None) == (episode is None):
        raise click.UsageError("give either --sample I --png FILE or --episode E --gif FILE")
    try:
        if sample_index is not None:
            if not png:
                raise click.UsageError("--sample needs --png FILE")
            render_sample_png(dataset, sample_index, png)
            click.echo(png)
        else:
            if not gif:
                raise click.UsageError("--episode needs --gif FILE")
            render_episode_gif(dataset, episode, gif)
            click.echo(gif)
    except (DatasetError, IndexError, ValueError) as exc:
        raise click.ClickException(str(exc)) from exc


@click.command()
@click.argument("scenario_dir", type=click.Path(exists=True, file_okay=False))
@click.option("--seconds", type=float, default=60.0, show_default=True, help="Recorded seconds.")
@click.option("--warmup", type=float, default=30.0, show_default=True, help="Warm-up seconds.")
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--gui", is_flag=True, help="Watch it in sumo-gui (through traci).")
def simulate(scenario_dir, seconds, warmup, seed, gui) -> None:
    """Run one SUMO episode of a built scenario and summarise what was recorded.

    Example: drogon-sim simulate scen/urban --seconds 60 --gui
    """
    import numpy as np

    from scenarios.files import ScenarioFiles
    from sim.conventions import AgentClass
    from sim.recorder import RecordConfig, record_episode
    from sim.runner import SumoError

    try:
        files = ScenarioFiles.load(scenario_dir)
        tracks, ev = record_episode(
            files, seed, RecordConfig(warmup_s=warmup, duration_s=seconds), gui=gui
        )
    except (FileNotFoundError, ValueError, SumoError) as exc:
        raise click.ClickException(str(exc)) from exc
    present = tracks.valid.any(axis=1)
    per_class = np.bincount(tracks.agent_class[present], minlength=len(AgentClass))
    classes = ", ".join(f"{AgentClass(i).name.lower()} {n}" for i, n in enumerate(per_class) if n)
    click.echo(
        f"{files.name}: {tracks.num_frames} frames at 10 Hz, {int(present.sum())} agents "
        f"({classes}), {int(tracks.is_ego.sum())} egos, {len(ev.collisions)} collisions, "
        f"{len(ev.teleports)} teleports, {tracks.num_frames / max(ev.wall_s, 1e-9):,.0f} "
        "recorded frames/s"
    )
