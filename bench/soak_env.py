"""Soak test: many closed-loop episodes in one process, watching its memory.

Runs ``--episodes`` episodes of ``drogon_sim/Intersection-v0`` (IDM planner,
Const-Vel predictions at 2 Hz) within ``--max-minutes``, and reads the resident
set size from ``/proc/self/status`` (``VmRSS``) after every episode. Every
``--restart-every`` episodes the reset is seeded, which restarts SUMO (the other
resets keep the traffic running). The growth is measured from the end of the
first ``--burn-in`` episodes (caches, imports and allocator pools fill first) to
the end, and as a least-squares slope per 100 episodes over that range. Exits 1
if the growth exceeds ``--max-growth-mb``.

Usage:
    python bench/soak_env.py [--episodes 300] [--max-minutes 20] [--scenario priority-4way]
                             [--restart-every 10] [--json out.json]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402


def rss_mb() -> float:
    """Resident set size of this process (MiB), from ``/proc/self/status``."""
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    raise RuntimeError("no VmRSS in /proc/self/status (not Linux?)")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--episodes", type=int, default=300)
    ap.add_argument("--max-minutes", type=float, default=20.0)
    ap.add_argument("--scenario", default="priority-4way")
    ap.add_argument(
        "--restart-every", type=int, default=10, help="seeded reset (SUMO restart) period"
    )
    ap.add_argument("--burn-in", type=int, default=20)
    ap.add_argument("--max-growth-mb", type=float, default=50.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()

    import gymnasium as gym

    import envs  # noqa: F401
    from envs.planners import make_planner
    from envs.wrappers import PredictionObservation

    env = PredictionObservation(
        gym.make("drogon_sim/Intersection-v0", config={"scenario": args.scenario}),
        "const-vel",
        replan_hz=2.0,
    )
    planner = make_planner("idm")
    rss: list[float] = []
    steps = 0
    t0 = time.perf_counter()
    try:
        for ep in range(args.episodes):
            if time.perf_counter() - t0 > 60.0 * args.max_minutes:
                break
            seeded = ep % max(args.restart_every, 1) == 0
            obs, _ = env.reset(seed=args.seed + ep if seeded else None)
            while True:
                obs, _, term, trunc, _ = env.step(planner.act(obs))
                steps += 1
                if term or trunc:
                    break
            rss.append(rss_mb())
            if (ep + 1) % 50 == 0:
                print(
                    f"episode {ep + 1}: rss {rss[-1]:.1f} MiB, {time.perf_counter() - t0:.0f} s",
                    flush=True,
                )
    finally:
        env.close()
    n = len(rss)
    b = min(args.burn_in, max(n - 2, 0))
    growth = rss[-1] - rss[b] if n > b else 0.0
    tail = np.asarray(rss[b:])
    slope = float(np.polyfit(np.arange(len(tail)), tail, 1)[0] * 100) if len(tail) > 2 else 0.0
    result = {
        "episodes": n,
        "steps": steps,
        "wall_s": round(time.perf_counter() - t0, 1),
        "rss_first_mb": round(rss[0], 1) if rss else None,
        "rss_after_burn_in_mb": round(rss[b], 1) if n > b else None,
        "rss_last_mb": round(rss[-1], 1) if rss else None,
        "rss_max_mb": round(max(rss), 1) if rss else None,
        "growth_after_burn_in_mb": round(growth, 2),
        "slope_mb_per_100_episodes": round(slope, 3),
    }
    print(json.dumps(result, indent=1))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(
                {**result, "rss_mb": [round(x, 2) for x in rss], "args": vars(args)}, f, indent=1
            )
    return 1 if growth > args.max_growth_mb else 0


if __name__ == "__main__":
    sys.exit(main())
