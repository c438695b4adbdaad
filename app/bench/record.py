"""Recording throughput (no LiDAR) and a HID-scale generation run.

1. Frames per second per worker of ``sim.recorder.record_episode`` (SUMO step +
   subscriptions + recording + zones), median over repeats, against a baseline
   measured in the same run: SUMO stepping alone (no subscriptions, no recorder).
2. The wall time of a HID-scale run: 213 sampled scenarios, >= 59,400 recorded
   frames, tracks only (``--rasterizer none``), on ``--workers`` processes.

Usage:
    python -m app.bench.record [--repeats 3] [--hid] [--workers 2] [--out bench/results]

(``python bench/bench_record.py`` is the same.)
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path

from scenarios import presets
from scenarios.build import build
from sim.recorder import RecordConfig, record_episode
from sim.runner import SumoSimulation

PRESETS = ("urban-4way-signal", "arterial-4way", "residential-4way-stop")


def sumo_only_fps(files, seconds: float, seed: int) -> float:
    n = int(seconds / 0.1)
    with SumoSimulation(files.sumocfg, seed=seed) as sim:
        api = sim.api
        t = time.perf_counter()
        for _ in range(n):
            api.simulationStep()
        return n / (time.perf_counter() - t)


def measure_recording(
    names: tuple[str, ...] = PRESETS,
    seconds: float = 120.0,
    repeats: int = 3,
    warmup_s: float = 30.0,
) -> list[dict]:
    """Recorded frames/s (one worker) and bare SUMO steps/s per preset, medians over repeats.

    Returns:
        One dict per preset: ``scenario``, ``record_fps``, ``sumo_only_fps``,
        ``mean_agents_per_frame`` (medians) and the per-repeat lists ``record_fps_runs``,
        ``sumo_only_fps_runs``.
    """
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name in names:
            files = build(presets.get_preset(name), Path(tmp) / name)
            cfg = RecordConfig(warmup_s=warmup_s, duration_s=seconds)
            fps, base, agents = [], [], []
            for r in range(repeats):
                tracks, ev = record_episode(files, seed=r, config=cfg)
                fps.append(tracks.num_frames / ev.wall_s)
                agents.append(float(tracks.valid.sum(axis=0).mean()))
                base.append(sumo_only_fps(files, seconds + cfg.warmup_s, seed=r))
            rows.append(
                {
                    "scenario": name,
                    "record_fps": statistics.median(fps),
                    "sumo_only_fps": statistics.median(base),
                    "mean_agents_per_frame": statistics.median(agents),
                    "record_fps_runs": fps,
                    "sumo_only_fps_runs": base,
                }
            )
    return rows


def measure_hid_scale(
    count: int = 213, workers: int = 2, progress: bool = True, seed: int = 0
) -> dict:
    """Wall time of a tracks-only generation over ``count`` sampled scenarios (HID scale).

    Returns:
        ``sim.generate.generate``'s summary plus ``total_wall_s`` (scenario builds
        included) and ``workers``.
    """
    from sim.generate import GenerateConfig, generate

    cfg = GenerateConfig(
        record=RecordConfig(warmup_s=20.0, duration_s=28.0, max_egos=0),
        rasterizer="none",
    )
    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        summary = generate(
            f"random:{count}",
            count,
            Path(tmp) / "hid",
            seed=seed,
            workers=workers,
            config=cfg,
            progress=progress,
        )
        wall = time.perf_counter() - t
    return {**summary, "total_wall_s": wall, "workers": workers}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--seconds", type=float, default=120.0, help="recorded sim seconds per run")
    ap.add_argument("--hid", action="store_true", help="also run the HID-scale generation")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default="bench/results")
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = measure_recording(PRESETS, args.seconds, args.repeats)
    print(
        "| scenario | agents/frame | SUMO step only (frames/s) | recording (frames/s/worker) | ratio |"
    )
    print("|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['scenario']} | {r['mean_agents_per_frame']:.1f} | {r['sumo_only_fps']:.0f} | "
            f"{r['record_fps']:.0f} | {r['record_fps'] / r['sumo_only_fps']:.2f} |"
        )
    result = {"recording": rows}
    if args.hid:
        result["hid_scale"] = hid = measure_hid_scale(213, args.workers)
        print(
            f"\nHID-scale: 213 scenarios, {hid['frames']:,} frames in {hid['total_wall_s']:.0f} s "
            f"wall ({args.workers} workers, scenario builds included)"
        )
    (out / "bench_record.json").write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
