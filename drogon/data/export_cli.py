"""``drogon-sim export``: a synthetic dataset in a real dataset's layout.

``--format ethucy``: the pedestrians, as ETH/UCY text files
(:mod:`drogon.data.ethucy_export`). ``--format h3d``: each (episode, ego) becomes one ``scenario_NNN`` folder: per frame the ego's
simulated HDL-64E cloud (PLY, sensor frame, fields x y z radius confidence with
``radius`` = intensity as in H3D), the labels of every other agent in the sensor
frame, odometry and GPS; plus ``zones.json`` and ``drivable_polygons.json`` of
the intersection. The clouds are re-cast with the seeds generation used, so they
are the scans the dataset's BEV frames were projected from.
"""

from __future__ import annotations

from pathlib import Path

import click
import numpy as np

from drogon.data.h3d_export import labels_from_tracks, write_scenario


def export_h3d(
    dataset: str | Path,
    out: str | Path,
    layout: str = "flat",
    max_frames: int | None = None,
    every: int = 1,
    progress: bool = True,
) -> list[Path]:
    """Write every ego drive of a synthetic dataset in the H3D layout. Returns the folders."""
    from tqdm import tqdm

    from scenarios.files import ScenarioFiles
    from scenarios.scene import StaticScene
    from scenarios.zones import Zones
    from sim.dataset import (
        DATASET_JSON,
        SCENARIO_DIR,
        SHARD_DIR,
        load_dataset_json,
        read_tracks,
        shard_name,
    )
    from sim.drivable import road_polygons
    from sim.generate import GenerateConfig
    from sim.samples import LidarRenderer

    root, out = Path(dataset), Path(out)
    meta = load_dataset_json(root)
    cfg = GenerateConfig.from_dict(meta["config"], where=f"{root / DATASET_JSON}: config")
    if every < 1:
        raise ValueError(f"--every must be >= 1, got {every}")
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    eps = meta["episodes"]
    for ep in tqdm(eps, desc="export", unit="ep", disable=not progress):
        tracks = read_tracks(root / SHARD_DIR / (shard_name(int(ep["episode"])) + ".h5"))
        files = ScenarioFiles.load(root / SCENARIO_DIR / ep["scenario"])
        zones = Zones.load(files.zones)
        road = road_polygons(StaticScene.load(files.static_scene))
        renderer = LidarRenderer(files, tracks, cfg.lidar, int(ep["seed"]), cfg.windows)
        for ego in np.flatnonzero(tracks.is_ego):
            labels, odom, ok = labels_from_tracks(
                tracks, int(ego), _mount_height(cfg), with_zone=True
            )
            frames = np.flatnonzero(ok)[::every]
            if max_frames is not None:
                frames = frames[:max_frames]
            clouds = [renderer.scan(int(ego), int(f))[0] for f in frames]
            d = out / f"scenario_{len(written):03d}"
            write_scenario(
                d,
                clouds,
                [labels[f] for f in frames],
                odom[frames],
                layout=layout,
                zones=zones,
                drivable_polygons=road,
            )
            written.append(d)
    return written


def _mount_height(cfg) -> float:
    from sim.lidar import LidarConfig

    return LidarConfig.from_dict(cfg.lidar).mount_height_m


@click.command("export")
@click.argument("dataset", type=click.Path(exists=True, file_okay=False))
@click.option(
    "--format", "fmt", type=click.Choice(["h3d", "ethucy"]), default="h3d", show_default=True
)
@click.option("--out", type=click.Path(file_okay=False), required=True)
@click.option(
    "--scene",
    default="synthped",
    show_default=True,
    help="ethucy: the scene name the files are written under (train with --scene NAME).",
)
@click.option(
    "--layout", type=click.Choice(["flat", "subfolder"]), default="flat", show_default=True
)
@click.option("--max-frames", type=int, default=None, help="At most this many frames per drive.")
@click.option("--every", type=int, default=1, show_default=True, help="Keep every N-th frame.")
def export(dataset, fmt, out, scene, layout, max_frames, every) -> None:
    """Write a synthetic dataset in the H3D/HID layout (PLY clouds, labels, odometry), or
    its pedestrians as ETH/UCY text files (``--format ethucy``).

    Examples: drogon-sim export data/demo --format h3d --out data/demo_h3d --max-frames 100;
    drogon-sim export data/synth150 --format ethucy --out data/synthped
    """
    from sim.dataset import DatasetError

    if fmt == "ethucy":
        from drogon.data.ethucy_export import export_ethucy

        try:
            res = export_ethucy(dataset, out, name=scene)
        except (DatasetError, ValueError) as exc:
            raise click.ClickException(str(exc)) from exc
        for split, files in res.files.items():
            click.echo(
                f"{split}: {len(files)} files, {res.pedestrians[split]} pedestrians in "
                f"{Path(out) / 'datasets' / scene / split}"
            )
        click.echo(f"{res.episodes_without_pedestrians} episodes without pedestrians")
        return
    try:
        dirs = export_h3d(dataset, out, layout=layout, max_frames=max_frames, every=every)
    except (DatasetError, ValueError) as exc:
        raise click.ClickException(str(exc)) from exc
    click.echo(f"{len(dirs)} scenario folders in {out}")
