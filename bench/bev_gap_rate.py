"""Closed-loop DROGON speed with each BEV frame source, interleaved on one machine.

The case of the ``drogon`` row of ``drogon-sim bench`` (:func:`app.bench.registry.bench_drogon`:
prediction-aware planner, DROGON shipped checkpoint replanning at 2 Hz,
``urban-4way-signal``, seed 0, resets included, the last episode cut at the time
limit) for ``lidar`` and ``analytic`` frames, one after the other for ``--repeats``
rounds, so load changes on a shared machine hit both alike. Reports simulated seconds
per wall second and per CPU second of the process (medians); on a busy machine the
CPU figure is the one to compare (the process is mostly single-threaded, so on an
idle machine its wall rate is at least its CPU rate). With 2 torch threads on a busy
machine, set ``OMP_WAIT_POLICY=PASSIVE``: otherwise the idle OpenMP thread spins
between model calls and both rates collapse (recorded in the JSON).

Usage:
    python bench/bev_gap_rate.py [--seconds 40] [--repeats 3] [--threads 2]
        [--json bench/results/bev_gap_rate.json]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402


def _drogon_with(frames: str):
    """The registry's ``drogon`` builder with ``bev=frames``."""
    from envs.predictors import _make_drogon

    return lambda **kw: _make_drogon(**{"bev": frames, **kw})


def main(argv: list[str] | None = None) -> None:
    import torch

    import envs.predictors as registry
    from app.bench import env as mod
    from envs.bev import FRAME_SOURCES

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=40.0, help="wall seconds per run")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--threads", type=int, default=2, help="torch threads")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    sc = "urban-4way-signal"

    def case(frames: str):
        def run() -> dict:
            old = registry.ENV_PREDICTORS["drogon"]
            registry.ENV_PREDICTORS["drogon"] = _drogon_with(frames)
            try:
                return mod.run_sumo(
                    sc, "prediction", "drogon", 2.0, args.seconds, 0, cut_episode=True
                )
            finally:
                registry.ENV_PREDICTORS["drogon"] = old

        return run

    res = mod.measure_cases({f: case(f) for f in FRAME_SOURCES}, args.repeats, baseline=None)
    out = {
        "command": "python " + " ".join(sys.argv),
        "scenario": sc,
        "torch_threads": args.threads,
        "seconds": args.seconds,
        "repeats": args.repeats,
        "cpus": os.cpu_count(),
        "omp_wait_policy": os.environ.get("OMP_WAIT_POLICY"),
        "load_avg_1m_end": os.getloadavg()[0],
        "results": res,
    }
    print("| frames | sim s / wall s | sim s / CPU s |\n|---|---|---|")
    for f, r in res.items():
        print(f"| {f} | {r['sim_s_per_wall_s']:.2f} | {r['sim_s_per_cpu_s']:.2f} |")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(out, indent=1, sort_keys=True))
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
