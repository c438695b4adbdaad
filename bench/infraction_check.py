"""Intersection infractions of the reference planners and of random actions.

Runs the closed-loop suite (:func:`envs.suite.run_suite`, seeded, paired episodes)
for the ``idm`` and ``prediction`` (+ Const-Vel) planners, and for a random policy
that draws one of the discrete target speeds (0, 4.5, 9 m/s, as highway-env's
intersection) uniformly at every decision, on the signalised and the all-way-stop
presets. Writes both tables (infraction counts per episode, the CARLA-form driving
score beside the nuPlan-like score) and every row to one JSON file.

Usage:
    python bench/infraction_check.py [--episodes 10] [--json bench/results/infractions.json]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import logging  # noqa: E402
import subprocess  # noqa: E402

import numpy as np  # noqa: E402

COLUMNS = ("red_light", "stop_sign", "junction_blocking", "collision", "route_completion")


class RandomTargetSpeed:
    """A model for :class:`envs.planners.ModelPolicy`: a uniform draw of the discrete
    action at every decision (seeded)."""

    def __init__(self, n: int = 3, seed: int = 0) -> None:
        self.n = n
        self.rng = np.random.default_rng(seed)

    def predict(self, obs, deterministic: bool = True):
        return np.array([self.rng.integers(self.n)], np.int64), None


def main() -> None:
    from envs.suite import SuiteConfig, markdown_table, run_suite, write_json

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--episodes", type=int, default=10)
    ap.add_argument("--scenarios", default="urban-4way-signal,residential-4way-stop")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", default="bench/results/infractions.json")
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)
    scen = tuple(s for s in args.scenarios.split(",") if s)
    ref = SuiteConfig(
        planners=("idm", "prediction"),
        predictors=("const-vel",),
        scenarios=scen,
        episodes=args.episodes,
        seed=args.seed,
    )
    rnd = SuiteConfig(
        planners=("policy",),
        predictors=("none",),
        scenarios=scen,
        episodes=args.episodes,
        seed=args.seed,
        env={"action": "target_speed"},
        planner_kwargs={"policy": {"model": RandomTargetSpeed(seed=args.seed)}},
    )
    git = subprocess.run(
        ["git", "log", "-1", "--format=%H"], capture_output=True, text=True, check=False
    ).stdout.strip()
    dirty = subprocess.run(
        ["git", "status", "--short", "envs/"], capture_output=True, text=True, check=False
    ).stdout.split("\n")
    out = {
        "args": vars(args),
        "commit": git,
        "uncommitted_envs_files": [d for d in dirty if d],
        "reference": run_suite(ref),
        "random_target_speed": run_suite(rnd),
    }
    out["random_target_speed"]["config"]["planner_kwargs"] = {"policy": "RandomTargetSpeed"}
    for name in ("reference", "random_target_speed"):
        r = out[name]
        print(f"## {name}\n")
        print(markdown_table(r["by_scenario"], by_scenario=True))
        totals = {c: sum(row[c] or 0.0 for row in r["rows"]) for c in ("red_light", "stop_sign")}
        print(f"\ntotals over {len(r['rows'])} episodes: {totals}\n")
        out[name]["totals"] = totals
    print(f"results: {write_json(out, args.json)}")


if __name__ == "__main__":
    main()
