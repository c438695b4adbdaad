"""Per-scene DROGON inference latency on CPU: Stage 1 shared by all agents vs a per-agent loop.

Usage::

    python -m app.bench.inference [--config small] [--ckpt PATH] [--agents 1,4,8,16]
                                  [--k 20] [--repeats 20] [--threads N] [--json FILE]

(``python bench/bench_inference.py`` is the same.)

Each measurement is a full ``DrogonPredictor.predict`` call (collate, Stage 1,
intention, K samples per agent decoded in one batch, sub-cell argmax, 10 Hz
interpolation) on one scene with N agents; "per-agent loop" predicts the same
agents one at a time, so Stage 1 runs N times. Latency does not depend on the
weights or on the scene content, so a randomly initialised model on a random
scene is used unless ``--ckpt`` is given. Medians over ``--repeats`` runs after
warm-up, and the fastest run (steadier than the median when other jobs share
the CPU).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time

import numpy as np
import torch

from drogon.config import make_config
from drogon.model import Drogon
from drogon.predictor import DrogonPredictor
from scenarios.atomic import atomic_write_text
from sim.sample import SceneSample


def random_scene(cfg, n: int, seed: int = 0) -> SceneSample:
    """A scene of ``n`` agents moving in random directions (content is irrelevant to latency)."""
    rng = np.random.default_rng(seed)
    s, tau, delta = cfg.grid_size_px, cfg.tau, cfg.delta
    start = rng.uniform(-30, 30, (n, 1, 2))
    vel = rng.uniform(-1, 1, (n, 1, 2))
    past = (start + vel * np.arange(tau)[None, :, None]).astype(np.float32)
    return SceneSample(
        bev=rng.random((tau, 3, s, s), dtype=np.float32),
        static_map=rng.random((1, s, s), dtype=np.float32),
        nondrivable=(rng.random((1, s, s)) > 0.5).astype(np.float32),
        past_xy_m=past,
        past_valid=np.ones((n, tau), bool),
        future_xy_m=np.zeros((n, delta, 2), np.float32),
        future_valid=np.zeros((n, delta), bool),
        zone=np.zeros(n, np.int64),
        dest_zone=np.zeros(n, np.int64),
        agent_class=np.zeros(n, np.int64),
        world_from_local=np.eye(3),
        meta={"scenario": "bench"},
    )


def one_agent(scene: SceneSample, k: int) -> SceneSample:
    return scene.select_agents(slice(k, k + 1))


def times_ms(fn, repeats: int, warmup: int = 3) -> list[float]:
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(1e3 * (time.perf_counter() - t))
    return times


def make_predictor(
    config: str = "small", ckpt: str | None = None, mode: str = "prob"
) -> DrogonPredictor:
    """The checkpoint's predictor, or a seeded random initialisation of ``config``."""
    if ckpt:
        return DrogonPredictor.from_checkpoint(ckpt, mode=mode)
    torch.manual_seed(0)
    return DrogonPredictor(Drogon(make_config(config).model), mode=mode)


def measure_latency(
    pred: DrogonPredictor, agents: list[int], k: int = 20, repeats: int = 20
) -> list[dict]:
    """Per-scene latency with Stage 1 shared vs a per-agent loop, for each agent count.

    Returns:
        One dict per agent count: ``agents``, medians ``shared_ms`` and
        ``per_agent_loop_ms``, ``speedup`` (loop / shared), the fastest runs
        (``shared_min_ms``, ``per_agent_loop_min_ms``, ``speedup_min``) and the
        per-run lists ``shared_runs_ms`` and ``per_agent_loop_runs_ms``.
    """
    rows = []
    for n in agents:
        scene = random_scene(pred.cfg, n)
        singles = [one_agent(scene, i) for i in range(n)]
        shared = times_ms(lambda scene=scene: pred.predict(scene, k), repeats)

        def loop(singles=singles) -> None:
            for s in singles:
                pred.predict(s, k)

        per_agent = times_ms(loop, max(3, repeats // 4), warmup=1)
        med_s, med_l = statistics.median(shared), statistics.median(per_agent)
        rows.append(
            {
                "agents": n,
                "shared_ms": med_s,
                "per_agent_loop_ms": med_l,
                "speedup": med_l / med_s,
                "shared_min_ms": min(shared),
                "per_agent_loop_min_ms": min(per_agent),
                "speedup_min": min(per_agent) / min(shared),
                "shared_runs_ms": shared,
                "per_agent_loop_runs_ms": per_agent,
            }
        )
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", default="small")
    ap.add_argument("--ckpt", default=None, help="Checkpoint to time (default: random init).")
    ap.add_argument("--agents", default="1,4,8,16")
    ap.add_argument("--k", type=int, default=20)
    ap.add_argument("--mode", default="prob", choices=["prob", "best", "single"])
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--threads", type=int, default=os.cpu_count())
    ap.add_argument("--json", default=None)
    args = ap.parse_args()

    torch.set_num_threads(args.threads)
    pred = make_predictor(args.config, args.ckpt, args.mode)
    cfg = pred.cfg
    rows = measure_latency(pred, [int(x) for x in args.agents.split(",")], args.k, args.repeats)
    print(
        f"DROGON `{cfg.name}` ({cfg.variant}), K={args.k} ({args.mode}), "
        f"{cfg.delta_out} heatmaps of {cfg.out_size_px}x{cfg.out_size_px}; CPU: "
        f"{platform.processor() or platform.machine()}, torch {torch.__version__}, "
        f"{torch.get_num_threads()} threads; median of {args.repeats} runs\n"
    )
    print(
        "| Agents | Stage 1 shared (ms) | Per-agent loop (ms) | Speed-up "
        "| shared, fastest run (ms) | loop, fastest run (ms) | Speed-up (fastest) |"
    )
    print("|---:|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        print(
            f"| {r['agents']} | {r['shared_ms']:.1f} | {r['per_agent_loop_ms']:.1f} | "
            f"{r['speedup']:.1f}x | {r['shared_min_ms']:.1f} | {r['per_agent_loop_min_ms']:.1f} | "
            f"{r['speedup_min']:.1f}x |"
        )
    if args.json:
        atomic_write_text(
            args.json,
            json.dumps(
                {"threads": torch.get_num_threads(), "k": args.k, "config": cfg.name, "rows": rows},
                indent=1,
            ),
        )


if __name__ == "__main__":
    main()
