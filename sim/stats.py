"""Dataset statistics in the spirit of the paper's dataset table.

Interactions are counted per episode from the recorded tracks:

* a **conflict** is a pair of vehicles whose paths cross inside the junction
  (zone 0) with headings at least :data:`CONFLICT_MIN_ANGLE_RAD` apart and a
  post-encroachment time (PET) below :data:`CONFLICT_PET_S`;
* a **near miss** is a pair of vehicles, both moving, whose centres come within
  :data:`NEAR_MISS_DIST_M` of each other's box edges at the same frame without
  a recorded collision.
"""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import numpy as np

from sim.conventions import DT_S, AgentClass
from sim.dataset import SHARD_DIR, check_shard, load_dataset_json, read_tracks, shard_name
from sim.tracks import Tracks

CONFLICT_PET_S = 2.0
"""Post-encroachment time below which two crossing paths count as a conflict (s)."""
CONFLICT_CELL_M = 1.5
"""Two paths 'cross' where points of both lie within this distance (m)."""
CONFLICT_MIN_ANGLE_RAD = np.deg2rad(30.0)
"""Minimum heading difference for a crossing (not a car following another)."""
NEAR_MISS_DIST_M = 1.0
"""Gap between boxes (approximated by centre distance minus half-widths) for a near miss (m)."""
NEAR_MISS_MIN_SPEED_MPS = 1.0

_VEHICLE = [c for c in AgentClass if c not in (AgentClass.PEDESTRIAN, AgentClass.ANIMAL)]


def _discs(tracks: Tracks, rows: np.ndarray, f: int) -> tuple[np.ndarray, np.ndarray]:
    """Cover each box with three discs of radius half its width along its length."""
    c = tracks.xyz_m[rows, f, :2].astype(np.float64)
    yaw = tracks.yaw_rad[rows, f].astype(np.float64)
    half_l = 0.5 * tracks.size_m[rows, 0].astype(np.float64)
    r = 0.5 * tracks.size_m[rows, 1].astype(np.float64)
    off = np.maximum(half_l - r, 0.0)[:, None] * np.array([-1.0, 0.0, 1.0])[None]  # (R, 3)
    heading = np.stack([np.cos(yaw), np.sin(yaw)], axis=-1)  # (R, 2)
    return c[:, None] + off[..., None] * heading[:, None], r


def interactions(tracks: Tracks) -> dict[str, int]:
    """Count conflicts and near misses of one episode (vehicles only)."""
    veh = np.isin(tracks.agent_class, [int(c) for c in _VEHICLE])
    # Conflicts: points inside the junction.
    inj = tracks.valid & (tracks.zone == 0) & veh[:, None]
    a_idx, t_idx = np.nonzero(inj)
    conflicts: set[tuple[int, int]] = set()
    if a_idx.size > 1:
        xy = tracks.xyz_m[a_idx, t_idx, :2].astype(np.float64)
        yaw = tracks.yaw_rad[a_idx, t_idx].astype(np.float64)
        t = t_idx * DT_S
        for s in range(0, a_idx.size, 2048):
            d = np.linalg.norm(xy[s : s + 2048, None] - xy[None], axis=-1)
            dyaw = np.abs((yaw[s : s + 2048, None] - yaw[None] + np.pi) % (2 * np.pi) - np.pi)
            dt = np.abs(t[s : s + 2048, None] - t[None])
            hit = (
                (d < CONFLICT_CELL_M)
                & (dyaw > CONFLICT_MIN_ANGLE_RAD)
                & (dt < CONFLICT_PET_S)
                & (a_idx[s : s + 2048, None] < a_idx[None])
            )
            i, j = np.nonzero(hit)
            conflicts.update(zip(a_idx[s + i].tolist(), a_idx[j].tolist(), strict=True))
    # Near misses: same frame, both moving, boxes (as 3 discs each) closer than the threshold.
    near: set[tuple[int, int]] = set()
    moving = tracks.valid & veh[:, None] & (tracks.speed_mps > NEAR_MISS_MIN_SPEED_MPS)
    for f in range(tracks.num_frames):
        rows = np.flatnonzero(moving[:, f])
        if rows.size < 2:
            continue
        discs, radius = _discs(tracks, rows, f)  # (R, 3, 2), (R,)
        d = np.linalg.norm(discs[:, None, :, None] - discs[None, :, None, :], axis=-1)
        gap = d.min(axis=(2, 3)) - radius[:, None] - radius[None]
        i, j = np.nonzero(np.triu(gap < NEAR_MISS_DIST_M, k=1))
        near.update(zip(rows[i].tolist(), rows[j].tolist(), strict=True))
    return {"conflicts": len(conflicts), "near_misses": len(near)}


