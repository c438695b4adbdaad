"""Soak test of generation: many small episodes in one process, watching its memory.

Runs seeded episodes of one scenario through the whole generation path of
``drogon-sim generate`` (SUMO recording, ego windows, LiDAR BEV rendering,
shard + sidecar writing) within ``--minutes``, reads every shard back
(checksum, every sample) and deletes it, and after every episode reads the
resident set size (``VmRSS`` in ``/proc/self/status``) and the number of open
file descriptors. The growth is measured from the end of the first
``--burn-in`` episodes (imports, caches and allocator pools fill first) to the
end, and as a least-squares slope per 100 episodes over that range. Exits 1 if
the growth exceeds ``--max-growth-mb`` or descriptors leak.

Usage:
    python bench/soak_generate.py [--minutes 2] [--scenario t-junction]
                                  [--rasterizer lidar] [--json bench/results/soak_generate.json]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from soak_env import rss_mb  # noqa: E402  (this folder is sys.path[0])


def open_fds() -> int:
    return len(os.listdir("/proc/self/fd"))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--minutes", type=float, default=2.0, help="wall-time bound")
    ap.add_argument("--max-episodes", type=int, default=100000)
    ap.add_argument("--scenario", default="t-junction")
    ap.add_argument("--rasterizer", default="lidar", choices=["lidar", "analytic", "none"])
    ap.add_argument("--duration-s", type=float, default=10.0, help="recorded seconds per episode")
    ap.add_argument("--warmup-s", type=float, default=20.0)
    ap.add_argument("--burn-in", type=int, default=5)
    ap.add_argument("--max-growth-mb", type=float, default=50.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", default="bench/results/soak_generate.json")
    args = ap.parse_args()

    from sim.dataset import ShardReader, check_shard, shard_name
    from sim.generate import (
        EpisodeTask,
        GenerateConfig,
        episode_seed,
        resolve_scenarios,
        run_episode,
    )

    cfg = GenerateConfig.from_dict(
        {
            "record": {
                "warmup_s": args.warmup_s,
                "duration_s": args.duration_s,
                "max_egos": 2,
                "min_ego_frames": 40,
            },
            "windows": {"tau": 5, "delta": 20, "stride": 10, "grid": {"size_px": 80, "res_m": 1.0}},
            "rasterizer": args.rasterizer,
            "lidar": {"azimuth_step_deg": 0.5, "num_beams": 32},
        }
    )
    rss: list[float] = []
    fds: list[int] = []
    frames = samples = 0
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="soak_generate_") as tmp:
        (files,) = resolve_scenarios(args.scenario, Path(tmp) / "scenarios", args.seed)
        shard_dir = Path(tmp) / "shards"
        shard_dir.mkdir()
        for ep in range(args.max_episodes):
            if time.perf_counter() - t0 > 60.0 * args.minutes:
                break
            task = EpisodeTask(ep, files.name, episode_seed(args.seed, ep))
            shard = shard_dir / (shard_name(ep) + ".h5")
            side = run_episode(files, task, cfg, shard)
            assert check_shard(shard)[0] is not None, f"episode {ep}: shard does not verify"
            reader = ShardReader(shard)
            for i in range(len(reader)):
                s = reader[i]
                assert s.bev.shape[0] == 5
            reader.close()
            frames += side["num_frames"]
            samples += side["num_samples"]
            shard.unlink()
            shard.with_suffix(".json").unlink()
            rss.append(rss_mb())
            fds.append(open_fds())
            if (ep + 1) % 10 == 0:
                print(
                    f"episode {ep + 1}: rss {rss[-1]:.1f} MiB, fds {fds[-1]}, "
                    f"{time.perf_counter() - t0:.0f} s",
                    flush=True,
                )
    n = len(rss)
    b = min(args.burn_in, max(n - 2, 0))
    growth = rss[-1] - rss[b] if n > b else 0.0
    tail = np.asarray(rss[b:])
    slope = float(np.polyfit(np.arange(len(tail)), tail, 1)[0] * 100) if len(tail) > 2 else 0.0
    fd_growth = fds[-1] - fds[b] if n > b else 0
    result = {
        "episodes": n,
        "frames": frames,
        "samples": samples,
        "wall_s": round(time.perf_counter() - t0, 1),
        "rss_first_mb": round(rss[0], 1) if rss else None,
        "rss_after_burn_in_mb": round(rss[b], 1) if n > b else None,
        "rss_last_mb": round(rss[-1], 1) if rss else None,
        "rss_max_mb": round(max(rss), 1) if rss else None,
        "growth_after_burn_in_mb": round(growth, 2),
        "slope_mb_per_100_episodes": round(slope, 3),
        "open_fds_after_burn_in": fds[b] if n > b else None,
        "open_fds_last": fds[-1] if fds else None,
    }
    print(json.dumps(result, indent=1))
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        with open(args.json, "w") as f:
            json.dump(
                {
                    **result,
                    "rss_mb": [round(x, 2) for x in rss],
                    "open_fds": fds,
                    "args": vars(args),
                },
                f,
                indent=1,
            )
    return 1 if growth > args.max_growth_mb or fd_growth > 0 else 0


if __name__ == "__main__":
    sys.exit(main())
