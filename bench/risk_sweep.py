"""The prediction-aware planner's risk limit, swept on episodes apart from the suite's.

    python bench/risk_sweep.py --values 0.1,0.2,0.3 --seed 1 --episodes 25 --workers 2 \
        --json bench/results/closed_loop_risk_sweep.json

``max_risk`` is the collision probability (under the predictor's sample weights) a speed
profile may carry and still count as safe. A deterministic predictor (Const-Vel, Oracle:
one future per agent, weight 1) gives every profile a risk of 0 or 1, so the limit
changes nothing for it; it matters only for a predictor that spreads weight over several
futures (DROGON). This sweep picks it the way a held-out parameter is picked: on episodes
of another suite seed than the 200-episode suite's (seed 0), with Const-Vel's row beside
each value as the reference. Each value is one ``run_suite`` of the prediction-aware
planner with ``planner_kwargs={"prediction": {"max_risk": v}}``; the JSON holds every
value's table row and the Const-Vel row.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--values", default="0.1,0.2,0.3", help="max_risk values")
    ap.add_argument("--predictor", default="drogon")
    ap.add_argument("--scenarios", default="urban-4way-signal,priority-4way")
    ap.add_argument("--episodes", type=int, default=25, help="episodes per scenario and value")
    ap.add_argument("--seed", type=int, default=1, help="suite seed (the suite itself uses 0)")
    ap.add_argument("--samples", type=int, default=20, help="K")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--time-limit-s", type=float, default=40.0)
    ap.add_argument("--json", type=Path, default=Path("bench/results/closed_loop_risk_sweep.json"))
    args = ap.parse_args(argv)
    try:
        values = [float(v) for v in args.values.split(",") if v.strip()]
    except ValueError:
        ap.error(f"--values {args.values!r}: expected comma-separated numbers")
    bad = [v for v in values if not 0.0 <= v <= 1.0]
    if not values or bad:
        ap.error(f"--values: expected probabilities in [0, 1], got {args.values!r}")

    from envs.suite import SuiteConfig, run_suite
    from scenarios.atomic import atomic_write_text

    scenarios = tuple(s.strip() for s in args.scenarios.split(",") if s.strip())

    def suite(predictor: str, kwargs: dict) -> dict:
        cfg = SuiteConfig(
            planners=("prediction",),
            predictors=(predictor,),
            scenarios=scenarios,
            episodes=args.episodes,
            seed=args.seed,
            num_samples=args.samples,
            env={"time_limit_s": args.time_limit_s},
            planner_kwargs={"prediction": kwargs},
        )
        t0 = time.monotonic()
        res = run_suite(cfg, workers=args.workers)
        row = dict(res["table"][0])
        row["wall_s"] = time.monotonic() - t0
        return row

    out: dict = {
        "setup": {
            "scenarios": list(scenarios),
            "episodes_per_scenario": args.episodes,
            "seed": args.seed,
            "samples": args.samples,
            "time_limit_s": args.time_limit_s,
            "predictor": args.predictor,
        },
        "reference": None,
        "values": [],
    }
    print(
        f"risk sweep: const-vel reference, {args.episodes} x {len(scenarios)} episodes", flush=True
    )
    out["reference"] = suite("const-vel", {})
    for v in values:
        print(f"risk sweep: {args.predictor} with max_risk={v}", flush=True)
        row = suite(args.predictor, {"max_risk": v})
        row["max_risk"] = v
        out["values"].append(row)
        print(
            f"  collision {row['collision']:.3f}, completed {row['route_completion']:.3f}, "
            f"comfort {row['comfort']:.3f} ({row['wall_s']:.0f} s)",
            flush=True,
        )
    args.json.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.json, json.dumps(out, indent=1, sort_keys=True, default=str))
    ref = out["reference"]
    print(
        f"const-vel: collision {ref['collision']:.3f}, completed {ref['route_completion']:.3f}; "
        f"wrote {args.json}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
