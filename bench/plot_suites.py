"""Draw one closed-loop picture from several suite results (``closed-loop --json`` files).

Suites run separately with the same seeds (e.g. the DROGON row added to an earlier run)
are drawn side by side, one bar group per (planner, predictor) pair.

With ``--pool`` the files are suites of the same pairs on different seeds instead, and
each pair's episodes are pooled over them (``envs.suite.summarize`` of all their episodes).

Usage::

    python bench/plot_suites.py bench/results/closed_loop_suite.json \
        bench/results/closed_loop_drogon100.json --out docs/img/closed_loop_suite.png
    python bench/plot_suites.py bench/results/closed_loop_confirm_seed2{0,1,2,3,4}.json --pool \
        --out docs/img/closed_loop_confirm.png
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
    ap.add_argument(
        "--pool", action="store_true", help="pool each pair's episodes over the files (seeds)"
    )
    args = ap.parse_args()
    results = []
    for path in args.results:
        with open(path) as f:
            results.append(json.load(f))
    if args.pool:
        from envs.suite import summarize

        table = summarize([row for r in results for row in r["rows"]])
    else:
        table = [row for r in results for row in r["table"]]
    pairs = [(r["planner"], r["predictor"]) for r in table]
    if len(set(pairs)) != len(pairs):
        ap.error(
            f"a (planner, predictor) pair appears in more than one file: {sorted(pairs)}"
            " (--pool pools them)"
        )
    table.sort(key=lambda r: (ORDER.get(r["predictor"], len(ORDER)), r["planner"]))
    print(plot_suite(table, args.out, title=args.title))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
