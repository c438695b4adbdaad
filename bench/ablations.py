"""DROGON's ablations at today's settings: every variant trained with several seeds on one
budget, evaluated on the held-out set, reported as mean and spread over the seeds.

    python bench/ablations.py --data data/synth150 --heldout data/heldout30 \
        --variants drogon,wo-penalty,wo-map,wo-intention --seeds 0,1 --steps 1200 \
        --jobs 2 --out runs/ablations --json bench/results/ablation_seeds.json

1. **Train.** One run per variant and seed (``drogon-sim train --config small --variant V
   --set seed=S --set max_steps=STEPS``), ``--jobs`` at a time with one torch thread
   each (two one-thread runs side by side train faster in total than one two-thread run on
   two cores: ``bench/results/bench_train.json``). The learning rate follows the config's
   cosine schedule to ``STEPS``, so every run ends annealed. A run folder that already
   holds a finished run is kept; an unfinished one is resumed. A progress line per minute.
2. **Evaluate.** Const-Vel and every run's best checkpoint (single-modal, Best-K, Prob-K)
   on the held-out samples (every ``--every``-th scene), one pass.
3. **Aggregate.** Per variant, the mean over seeds and the spread (half the range) of
   ADE/FDE per horizon and of the intention accuracy, and whether the paper's orderings
   hold by the means and with the spreads apart:
   DROGON < w/o Penalty < w/o Map < w/o Intention (single-modal FDE at the last
   horizon), and Prob-K < Best-K < single-modal for DROGON.

The JSON holds the setup, the raw evaluation (``runs``) and the aggregate
(``variants``, ``orderings``); ``bench/make_docs.py`` renders it.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from drogon.config import VARIANT_TITLES, VARIANTS  # noqa: E402

PAPER_SINGLE_ORDER = ("drogon", "wo-penalty", "wo-map", "wo-intention")
"""The paper's single-modal ordering, best first (Table 2)."""


def run_dir(out: Path, variant: str, seed: int) -> Path:
    return out / f"{variant}-s{seed}"


def finished(run: Path, steps: int) -> bool:
    """True when ``run`` holds a run that reached ``steps`` and has a best checkpoint."""
    state, best = run / "state.pt", run / "best" / "model.safetensors"
    if not (state.is_file() and best.is_file()):
        return False
    from drogon.checkpoint import load_state

    return int(load_state(state)["step"]) >= steps


def _last_step(log: Path) -> str:
    """The step of the last tqdm line of a training log (``" 92/1200 [..."`` -> ``"92"``;
    "?" before the first)."""
    try:
        text = log.read_text(errors="replace").replace("\r", "\n")
    except FileNotFoundError:
        return "?"
    for line in reversed(text.splitlines()):
        if "step/s" in line or "it/s" in line or "s/step" in line:
            part = line.split("|")
            if len(part) >= 3:
                return part[2].strip().split("/")[0]
    return "?"


def train_all(args, jobs: list[tuple[str, int]]) -> None:
    """Train every (variant, seed) not finished yet, ``args.jobs`` at a time."""
    todo = [(v, s) for v, s in jobs if not finished(run_dir(args.out, v, s), args.steps)]
    done = len(jobs) - len(todo)
    if done:
        print(f"ablations: {done} run(s) already finished, kept", flush=True)
    running: dict[str, tuple[subprocess.Popen, Path]] = {}
    last_report = 0.0
    while todo or running:
        while todo and len(running) < args.jobs:
            variant, seed = todo.pop(0)
            run = run_dir(args.out, variant, seed)
            run.mkdir(parents=True, exist_ok=True)
            cmd = [
                str(Path(sys.executable).parent / "drogon-sim"),
                "train",
                "--data",
                args.data,
                "--config",
                args.config,
                "--variant",
                variant,
                "--out",
                str(run),
                "--threads",
                str(args.threads),
                "--set",
                f"seed={seed}",
                "--set",
                f"max_steps={args.steps}",
                "--set",
                f"eval_every={args.eval_every}",
                "--set",
                f"val_batches={args.val_batches}",
                "--set",
                "ckpt_every=100",
                "--set",
                "log_every=50",
            ]
            log = run / "train.log"
            print(f"ablations: start {run.name} ({' '.join(cmd[1:])})", flush=True)
            running[run.name] = (
                subprocess.Popen(cmd, stdout=log.open("a"), stderr=subprocess.STDOUT),
                log,
            )
        time.sleep(5)
        for name, (proc, log) in list(running.items()):
            rc = proc.poll()
            if rc is not None:
                del running[name]
                if rc != 0:
                    tail = log.read_text(errors="replace").replace("\r", "\n").splitlines()[-5:]
                    raise SystemExit(f"ablations: {name} failed (exit {rc}):\n" + "\n".join(tail))
                print(f"ablations: {name} finished", flush=True)
        if time.monotonic() - last_report >= 60 and running:
            last_report = time.monotonic()
            line = ", ".join(
                f"{n} {_last_step(log)}/{args.steps}" for n, (_, log) in running.items()
            )
            print(f"ablations: {line} ({len(todo)} queued)", flush=True)


