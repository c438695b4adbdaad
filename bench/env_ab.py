"""Env step cost of two code revisions, interleaved in one run: did a change make it faster?

The throughput bench (``drogon-sim bench --only env``) compares the env with
highway-env measured in the same run, but on a shared machine its ratio moves by
10-20 % from one run to the next, more than most changes to the hot path are worth.
This script measures what such a change does: the same fixed workload (``--steps``
env steps of ``urban-4way-signal`` from a fixed seed, Const-Vel predictions at 2 Hz,
each planner) on the working tree and on ``--base`` (a git revision, checked out
into a temporary worktree), each run in a fresh process, the two alternating
(A B B A ...) over ``--rounds`` rounds, so drift in the machine's speed falls on
both. Reported per planner: CPU milliseconds per env step (process time of the
stepping loop, resets included; medians over rounds) and the speed-up
``base / working tree``. Both trees run on this checkout's virtual environment.

Usage:
    python bench/env_ab.py [--base REV] [--rounds 7] [--steps 3000]
                           [--planners idm,prediction] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from scenarios.atomic import atomic_write_text  # noqa: E402

SCENARIO = "urban-4way-signal"

CHILD = r"""
import json, os, sys, time
os.environ["OMP_NUM_THREADS"] = "1"
import gymnasium as gym
import envs
from envs.planners import make_planner
from envs.wrappers import PredictionObservation

planner, steps, scenario = sys.argv[1], int(sys.argv[2]), sys.argv[3]
env = PredictionObservation(
    gym.make("drogon_sim/Intersection-v0", config={"scenario": scenario}), "const-vel", replan_hz=2.0
)
pl = make_planner(planner)

def run(n, seed):
    obs, _ = env.reset(seed=seed)
    pl.reset()
    for _ in range(n):
        obs, _, term, trunc, _ = env.step(pl.act(obs))
        if term or trunc:
            obs, _ = env.reset()
            pl.reset()

run(300, 1)  # warm-up: imports, compiled kernels, first SUMO start
c0 = time.process_time()
run(steps, 0)
print(json.dumps({"cpu_s": time.process_time() - c0}))
env.close()
"""


def _measure(tree: Path, planner: str, steps: int) -> float:
    """CPU seconds of ``steps`` env steps in a fresh process importing ``tree``."""
    env = {**os.environ, "PYTHONPATH": str(tree)}
    out = subprocess.run(
        [sys.executable, "-c", CHILD, planner, str(steps), SCENARIO],
        cwd=tree,
        env=env,
        capture_output=True,
        text=True,
    )
    if out.returncode != 0:
        raise RuntimeError(f"the run in {tree} failed:\n{out.stderr[-3000:]}")
    return float(json.loads(out.stdout.strip().splitlines()[-1])["cpu_s"])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--base", default="HEAD", help="Git revision to compare with (default HEAD).")
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--steps", type=int, default=3000, help="Env steps per run (10 Hz).")
    ap.add_argument("--planners", default="idm,prediction")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    if args.rounds < 1 or args.steps < 1:
        ap.error("--rounds and --steps must be at least 1")
    planners = [p for p in args.planners.split(",") if p]
    from envs.planners import PLANNERS

    unknown = sorted(set(planners) - set(PLANNERS))
    if unknown or not planners:
        ap.error(f"--planners {args.planners!r}: unknown {unknown}; known: {sorted(PLANNERS)}")
    rev = subprocess.run(
        ["git", "rev-parse", "--verify", f"{args.base}^{{commit}}"],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    if rev.returncode != 0:
        ap.error(f"--base {args.base!r} is not a git revision of {ROOT}")
    base_sha = rev.stdout.strip()
    head = subprocess.run(
        ["git", "describe", "--always", "--dirty"], cwd=ROOT, capture_output=True, text=True
    ).stdout.strip()
    with tempfile.TemporaryDirectory(prefix="env_ab_") as tmp:
        wt = Path(tmp) / "base"
        subprocess.run(
            ["git", "worktree", "add", "--detach", "-q", str(wt), base_sha], cwd=ROOT, check=True
        )
        try:
            trees = {"base": wt, "tree": ROOT}
            runs: dict[str, dict[str, list[float]]] = {
                p: {"base": [], "tree": []} for p in planners
            }
            for r in range(args.rounds):
                order = ("base", "tree") if r % 2 == 0 else ("tree", "base")
                for p in planners:
                    for name in order:
                        ms = 1e3 * _measure(trees[name], p, args.steps) / args.steps
                        runs[p][name].append(ms)
                print(
                    f"round {r + 1}/{args.rounds}: "
                    + ", ".join(
                        f"{p} {runs[p]['base'][-1]:.3f} -> {runs[p]['tree'][-1]:.3f} ms"
                        for p in planners
                    ),
                    flush=True,
                )
        finally:
            subprocess.run(["git", "worktree", "remove", "--force", str(wt)], cwd=ROOT)
    rows = []
    for p in planners:
        b, t = statistics.median(runs[p]["base"]), statistics.median(runs[p]["tree"])
        rows.append(
            {
                "planner": p,
                "base_ms_per_step": b,
                "tree_ms_per_step": t,
                "speedup": b / t,
                "base_runs_ms": runs[p]["base"],
                "tree_runs_ms": runs[p]["tree"],
            }
        )
    print(
        f"\nbase {base_sha[:10]} against the working tree ({head}), {SCENARIO}, "
        f"{args.steps} steps per run, {args.rounds} rounds (CPU ms per env step, medians)\n"
    )
    print("| planner | base | working tree | speed-up |")
    print("|---|---:|---:|---:|")
    for r in rows:
        print(
            f"| {r['planner']} | {r['base_ms_per_step']:.3f} | {r['tree_ms_per_step']:.3f} | "
            f"{r['speedup']:.3f}x |"
        )
    if args.json:
        atomic_write_text(
            args.json,
            json.dumps(
                {
                    "base": base_sha,
                    "tree": head,
                    "scenario": SCENARIO,
                    "steps": args.steps,
                    "rounds": args.rounds,
                    "predictor": "const-vel at 2 Hz",
                    "rows": rows,
                },
                indent=1,
            ),
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
