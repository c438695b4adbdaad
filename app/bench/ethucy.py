"""ETH/UCY Const-Vel table and reader timings.

Usage::

    python -m app.bench.ethucy [--data PATH] [--json FILE]

(``python bench/bench_ethucy.py`` is the same.)

Prints the leave-one-out table (best-of-20 minADE/minFDE per pedestrian,
metres; Const-Vel from the last observed step), the window and pedestrian
counts, and how fast windows are read and rasterized into SceneSamples.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import click

from drogon.data.ethucy import ETHUCY_SCENES, load_ethucy
from drogon.data.protocol import (
    const_vel_predict,
    evaluate_ethucy,
    format_table,
    results_as_dicts,
    trajectory_only,
)

DEFAULT_DATA = Path(__file__).resolve().parents[2].parent / "shared/data/ethucy/datasets"
"""``../shared/data/ethucy/datasets`` beside the source checkout (``DROGON_ETHUCY`` in
``drogon-sim bench`` points elsewhere)."""


def measure_ethucy(data: Path, timing_windows: int = 200) -> dict:
    """Const-Vel over the five test scenes, and per-scene reader timings.

    Args:
        data: ETH/UCY ``datasets`` folder holding ``<scene>/{train,val,test}/``.
        timing_windows: train windows read per scene for the SceneSample timing.

    Returns:
        ``rows`` (:class:`drogon.data.protocol.SceneResult` list, last one the average),
        ``eval_s`` (read + window + predict, all scenes) and ``timings``
        (scene -> ``train_windows``, ``load_s``, ``sample_ms``).
    """
    t = time.perf_counter()
    rows = evaluate_ethucy(data, const_vel_predict, config=trajectory_only(), progress=False)
    t_eval = time.perf_counter() - t
    timings = {}
    for scene in ETHUCY_SCENES:
        t = time.perf_counter()
        ds = load_ethucy(data, scene, "train")
        t_load = time.perf_counter() - t
        n = min(len(ds), timing_windows)
        t = time.perf_counter()
        for i in range(n):
            ds[i]
        per = (time.perf_counter() - t) / max(n, 1)
        timings[scene] = {"train_windows": len(ds), "load_s": t_load, "sample_ms": 1e3 * per}
    return {"rows": rows, "eval_s": t_eval, "timings": timings}


@click.command()
@click.option(
    "--data",
    "data",
    type=click.Path(exists=True, file_okay=False, path_type=Path),
    default=DEFAULT_DATA if DEFAULT_DATA.is_dir() else None,
    required=not DEFAULT_DATA.is_dir(),
    help="ETH/UCY datasets folder holding <scene>/{train,val,test}/.",
)
@click.option("--json", "json_path", type=click.Path(path_type=Path), help="Write results here.")
def main(data: Path, json_path: Path | None) -> None:
    """Const-Vel on the five ETH/UCY test scenes, and reader throughput."""
    m = measure_ethucy(data)
    rows, timings = m["rows"], m["timings"]
    click.echo("ETH/UCY leave-one-out, obs 8 / pred 12 (0.4 s), best-of-20 per pedestrian (m)")
    click.echo(format_table({"Const-Vel": rows}))
    click.echo(f"Const-Vel over all scenes: {m['eval_s']:.2f} s (read + window + predict)")
    for scene, tm in timings.items():
        click.echo(
            f"{scene:<6} train: {tm['train_windows']:5d} windows, load {tm['load_s']:.2f} s, "
            f"SceneSample with BEV {tm['sample_ms']:.2f} ms"
        )
    if json_path is not None:
        payload = {"const_vel": results_as_dicts(rows), "timings": timings}
        json_path.write_text(json.dumps(payload, indent=2))


if __name__ == "__main__":
    main()