def evaluate_all(args, jobs: list[tuple[str, int]]) -> dict:
    """Const-Vel and every run's best checkpoint on the held-out samples, one pass."""
    import torch

    from drogon.cli import _subset
    from drogon.evaluate import checkpoint_methods, const_vel_method, evaluate
    from drogon.samples import load_samples

    torch.set_num_threads(args.eval_threads)
    samples = _subset(load_samples(args.heldout), args.every, None)
    methods = [const_vel_method()]
    for variant, seed in jobs:
        title = f"{VARIANT_TITLES[variant]} s{seed}"
        methods += checkpoint_methods(
            run_dir(args.out, variant, seed) / "best", k=args.k, name=title, with_mean=False
        )
    print(f"ablations: evaluating {len(methods)} rows on {len(samples)} scenes", flush=True)
    return evaluate(methods, samples)


def aggregate(raw: dict, variants: list[str], seeds: list[int], k: int) -> dict:
    """Mean and spread (half the range) over seeds, per variant and row kind."""
    out: dict = {}
    for v in variants:
        title = VARIANT_TITLES[v]
        rows: dict = {}
        for kind, suffix in (
            ("single", ""),
            (f"best{k}", f"-Best-{k}"),
            (f"prob{k}", f"-Prob-{k}"),
        ):
            entries = [raw.get(f"{title} s{s}{suffix}") for s in seeds]
            if any(e is None for e in entries):
                continue
            row: dict = {}
            for metric in ("ade_m", "fde_m"):
                row[metric] = {}
                for h in entries[0][metric]:
                    vals = [float(e[metric][h]) for e in entries]
                    row[metric][h] = {
                        "mean": statistics.fmean(vals),
                        "spread": 0.5 * (max(vals) - min(vals)),
                        "seeds": vals,
                    }
            accs = [e.get("intention_accuracy") for e in entries]
            if all(a is not None for a in accs):
                row["intention_accuracy"] = {
                    "mean": statistics.fmean(accs),
                    "spread": 0.5 * (max(accs) - min(accs)),
                    "seeds": accs,
                }
            rows[kind] = row
        out[v] = {"title": title, "rows": rows}
    return out


def _fde_last(agg: dict, variant: str, kind: str) -> tuple[float, float] | None:
    row = agg.get(variant, {}).get("rows", {}).get(kind)
    if row is None:
        return None
    h = max(row["fde_m"], key=float)
    cell = row["fde_m"][h]
    return cell["mean"], cell["spread"]


