"""The prediction-aware planner's parameters swept in closed loop, on episodes apart from
the suite's.

    # the body model and its clearance
    python bench/planner_sweep.py --grid body=boxes,discs --grid safety_margin_m=1.0,0.75,0.5 \
        --json bench/results/closed_loop_body_margin.json
    # the risk limit
    python bench/planner_sweep.py --grid max_risk=0.1,0.2,0.3 \
        --json bench/results/closed_loop_risk_sweep.json

Every point of the grid (the product of the ``--grid`` lists, laid on
``PredictionPlannerParams``' defaults and on ``--set``) is one ``run_suite`` of the
prediction-aware planner with each of ``--predictors``, on suite seed 1 by default (the
200-episode suite uses seed 0): parameters are picked on these episodes and confirmed on
the suite's, the way a held-out parameter is picked. The JSON holds, per point, the
parameters, every setting the planner drove with (defaults resolved) and each
predictor's table row. It is written after every point, and a run started again skips
the points already in it (same settings), so an interrupted sweep goes on where it
stopped.

A deterministic predictor (Const-Vel, Oracle: one future per agent, weight 1) gives every
profile a risk of 0 or 1, so ``max_risk`` changes nothing for it; its rows show that.
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def parse_value(text: str):
    """A grid or ``--set`` value: JSON where it parses (numbers, booleans), else a string."""
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def parse_grid(items: list[str]) -> dict[str, list]:
    """``["body=boxes,discs", "safety_margin_m=1,0.5"]`` -> ``{"body": [...], ...}``."""
    grid: dict[str, list] = {}
    for item in items:
        name, sep, values = item.partition("=")
        vals = [parse_value(v.strip()) for v in values.split(",") if v.strip()]
        if not sep or not name.strip() or not vals:
            raise ValueError(f"--grid {item!r}: expected NAME=V1,V2,...")
        if name.strip() in grid:
            raise ValueError(f"--grid {name.strip()!r} given twice")
        grid[name.strip()] = vals
    return grid


def parse_set(items: list[str]) -> dict:
    out = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or not name.strip():
            raise ValueError(f"--set {item!r}: expected NAME=VALUE")
        out[name.strip()] = parse_value(value.strip())
    return out


def grid_points(grid: dict[str, list], fixed: dict) -> list[dict]:
    """The product of the grid's lists, each point with ``fixed`` under it.

    Raises:
        ValueError: a name is not a parameter of the prediction-aware planner, or a value
            is refused by it (the planner's own message).
    """
    from envs.planners import PredictionAwarePlanner

    names = list(grid)
    points = [
        {**fixed, **dict(zip(names, combo, strict=True))}
        for combo in itertools.product(*(grid[n] for n in names))
    ]
    for p in points:
        PredictionAwarePlanner.settings(**p)  # unknown names and bad values, before running
    return points


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument(
        "--grid", action="append", default=[], metavar="NAME=V1,V2",
        help="a PredictionPlannerParams field and its values (repeat for a product)",
    )  # fmt: skip
    ap.add_argument(
        "--set", action="append", default=[], metavar="NAME=VALUE",
        help="a PredictionPlannerParams field held at one value at every point",
    )  # fmt: skip
    ap.add_argument("--predictors", default="const-vel,drogon")
    ap.add_argument("--scenarios", default="urban-4way-signal,priority-4way")
    ap.add_argument("--episodes", type=int, default=25, help="episodes per scenario and point")
    ap.add_argument("--seed", type=int, default=1, help="suite seed (the suite itself uses 0)")
    ap.add_argument("--samples", type=int, default=20, help="K")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--time-limit-s", type=float, default=40.0)
    ap.add_argument("--json", type=Path, required=True)
    args = ap.parse_args(argv)
    try:
        grid = parse_grid(args.grid)
        fixed = parse_set(args.set)
        if not grid:
            raise ValueError("give at least one --grid NAME=V1,V2,...")
        points = grid_points(grid, fixed)
    except ValueError as e:
        ap.error(str(e))
    predictors = tuple(p.strip() for p in args.predictors.split(",") if p.strip())
    scenarios = tuple(s.strip() for s in args.scenarios.split(",") if s.strip())

    from envs.planners import PredictionAwarePlanner
    from envs.predictors import predictor_settings
    from envs.suite import SuiteConfig, run_suite
    from scenarios.atomic import atomic_write_text

    def suite_config(params: dict) -> SuiteConfig:
        return SuiteConfig(
            planners=("prediction",),
            predictors=predictors,
            scenarios=scenarios,
            episodes=args.episodes,
            seed=args.seed,
            num_samples=args.samples,
            env={"time_limit_s": args.time_limit_s},
            planner_kwargs={"prediction": params},
        )

    try:  # unknown predictors, bad counts: refused before anything runs
        suite_config(points[0])
    except ValueError as e:
        ap.error(str(e))

    setup = {
        "scenarios": list(scenarios),
        "episodes_per_scenario": args.episodes,
        "seed": args.seed,
        "samples": args.samples,
        "time_limit_s": args.time_limit_s,
        "predictors": list(predictors),
        "grid": grid,
        "fixed": fixed,
        # every predictor's settings, defaults resolved: a sweep resumed after a default
        # changed is refused rather than mixed with points of the old setting
        "predictor_settings": {p: predictor_settings(p) for p in predictors},
    }
    out: dict = {"setup": setup, "points": []}
    if args.json.exists():
        old = json.loads(args.json.read_text())
        if old.get("setup") == setup:
            out = old
        else:
            ap.error(
                f"{args.json} holds a sweep with other settings; pass another --json or "
                "delete it to start over"
            )
    done = {json.dumps(p["params"], sort_keys=True) for p in out["points"]}
    for i, params in enumerate(points, 1):
        key = json.dumps(params, sort_keys=True)
        if key in done:
            print(f"sweep {i}/{len(points)} {params}: in {args.json}, skipped", flush=True)
            continue
        print(f"sweep {i}/{len(points)} {params}", flush=True)
        t0 = time.monotonic()
        res = run_suite(suite_config(params), workers=args.workers)
        rows = {r["predictor"]: r for r in res["table"]}
        out["points"].append(
            {
                "params": params,
                "settings": PredictionAwarePlanner.settings(**params),
                "rows": rows,
                "wall_s": round(time.monotonic() - t0, 1),
            }
        )
        for q, r in rows.items():
            print(
                f"  {q}: collision {r['collision']:.3f} (at fault {r['at_fault_collision']:.3f}),"
                f" completed {r['route_completion']:.3f}, comfort {r['comfort']:.3f}",
                flush=True,
            )
        args.json.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(args.json, json.dumps(out, indent=1, sort_keys=True, default=str))
    print(f"wrote {args.json} ({len(out['points'])} points)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