def dataset_stats(root: str | Path) -> dict:
    """Compute the statistics of a generated dataset."""
    root = Path(root)
    meta = load_dataset_json(root)
    per_class_agents: Counter = Counter()
    frames = 0
    samples = agent_samples = 0
    collisions = 0
    durations: list[float] = []
    zone_hist: Counter = Counter()
    inter = Counter()
    episodes = 0
    bad = []
    scen_used = set()
    for ep in meta["episodes"]:
        p = root / SHARD_DIR / (shard_name(int(ep["episode"])) + ".h5")
        side, why = check_shard(p)
        if side is None:
            bad.append(f"{p.name}: {why}")
            continue
        episodes += 1
        scen_used.add(ep["scenario"])
        tr = read_tracks(p)
        frames += tr.num_frames
        samples += side["num_samples"]
        agent_samples += side["num_agent_samples"]
        collisions += side.get("collisions", 0)
        n_valid = tr.valid.sum(axis=1)
        for c, n in zip(tr.agent_class.tolist(), n_valid.tolist(), strict=True):
            if n:
                per_class_agents[AgentClass(c).name.lower()] += 1
                durations.append(n * DT_S)
        inter.update(interactions(tr))
        if side["num_samples"]:
            import h5py

            with h5py.File(p, "r") as f:
                zone_hist.update(f["samples/zone"][()].tolist())
    dur = np.array(durations) if durations else np.zeros(1)
    return {
        "dataset": str(root),
        "scenarios": len(scen_used),
        "intersections": len(scen_used),
        "episodes": episodes,
        "frames": frames,
        "sampling_rate_hz": round(1.0 / DT_S, 3),
        "samples": samples,
        "agent_samples": agent_samples,
        "tracks_per_class": dict(sorted(per_class_agents.items())),
        "tracks": int(sum(per_class_agents.values())),
        "track_duration_s": {
            "mean": round(float(dur.mean()), 2),
            "median": round(float(np.median(dur)), 2),
            "max": round(float(dur.max()), 2),
        },
        "zone_labels": {str(k): int(v) for k, v in sorted(zone_hist.items())},
        "collisions": collisions,
        "conflicts": int(inter["conflicts"]),
        "near_misses": int(inter["near_misses"]),
        "unusable_shards": bad,
    }


def stats_markdown(s: dict) -> str:
    rows = [
        ("Scenarios", s["scenarios"]),
        ("Intersections", s["intersections"]),
        ("Episodes", s["episodes"]),
        ("Frames", f"{s['frames']:,}"),
        ("Sampling rate", f"{s['sampling_rate_hz']:g} Hz"),
        ("Tracks (all classes)", f"{s['tracks']:,}"),
        *[(f"  {k}", f"{v:,}") for k, v in s["tracks_per_class"].items()],
        (
            "Track duration mean / median / max",
            "{mean} / {median} / {max} s".format(**s["track_duration_s"]),
        ),
        ("Samples (scene windows)", f"{s['samples']:,}"),
        ("Agent samples", f"{s['agent_samples']:,}"),
        (
            "Zone labels 0/1/2/3/4",
            " / ".join(str(s["zone_labels"].get(str(z), 0)) for z in range(5)),
        ),
        ("Collisions", s["collisions"]),
        (f"Conflicts (PET < {CONFLICT_PET_S:g} s)", s["conflicts"]),
        (f"Near misses (gap < {NEAR_MISS_DIST_M:g} m)", s["near_misses"]),
    ]
    lines = ["| | |", "|---|---|"] + [f"| {k} | {v} |" for k, v in rows]
    if s["unusable_shards"]:
        lines.append(f"\n{len(s['unusable_shards'])} unusable shard(s): {s['unusable_shards'][:3]}")
    return "\n".join(lines)


def write_json(s: dict, path: str | Path) -> None:
    Path(path).write_text(json.dumps(s, indent=1))
