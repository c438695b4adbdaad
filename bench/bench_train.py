"""Training throughput of DROGON (scenes/s and agents/s) with 1 and with 2 torch threads.

Times full optimiser steps (forward, backward, AdamW) of a config on real samples, the
thread counts interleaved round by round so that both see the same machine load; the
median round is reported per thread count.

    python bench/bench_train.py --data data/synth150 --config small \
        --threads 1,2 --steps 20 --rounds 3 --json bench/results/bench_train.json

Without ``--data`` it records and rasterizes one sampled intersection (analytic frames:
throughput depends on shapes and agent counts, not on raster content) into a temporary
folder first.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

import torch


def _samples(data: str | None, count: int):
    from drogon.samples import load_samples

    if data:
        samples = load_samples(data)
    else:
        from sim.generate import GenerateConfig, generate

        tmp = Path(tempfile.mkdtemp(prefix="bench_train_"))
        cfg = GenerateConfig(rasterizer="analytic")
        generate("random:1", 1, tmp / "d", seed=0, workers=1, config=cfg, progress=False)
        samples = load_samples(str(tmp / "d"))
    n = min(count, len(samples))
    return [samples[i] for i in range(n)]


def measure_training(
    samples, config: str = "small", threads=(1, 2), steps: int = 20, rounds: int = 3
) -> dict:
    """Median scenes/s and agents/s per thread count, interleaved rounds."""
    from drogon.batching import TrainCollate
    from drogon.config import make_config
    from drogon.model import Drogon

    cfg = make_config(config)
    collate = TrainCollate(cfg.train.max_agents)
    bs = cfg.train.batch_size
    batches = [collate(samples[i : i + bs]) for i in range(0, len(samples) - bs + 1, bs)]
    if not batches:
        raise ValueError(f"need at least {bs} samples, got {len(samples)}")
    agents = [int(b.targets.sum()) for b in batches]
    torch.manual_seed(0)
    model = Drogon(cfg.model, cfg.loss)
    opt = torch.optim.AdamW(model.parameters(), lr=1e-4)
    runs: dict[int, list[float]] = {n: [] for n in threads}
    agent_runs: dict[int, list[float]] = {n: [] for n in threads}

    def step(b) -> None:
        _, terms = model(b)
        opt.zero_grad(set_to_none=True)
        terms["total"].backward()
        opt.step()

    for n in threads:  # warm-up per thread count (oneDNN primitive caches)
        torch.set_num_threads(n)
        for b in batches[:2]:
            step(b)
    for _ in range(rounds):
        for n in threads:
            torch.set_num_threads(n)
            t0 = time.perf_counter()
            done = agents_done = 0
            for i in range(steps):
                b = batches[i % len(batches)]
                step(b)
                done += b.num_scenes
                agents_done += agents[i % len(batches)]
            dt = time.perf_counter() - t0
            runs[n].append(done / dt)
            agent_runs[n].append(agents_done / dt)
    out = {
        "config": config,
        "batch_size": bs,
        "steps_per_round": steps,
        "rounds": rounds,
        "threads": {},
    }
    for n in threads:
        out["threads"][str(n)] = {
            "scenes_per_s": statistics.median(runs[n]),
            "agents_per_s": statistics.median(agent_runs[n]),
            "step_s": bs / statistics.median(runs[n]),
            "runs_scenes_per_s": runs[n],
        }
    best = max(threads, key=lambda n: out["threads"][str(n)]["scenes_per_s"])
    out["fastest_threads"] = best
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=None)
    ap.add_argument("--config", default="small")
    ap.add_argument("--threads", default="1,2")
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--samples", type=int, default=64)
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    threads = tuple(int(t) for t in a.threads.split(","))
    res = measure_training(_samples(a.data, a.samples), a.config, threads, a.steps, a.rounds)
    res["data"] = a.data
    for n, r in res["threads"].items():
        print(
            f"{n} thread(s): {r['scenes_per_s']:.2f} scenes/s, {r['agents_per_s']:.1f} agents/s, "
            f"{r['step_s']:.3f} s/step"
        )
    print(f"fastest: {res['fastest_threads']} thread(s)")
    if a.json:
        p = Path(a.json)
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(json.dumps(res, indent=1))
        print(f"wrote {p}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
