"""SUMO's pedestrians in the ETH/UCY text format, for pretraining DROGON-E on synthetic walkers.

:func:`export_ethucy` reads every shard of a ``drogon-sim generate`` folder, keeps the
tracks of the pedestrians (SUMO persons on sidewalks and crossings), samples them every
0.4 s (ETH/UCY's 2.5 Hz) and writes ``frame_id ped_id x y`` files, one per episode and
24 m tile of the ground (:func:`pedestrian_rows`), frame ids in steps of 10 and positions
in metres in the world frame, as the Social-STGCNN copy of ETH/UCY has them. The files go to the leave-one-out layout the ETH/UCY reader knows,
``OUT/datasets/NAME/{train,val,test}/``, split by intersection with the same rule as
DROGON's own split (:func:`drogon.splits.split_of`), so that

    drogon-sim train --data ethucy:OUT --scene NAME --variant drogon-e --out runs/ped-pretrain

trains on them with the ETH/UCY protocol (obs 8, pred 12, occupancy BEV at 0.25 m, 25 grid
goals), and ``--init-from runs/ped-pretrain`` starts each real fold from those weights.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from drogon.data.ethucy import ETHUCY_DT_S
from drogon.splits import SPLITS, split_of
from scenarios.atomic import atomic_write_text
from sim.conventions import DT_S, AgentClass

FRAME_ID_STEP = 10
"""Frame-id step between annotations in the written files (as ETH/UCY's)."""
TILE_M = 24.0
"""Side of the ground tiles that get a file each (see :func:`pedestrian_rows`)."""


@dataclass
class EthUcyExport:
    """What :func:`export_ethucy` wrote.

    Attributes:
        files: split -> the files written.
        pedestrians: split -> pedestrians in those files.
        episodes_without_pedestrians: episodes skipped for having none.
    """

    files: dict[str, list[Path]] = field(default_factory=lambda: {s: [] for s in SPLITS})
    pedestrians: dict[str, int] = field(default_factory=lambda: dict.fromkeys(SPLITS, 0))
    episodes_without_pedestrians: int = 0


def pedestrian_rows(tracks, every: int, tile_m: float = TILE_M) -> dict[tuple[int, int], str]:
    """The ``frame_id ped_id x y`` lines of one episode's pedestrians, by square tile of
    the ground (``tile_m`` wide), every ``every``-th 10 Hz frame (frame id
    ``FRAME_ID_STEP * k`` for the k-th kept frame).

    An ETH/UCY window is drawn around the mean position of its pedestrians, on a 40 m
    grid; SUMO's pedestrians walk the whole length of the arms, far more than that apart.
    So each tile gets its own file, and each stretch of a pedestrian's track inside one
    tile is a pedestrian of its own there (ids count up per episode).

    Returns:
        ``{(tile_x, tile_y): text}``, empty if the episode has no pedestrians.
    """
    peds = np.flatnonzero(np.asarray(tracks.agent_class) == int(AgentClass.PEDESTRIAN))
    frames = np.arange(0, tracks.num_frames, every)
    rows: dict[tuple[int, int], list[tuple[int, int, float, float]]] = {}
    next_id = 1
    for row in peds:
        prev_tile, pid = None, 0
        for k, f in enumerate(frames):
            if not tracks.valid[row, f]:
                prev_tile = None
                continue
            x, y = (float(v) for v in tracks.xyz_m[row, f, :2])
            tile = (int(np.floor(x / tile_m)), int(np.floor(y / tile_m)))
            if tile != prev_tile:  # a new stretch: a new pedestrian id
                pid, next_id, prev_tile = next_id, next_id + 1, tile
            rows.setdefault(tile, []).append((FRAME_ID_STEP * k, pid, x, y))
    return {
        tile: "".join(f"{fr:.1f}\t{pid:.1f}\t{x:.3f}\t{y:.3f}\n" for fr, pid, x, y in sorted(r))
        for tile, r in sorted(rows.items())
    }


def export_ethucy(
    dataset: str | Path,
    out: str | Path,
    name: str = "synthped",
    split_seed: int = 0,
    fractions: tuple[float, float, float] = (0.8, 0.1, 0.1),
    progress: bool = True,
) -> EthUcyExport:
    """Write the pedestrians of a synthetic dataset as an ETH/UCY-format scene ``name``.

    Args:
        dataset: a folder written by ``drogon-sim generate``.
        out: output root; files go to ``out/datasets/<name>/<split>/``.
        name: the scene name to train with (``--scene``).
        split_seed, fractions: the by-intersection split (as DROGON's ``split_seed`` and
            ``split_fractions``).

    Raises:
        ValueError: a name that is not a plain folder name.
        DatasetError: ``dataset`` is not a generate folder (from :mod:`sim.dataset`).
    """
    from tqdm import tqdm

    from sim.dataset import SHARD_DIR, check_shard, load_dataset_json, read_tracks, shard_name

    if not name or "/" in name or name.startswith("."):
        raise ValueError(f"scene name {name!r}: expected a plain folder name")
    every = round(ETHUCY_DT_S / DT_S)
    root, out = Path(dataset), Path(out)
    meta = load_dataset_json(root)
    result = EthUcyExport()
    for ep in tqdm(meta["episodes"], desc="export ethucy", unit="ep", disable=not progress):
        path = root / SHARD_DIR / (shard_name(int(ep["episode"])) + ".h5")
        side, why = check_shard(path)
        if side is None:
            raise ValueError(f"shard {path} is not usable: {why}")
        tracks = read_tracks(path)
        by_tile = pedestrian_rows(tracks, every)
        if not by_tile:
            result.episodes_without_pedestrians += 1
            continue
        split = split_of(str(ep["scenario"]), split_seed, fractions)
        stem = f"{ep['scenario']}_{shard_name(int(ep['episode']))}"
        for (tx, ty), text in by_tile.items():
            dest = out / "datasets" / name / split / f"{stem}_tile{tx:+d}{ty:+d}.txt"
            dest.parent.mkdir(parents=True, exist_ok=True)
            atomic_write_text(dest, text)
            result.files[split].append(dest)
        peds = np.asarray(tracks.agent_class) == int(AgentClass.PEDESTRIAN)
        result.pedestrians[split] += int((peds & tracks.valid[:, ::every].any(axis=1)).sum())
    return result
