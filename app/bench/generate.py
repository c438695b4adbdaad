"""Generation speed with LiDAR BEV samples, extrapolated to a HID-scale training set.

Runs ``drogon-sim generate`` (through :func:`sim.generate.generate`) on
``random:N`` sampled intersections, one episode each, with the settings of the
HID-scale training set (``record.duration_s=40``, ``record.max_egos=6``, default
LiDAR and windows), ``--workers`` processes, scenario builds included. The wall
time per frame is extrapolated to :data:`HID_FRAMES` frames (150 intersections of
400 frames: 60,000 >= 59,400). The worker processes' CPU time per frame is
reported too: divided by the worker count it is what a quiet machine would take,
which the wall time is not when other jobs share the cores (the load average at
the start and end is recorded).

Usage:
    python -m app.bench.generate [--episodes 8] [--workers 2] [--json bench/results/generate.json]

(``python bench/bench_generate.py`` is the same.)
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import tempfile
import time
from pathlib import Path

HID_FRAMES = 59_400
"""Frames of a HID-scale training set (the goal of the generation benchmark)."""
GOAL_MIN = 30.0
"""HID-scale generation with LiDAR samples must take at most this many minutes on 2 cores."""
HID_RECORD = {"duration_s": 40.0, "max_egos": 6}
"""The record settings of the HID-scale training set (150 episodes x 400 frames)."""


def _children_cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def measure_generation(
    episodes: int = 8,
    workers: int = 2,
    seed: int = 1000,
    record: dict | None = None,
    progress: bool = False,
) -> dict:
    """Time a LiDAR generation run of ``episodes`` sampled intersections.

    Args:
        episodes: sampled intersections (``random:N``), one episode each.
        workers: worker processes.
        seed: dataset seed (another seed than the training set's, so nothing is cached).
        record: ``RecordConfig`` fields (default :data:`HID_RECORD`).
        progress: show the progress bar.

    Returns:
        ``wall_s`` (builds included), ``frames``, ``samples``, ``worker_cpu_s``
        (CPU of the worker processes; the parent's own CPU in ``parent_cpu_s``),
        the extrapolations ``hid_wall_min`` and ``hid_quiet_min`` to
        :data:`HID_FRAMES` frames, and the load averages.
    """
    from sim.generate import GenerateConfig, generate

    cfg = GenerateConfig.from_dict({"record": dict(record or HID_RECORD)})
    load0 = os.getloadavg()[0]
    with tempfile.TemporaryDirectory(prefix="bench_generate_") as tmp:
        cpu0, pcpu0 = _children_cpu_s(), time.process_time()
        t = time.perf_counter()
        s = generate(
            f"random:{episodes}",
            episodes,
            Path(tmp) / "data",
            seed=seed,
            workers=workers,
            config=cfg,
            progress=progress,
        )
        wall = time.perf_counter() - t
        cpu = _children_cpu_s() - cpu0
        pcpu = time.process_time() - pcpu0
    frames = s["frames"]
    total_cpu = cpu + pcpu
    return {
        "episodes": episodes,
        "workers": workers,
        "seed": seed,
        "record": dict(record or HID_RECORD),
        "wall_s": wall,
        "frames": frames,
        "samples": s["samples"],
        "agent_samples": s["agent_samples"],
        "frames_per_s": frames / wall,
        "samples_per_s": s["samples"] / wall,
        "worker_cpu_s": cpu,
        "parent_cpu_s": pcpu,
        "cpu_ms_per_frame": 1e3 * total_cpu / frames,
        "hid_wall_min": wall * HID_FRAMES / frames / 60.0,
        "hid_quiet_min": total_cpu * HID_FRAMES / frames / workers / 60.0,
        "load_avg_start": load0,
        "load_avg_end": os.getloadavg()[0],
        "cpus": os.cpu_count(),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--episodes", type=int, default=8)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=1000)
    ap.add_argument("--json", default="bench/results/generate.json")
    args = ap.parse_args()
    m = measure_generation(args.episodes, args.workers, args.seed, progress=True)
    print(
        f"{m['frames']:,} frames, {m['samples']:,} samples in {m['wall_s']:.1f} s wall "
        f"({m['frames_per_s']:.1f} frames/s, load {m['load_avg_start']:.1f}); "
        f"HID scale ({HID_FRAMES:,} frames, {args.workers} workers): "
        f"{m['hid_wall_min']:.1f} min wall here, {m['hid_quiet_min']:.1f} min from CPU time "
        f"(goal <= {GOAL_MIN:.0f} min)"
    )
    if args.json:
        from scenarios.atomic import atomic_write_text

        path = Path(args.json)
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(path, json.dumps(m, indent=1, sort_keys=True))
    return 0


if __name__ == "__main__":
    sys.exit(main())
