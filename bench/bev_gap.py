"""The BEV gap: one checkpoint on the same held-out windows with four kinds of frames.

Each window of a ``drogon-sim generate`` dataset (LiDAR frames) is evaluated as it was
stored, with the frames of the same windows from a second dataset made with
``--rasterizer analytic`` (same seed, so the same tracks), and with the frames the
closed loop draws for that window (:meth:`envs.bev.BevRenderer.track_window`, LiDAR
and analytic). The trajectories, agents and futures are the LiDAR dataset's in every
column, so the columns differ only in ``bev``, ``M`` and ``D``. Besides the ADE/FDE
tables (:func:`drogon.evaluate.evaluate`) it reports how each kind of frame and each
``M`` and ``D`` agree with the LiDAR dataset's (occupied-cell IoU, per-channel MAE and
correlation on cells both occupy).

Usage:
    python bench/bev_gap.py --lidar data/bevgap_lidar --analytic data/bevgap_analytic \
        [--ckpt checkpoints/drogon-small] [--json bench/results/bev_gap.json] \
        [--max-samples N] [--k 20]
    python bench/bev_gap.py --render bench/results/bev_gap.json   # the tables again
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import hashlib  # noqa: E402
import json  # noqa: E402
import logging  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from collections.abc import Sequence  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from scenarios.atomic import atomic_write_text  # noqa: E402

log = logging.getLogger("bev_gap")

SOURCES = ("dataset-lidar", "dataset-analytic", "closed-loop-lidar", "closed-loop-analytic")
"""Columns: where the frames of a window come from."""
REFERENCE = "dataset-lidar"
"""The frames the checkpoint is trained on; the others are compared with it."""
GOAL_REL = 0.03
"""Goal: closed-loop-frame error within 3 % of dataset-frame error at every horizon."""


def _agreement(ref: np.ndarray, other: np.ndarray) -> dict:
    """Occupied-cell IoU and per-channel MAE / Pearson r on cells both occupy.

    ``ref``, ``other``: ``(F, C, H, W)``; a cell is occupied where its last channel
    (density for BEV frames, the value itself for ``M`` and ``D``) is > 0.
    """
    occ_r, occ_o = ref[:, -1] > 0, other[:, -1] > 0
    union = (occ_r | occ_o).sum()
    both = occ_r & occ_o
    out = {"iou": float((occ_r & occ_o).sum() / max(union, 1)), "mae": [], "pearson_r": []}
    for c in range(ref.shape[1]):
        a, b = ref[:, c][both], other[:, c][both]
        out["mae"].append(float(np.abs(a - b).mean()) if a.size else None)
        ok = a.size > 2 and a.std() > 0 and b.std() > 0
        out["pearson_r"].append(float(np.corrcoef(a, b)[0, 1]) if ok else None)
    return out


class _Mean:
    """Running mean of nested agreement dicts (None entries skipped)."""

    def __init__(self) -> None:
        self.sums: dict = {}

    def add(self, d: dict) -> None:
        for k, v in d.items():
            vals = v if isinstance(v, list) else [v]
            s = self.sums.setdefault(k, [[0.0, 0] for _ in vals])
            for i, x in enumerate(vals):
                if x is not None and np.isfinite(x):
                    s[i][0] += x
                    s[i][1] += 1

    def result(self) -> dict:
        out = {}
        for k, s in self.sums.items():
            vals = [a / n if n else None for a, n in s]
            out[k] = vals if len(vals) > 1 or k != "iou" else vals[0]
        return out


class ClosedLoopFrames(Sequence):
    """The LiDAR dataset's samples with ``bev``, ``M``, ``D`` drawn by the closed loop.

    Args:
        base: the LiDAR :class:`sim.dataset.SyntheticDataset`.
        kind: the closed loop's frame source.
        tau: frames per window.
    """

    def __init__(self, base, kind: str, tau: int) -> None:
        self.base, self.kind, self.tau = base, kind, tau
        self.root = Path(base.root)
        self._renderers: dict = {}
        self._tracks: dict = {}
        self.cpu_s = 0.0
        self.windows = 0

    def __len__(self) -> int:
        return len(self.base)

    def _renderer(self, scenario: str):
        from envs.bev import BevRenderer
        from scenarios.scene import StaticScene
        from sim.bev import BevConfig
        from sim.dataset import SCENARIO_DIR

        if scenario not in self._renderers:
            grid = BevConfig(**self.base.config["windows"]["grid"]).grid
            scene = StaticScene.load(self.root / SCENARIO_DIR / scenario / "static_scene.json")
            self._renderers[scenario] = BevRenderer(scene, grid, self.kind)
        return self._renderers[scenario]

    def _episode_tracks(self, episode: int):
        from sim.dataset import SHARD_DIR, read_tracks, shard_name

        if episode not in self._tracks:
            self._tracks = {
                episode: read_tracks(self.root / SHARD_DIR / f"{shard_name(episode)}.h5")
            }
        return self._tracks[episode]

    def __getitem__(self, i: int):
        s = self.base[i]
        m = s.meta
        t0 = time.process_time()
        tracks = self._episode_tracks(int(m["episode"]))
        bev, sm, nd, wfl = self._renderer(m["scenario"]).track_window(
            tracks, int(m["ego_row"]), int(m["start"]), self.tau
        )
        self.cpu_s += time.process_time() - t0
        self.windows += 1
        if not np.allclose(wfl, s.world_from_local, atol=1e-4):
            raise AssertionError(f"sample {i}: the closed-loop local frame differs")
        return dataclasses.replace(s, bev=bev, static_map=sm, nondrivable=nd)


def _same_windows(a, b, n: int) -> None:
    """The two datasets hold the same windows with the same tracks (spot check)."""
    if len(a) != len(b):
        raise SystemExit(f"the datasets differ in size: {len(a)} and {len(b)} samples")
    for i in sorted({0, n // 2, n - 1}):
        sa, sb = a[i], b[i]
        ka = (sa.meta["episode"], sa.meta["ego_row"], sa.meta["start"])
        kb = (sb.meta["episode"], sb.meta["ego_row"], sb.meta["start"])
        if ka != kb or not np.array_equal(sa.future_xy_m, sb.future_xy_m):
            raise SystemExit(f"sample {i} is window {ka} in one dataset and {kb} in the other")


class _Cached(Sequence):
    """Materialize a sample sequence once (every method reads every sample)."""

    def __init__(self, items: list) -> None:
        self.items = items

    def __len__(self) -> int:
        return len(self.items)

    def __getitem__(self, i: int):
        return self.items[i]


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def measure(args: argparse.Namespace) -> dict:
    import torch

    from drogon.checkpoint import read_metadata
    from drogon.evaluate import checkpoint_methods, const_vel_method, evaluate
    from sim.dataset import SyntheticDataset

    torch.set_num_threads(args.threads)
    cfg = read_metadata(args.ckpt)[0]
    lidar = SyntheticDataset(args.lidar)
    analytic = SyntheticDataset(args.analytic)
    n = len(lidar) if args.max_samples is None else min(args.max_samples, len(lidar))
    _same_windows(lidar, analytic, len(lidar))
    # Every stride-th window, so a capped run still covers every episode.
    idx = np.unique(np.linspace(0, len(lidar) - 1, n).round().astype(int)).tolist()
    methods = checkpoint_methods(args.ckpt, k=args.k, seed=0) + [
        const_vel_method(cfg.delta, cfg.dt_s)
    ]
    half = 0.5 * cfg.extent_m
    results, agreement, render = {}, {}, {}
    ref_items = [lidar[i] for i in idx]
    for src in SOURCES:
        t0 = time.perf_counter()
        if src == REFERENCE:
            items = ref_items
        elif src == "dataset-analytic":
            items = [
                dataclasses.replace(
                    r, bev=a.bev, static_map=a.static_map, nondrivable=a.nondrivable
                )
                for r, a in zip(ref_items, (analytic[i] for i in idx), strict=True)
            ]
        else:
            cl = ClosedLoopFrames(lidar, src.removeprefix("closed-loop-"), cfg.tau)
            items = []
            for j, i in enumerate(idx):
                items.append(cl[i])
                if (j + 1) % 50 == 0:
                    log.info("%s: %d/%d windows drawn", src, j + 1, len(idx))
            render[src] = {"cpu_s_per_window": cl.cpu_s / max(cl.windows, 1)}
        acc = {"bev": _Mean(), "static_map": _Mean(), "nondrivable": _Mean()}
        if src != REFERENCE:
            for r, s in zip(ref_items, items, strict=True):
                acc["bev"].add(_agreement(r.bev, s.bev))
                acc["static_map"].add(_agreement(r.static_map[None], s.static_map[None]))
                acc["nondrivable"].add(_agreement(r.nondrivable[None], s.nondrivable[None]))
            agreement[src] = {k: v.result() for k, v in acc.items()}
        log.info(
            "%s: %d windows ready in %.0f s; evaluating", src, len(items), time.perf_counter() - t0
        )
        ms = methods if src == REFERENCE else [m for m in methods if m.name != "Const-Vel"]
        results[src] = evaluate(
            ms, _Cached(items), batch_size=8, dt_s=cfg.dt_s, progress=False, half_extent_m=half
        )
        log.info("%s evaluated in %.0f s", src, time.perf_counter() - t0)
    ckpt = Path(args.ckpt)
    ckpt_file = ckpt / "model.safetensors" if ckpt.is_dir() else ckpt
    return {
        "command": "python " + " ".join(sys.argv),
        "checkpoint": str(args.ckpt),
        "checkpoint_sha256": _sha256(ckpt_file),
        "data": {"lidar": str(args.lidar), "analytic": str(args.analytic)},
        "num_windows": len(idx),
        "windows_in_data": len(lidar),
        "k": args.k,
        "agents": "in-grid",
        "sources": list(SOURCES),
        "reference": REFERENCE,
        "results": results,
        "agreement_with_reference": agreement,
        "render": render,
        "gap": gaps(results),
    }


def gaps(results: dict) -> dict:
    """Per source and row, the relative ADE/FDE change against the reference per horizon."""
    ref = results[REFERENCE]
    out: dict = {}
    for src, rows in results.items():
        if src == REFERENCE:
            continue
        out[src] = {}
        for name, e in rows.items():
            if name not in ref:
                continue
            cell = {}
            for metric in ("ade_m", "fde_m"):
                cell[metric] = {
                    h: (e[metric][h] / ref[name][metric][h] - 1.0)
                    for h in ref[name][metric]
                    if e[metric].get(h) and ref[name][metric][h]
                }
            worst = max(abs(v) for m in cell.values() for v in m.values())
            cell["worst_abs_rel"] = worst
            cell["within_goal"] = worst <= GOAL_REL
            out[src][name] = cell
    return out


def markdown(res: dict) -> str:
    """ADE / FDE per horizon, one column group per frame source, then the agreement."""
    from drogon.metrics import HORIZONS_S, horizon_key

    srcs = res["sources"]
    rows = list(res["results"][REFERENCE])
    lines = []
    for metric, title in (("ade_m", "ADE"), ("fde_m", "FDE")):
        head = " | ".join(f"{s}" for s in srcs)
        lines.append(f"| {title} (m) | horizon | {head} |")
        lines.append("|---" * (len(srcs) + 2) + "|")
        for name in rows:
            for h in HORIZONS_S:
                key = horizon_key(h)
                cells = []
                for s in srcs:
                    e = res["results"][s].get(name)
                    if e is None or e[metric].get(key) is None:
                        cells.append("-")
                        continue
                    v = e[metric][key]
                    g = res["gap"].get(s, {}).get(name, {}).get(metric, {}).get(key)
                    cells.append(f"{v:.3f}" + ("" if g is None else f" ({100 * g:+.1f} %)"))
                lines.append(f"| {name} | {h:.0f} s | " + " | ".join(cells) + " |")
        lines.append("")
    lines.append(
        "| agreement with dataset-lidar | BEV IoU | height r | intensity r | "
        "density r | M IoU | M MAE | M r | D IoU |"
    )
    lines.append("|---" * 9 + "|")
    for s, a in res["agreement_with_reference"].items():
        b, m, d = a["bev"], a["static_map"], a["nondrivable"]

        def f(x):
            return "-" if x is None else f"{x:.3f}"

        lines.append(
            f"| {s} | {f(b['iou'])} | {f(b['pearson_r'][0])} | {f(b['pearson_r'][1])} | "
            f"{f(b['pearson_r'][2])} | {f(m['iou'])} | {f(m['mae'][0])} | "
            f"{f(m['pearson_r'][0])} | {f(d['iou'])} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--lidar", type=Path, help="the LiDAR dataset (generate folder)")
    ap.add_argument("--analytic", type=Path, help="the same windows, --rasterizer analytic")
    ap.add_argument("--render", type=Path, default=None, help="print the tables of a JSON")
    ap.add_argument("--ckpt", default="checkpoints/drogon-small")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--max-samples", type=int, default=None)
    ap.add_argument("--k", type=int, default=20)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args(argv)
    if args.render is not None:
        print(markdown(json.loads(args.render.read_text())))
        return
    if args.lidar is None or args.analytic is None:
        ap.error("--lidar and --analytic are required (or --render JSON)")
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s")
    res = measure(args)
    print(markdown(res))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(args.json, json.dumps(res, indent=1, sort_keys=True))
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
