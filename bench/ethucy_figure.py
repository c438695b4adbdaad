"""ETH/UCY prediction figure: a window of each left-out scene with its fold's 20 samples.

Usage::

    .venv/bin/python bench/ethucy_figure.py --ckpt runs/ethucy --out docs/img/ethucy_samples.png
    .venv/bin/python bench/ethucy_figure.py --ckpt runs/ethucy-ft3x --goal-temperature 2 \
        --latent-scale 12 --out docs/img/ethucy_finetuned.png

``--ckpt`` takes what ``drogon-sim evaluate --data ethucy:PATH --ckpt`` takes (a folder of
``<scene>/`` runs, or ``SCENE=CKPT`` entries). Each panel is one test window of a scene,
predicted by the checkpoint trained without that scene: the rasterized pedestrians of
t0 (gray), past tracks (solid), ground truth (white dashed) and the K samples (thin).
The window shown is, among those with 2-5 pedestrians, the one whose pedestrians move
the farthest (deterministic, not picked by the model's error).
"""

from __future__ import annotations

import logging
from pathlib import Path

import click
import numpy as np

from drogon.cli import sampling_options
from drogon.data.ethucy import ETHUCY_SCENES, load_ethucy
from drogon.data.protocol import BEST_OF_K, fold_checkpoints, min_ade_fde
from scenarios.atomic import atomic_path

log = logging.getLogger(__name__)

DEFAULT_DATA = Path(__file__).resolve().parents[1].parent / "shared/data/ethucy/datasets"


def pick_window(samples, min_peds: int = 2, max_peds: int = 5) -> int:
    """Index of the window with 2-5 targets whose mean travelled distance is largest."""
    best, best_d = 0, -1.0
    for i in range(len(samples)):
        xy = samples.window_xy(i)  # (N, 20, 2) world
        if not min_peds <= xy.shape[0] <= max_peds:
            continue
        d = float(np.linalg.norm(np.diff(xy, axis=1), axis=-1).sum(axis=1).mean())
        if d > best_d:
            best, best_d = i, d
    return best


def render(
    data: Path,
    ckpts: list[str],
    out: Path,
    k: int = BEST_OF_K,
    seed: int = 0,
    goal_temperature: float = 1.0,
    latent_scale: float = 1.0,
) -> Path:
    """Draw one panel per scene with a checkpoint; write ``out`` (PNG) atomically.
    ``goal_temperature``, ``latent_scale``: Prob-K's sampling (``drogon-sim evaluate
    --goal-temperature --latent-scale``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from drogon.predictor import DrogonPredictor
    from sim.conventions import BevGrid
    from sim.render import draw_paper_style

    folds = fold_checkpoints(ckpts)
    scenes = [s for s in ETHUCY_SCENES if s in folds]
    if not scenes:
        raise click.UsageError("no fold checkpoint found in --ckpt")
    fig, axes = plt.subplots(1, len(scenes), figsize=(3.2 * len(scenes), 3.5), squeeze=False)
    for ax, scene in zip(axes[0], scenes, strict=True):
        test = load_ethucy(data, scene, "test")
        i = pick_window(test)
        sample = test[i]
        pred = DrogonPredictor.from_checkpoint(
            folds[scene], mode="prob", seed=seed, goal_temperature=goal_temperature,
            latent_scale=latent_scale,
        )  # fmt: skip
        traj = pred.predict(sample, k).trajectories_m  # (N, K, 12, 2)
        ade, fde = min_ade_fde(traj, sample.future_xy_m, sample.future_valid)
        res = float(sample.meta["bev_res_m"])
        grid = BevGrid(int(sample.meta["bev_size_px"]), res)
        draw_paper_style(ax, sample, grid, predictions=traj)
        pts = np.concatenate(
            [
                sample.past_xy_m.reshape(-1, 2),
                sample.future_xy_m.reshape(-1, 2),
                traj.reshape(-1, 2),
            ]
        )
        lo, hi = np.percentile(pts, 1, axis=0), np.percentile(pts, 99, axis=0)
        c, half = 0.5 * (lo + hi), 0.5 * float(np.max(hi - lo)) + 2.0
        ax.set_xlim(c[0] - half, c[0] + half)
        ax.set_ylim(c[1] - half, c[1] + half)
        ax.set_title(
            f"{scene} (frame {sample.meta['t0_frame']}): minADE {ade.mean():.2f} / "
            f"minFDE {fde.mean():.2f} m",
            fontsize=8,
        )
    fig.suptitle(
        f"DROGON-E on ETH/UCY, leave-one-out: past 3.2 s (solid), truth 4.8 s (white dashed), "
        f"{k} samples (thin)"
        + (f", goal temperature {goal_temperature:g}" if goal_temperature != 1.0 else "")
        + (f", latent scale {latent_scale:g}" if latent_scale != 1.0 else ""),
        fontsize=9,
    )
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    try:
        with atomic_path(out) as tmp:  # the temporary name ends in .tmp: name the format
            fig.savefig(tmp, dpi=110, format="png")
    finally:
        plt.close(fig)
    return out


@click.command()
@click.option(
    "--data",
    type=click.Path(exists=True, file_okay=False, path_type=Path),
    default=DEFAULT_DATA if DEFAULT_DATA.is_dir() else None,
    required=not DEFAULT_DATA.is_dir(),
    help="ETH/UCY datasets folder holding <scene>/{train,val,test}/.",
)
@click.option("--ckpt", "ckpts", multiple=True, required=True, help="As drogon-sim evaluate.")
@click.option("--out", type=click.Path(dir_okay=False, path_type=Path), required=True)
@click.option("--k", default=BEST_OF_K, show_default=True)
@click.option("--seed", default=0, show_default=True)
@sampling_options
def main(
    data: Path,
    ckpts: tuple[str, ...],
    out: Path,
    k: int,
    seed: int,
    goal_temperature: float,
    latent_scale: float,
) -> None:
    """Write the ETH/UCY samples figure."""
    import torch

    torch.set_num_threads(1)
    path = render(data, list(ckpts), out, k, seed, goal_temperature, latent_scale)
    click.echo(f"wrote {path}")


if __name__ == "__main__":
    main()
