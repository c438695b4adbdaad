"""SUMO's pedestrians in the ETH/UCY text format, for pretraining DROGON-E on synthetic walkers.

:func:`export_ethucy` reads every shard of a ``drogon-sim generate`` folder, keeps the
tracks of the pedestrians (SUMO persons on sidewalks and crossings), samples them every
0.4 s (ETH/UCY's 2.5 Hz) and writes one ``frame_id ped_id x y`` file per episode, frame
ids in steps of 10 and positions in metres in the world frame, as the Social-STGCNN copy
of ETH/UCY has them. The files go to the leave-one-out layout the ETH/UCY reader knows,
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


def pedestrian_rows(tracks, every: int) -> str:
    """The ``frame_id ped_id x y`` lines of one episode's pedestrians, every ``every``-th
    10 Hz frame (frame id ``FRAME_ID_STEP * k`` for the k-th kept frame). Empty if none."""
    peds = np.flatnonzero(np.asarray(tracks.agent_class) == int(AgentClass.PEDESTRIAN))
    lines = []
    frames = range(0, tracks.num_frames, every)
    for k, f in enumerate(frames):
        for pid, row in enumerate(peds, start=1):
            if tracks.valid[row, f]:
                x, y = tracks.xyz_m[row, f, :2]
                lines.append(f"{FRAME_ID_STEP * k:.1f}\t{pid:.1f}\t{x:.3f}\t{y:.3f}")
    return "\n".join(lines) + ("\n" if lines else "")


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
        text = pedestrian_rows(tracks, every)
        if not text:
            result.episodes_without_pedestrians += 1
            continue
        split = split_of(str(ep["scenario"]), split_seed, fractions)
        dest = (
            out
            / "datasets"
            / name
            / split
            / f"{ep['scenario']}_{shard_name(int(ep['episode']))}.txt"
        )
        dest.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(dest, text)
        result.files[split].append(dest)
        peds = np.asarray(tracks.agent_class) == int(AgentClass.PEDESTRIAN)
        result.pedestrians[split] += int((peds & tracks.valid[:, ::every].any(axis=1)).sum())
    return result