def orderings(agg: dict, k: int) -> list[dict]:
    """The paper's orderings, each checked by the means and with the spreads apart."""
    chains = [
        (
            "single-modal FDE: DROGON < w/o Penalty < w/o Map < w/o Intention",
            [(v, "single") for v in PAPER_SINGLE_ORDER],
        ),
        (
            f"DROGON FDE: Prob-{k} < Best-{k} < single-modal",
            [("drogon", f"prob{k}"), ("drogon", f"best{k}"), ("drogon", "single")],
        ),
    ]
    out = []
    for text, chain in chains:
        cells = [(_fde_last(agg, v, kind), v, kind) for v, kind in chain]
        cells = [(c, v, kind) for c, v, kind in cells if c is not None]
        pairs = []
        for (a, va, ka), (b, vb, kb) in zip(cells, cells[1:], strict=False):
            pairs.append(
                {
                    "lower": f"{va}/{ka}",
                    "higher": f"{vb}/{kb}",
                    "by_means": a[0] < b[0],
                    "apart": a[0] + a[1] < b[0] - b[1],
                }
            )
        out.append(
            {
                "ordering": text,
                "compared": len(cells),
                "holds_by_means": bool(pairs) and all(p["by_means"] for p in pairs),
                "holds_apart": bool(pairs) and all(p["apart"] for p in pairs),
                "pairs": pairs,
            }
        )
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--data", default="data/synth150", help="training samples")
    ap.add_argument("--heldout", default="data/heldout30", help="held-out samples")
    ap.add_argument("--config", default="small")
    ap.add_argument("--variants", default=",".join(PAPER_SINGLE_ORDER))
    ap.add_argument("--seeds", default="0,1")
    ap.add_argument("--steps", type=int, default=1200, help="optimiser steps per run")
    ap.add_argument("--eval-every", type=int, default=300, help="steps between validation passes")
    ap.add_argument("--val-batches", type=int, default=20)
    ap.add_argument("--jobs", type=int, default=2, help="runs trained at once")
    ap.add_argument("--threads", type=int, default=1, help="torch threads per run")
    ap.add_argument("--eval-threads", type=int, default=2)
    ap.add_argument("--every", type=int, default=10, help="evaluate every N-th held-out scene")
    ap.add_argument("--k", type=int, default=20)
    ap.add_argument("--out", type=Path, default=Path("runs/ablations"))
    ap.add_argument("--json", type=Path, default=Path("bench/results/ablation_seeds.json"))
    args = ap.parse_args(argv)
    variants = [v.strip() for v in args.variants.split(",") if v.strip()]
    unknown = [v for v in variants if v not in VARIANTS]
    if unknown:
        ap.error(f"unknown variant(s) {unknown}; known: {sorted(VARIANTS)}")
    if "drogon-e" in variants:
        ap.error("drogon-e needs grid-goal samples (ETH/UCY); leave it out of --variants")
    try:
        seeds = [int(s) for s in args.seeds.split(",") if s.strip()]
    except ValueError:
        ap.error(f"--seeds {args.seeds!r}: expected comma-separated integers")
    if not seeds:
        ap.error("--seeds: give at least one seed")
    if args.steps < 1 or args.jobs < 1 or args.every < 1:
        ap.error("--steps, --jobs and --every must be >= 1")
    for path in (args.data, args.heldout):
        if not Path(path).exists():
            ap.error(f"{path} not found (see docs/drogon.md for the generate commands)")
    jobs = [(v, s) for s in seeds for v in variants]
    t0 = time.monotonic()
    train_all(args, jobs)
    t_train = time.monotonic() - t0
    raw = evaluate_all(args, jobs)
    agg = aggregate(raw, variants, seeds, args.k)
    result = {
        "setup": {
            "data": args.data,
            "heldout": args.heldout,
            "every": args.every,
            "config": args.config,
            "variants": variants,
            "seeds": seeds,
            "steps": args.steps,
            "k": args.k,
            "train_minutes": round(t_train / 60.0, 1),
            "agents_last_horizon": raw["Const-Vel"]["num_agents"][
                max(raw["Const-Vel"]["num_agents"], key=float)
            ],
        },
        "const_vel": raw["Const-Vel"],
        "variants": agg,
        "orderings": orderings(agg, args.k),
        "runs": raw,
    }
    from scenarios.atomic import atomic_write_text

    args.json.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.json, json.dumps(result, indent=1, sort_keys=True))
    for o in result["orderings"]:
        print(f"{o['ordering']}: by means {o['holds_by_means']}, apart {o['holds_apart']}")
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
