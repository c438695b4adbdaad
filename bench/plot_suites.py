"""Draw one closed-loop picture from several suite results (``closed-loop --json`` files).

Suites run separately with the same seeds (e.g. the DROGON row added to an earlier run)
are drawn side by side, one bar group per (planner, predictor) pair.

Usage::

    python bench/plot_suites.py bench/results/closed_loop_suite.json \
        bench/results/closed_loop_drogon100.json --out docs/img/closed_loop_suite.png
"""

from __future__ import annotations

import argparse
import json

from envs.plots import plot_suite

ORDER = {"none": 0, "const-vel": 1, "drogon": 2, "oracle": 3}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("results", nargs="+", help="suite JSON files written by closed-loop --json")
    ap.add_argument("--out", required=True, help="PNG to write")
    ap.add_argument("--title", default="")
    args = ap.parse_args()
    table = []
    for path in args.results:
        with open(path) as f:
            table += json.load(f)["table"]
    pairs = [(r["planner"], r["predictor"]) for r in table]
    if len(set(pairs)) != len(pairs):
        ap.error(f"a (planner, predictor) pair appears in more than one file: {sorted(pairs)}")
    table.sort(key=lambda r: (ORDER.get(r["predictor"], len(ORDER)), r["planner"]))
    print(plot_suite(table, args.out, title=args.title))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
