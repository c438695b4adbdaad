"""The DROGON row of the closed-loop suite with a chosen BEV frame source.

Runs the prediction-aware planner with DROGON (shipped checkpoint) on the suite of
``bench/results/closed_loop_drogon100.json`` (``urban-4way-signal`` and
``priority-4way``, suite seed 0, 40 s episodes, 2 Hz replanning, K = 6, 40 steps),
the first ``--episodes`` episodes per scenario (the same episode seeds as that run),
with DROGON's frames drawn by ``--frames`` (:data:`envs.bev.FRAME_SOURCES`). The JSON
is a suite result (:func:`envs.suite.run_suite`) plus ``frames`` and the committed
run's rows of the same episodes summarized (``reference``), for a paired comparison.

Usage:
    python bench/bev_gap_suite.py --frames lidar --episodes 25 \
        --json bench/results/bev_gap_closed_loop_lidar.json [--workers 1]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import logging  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

REFERENCE = Path(__file__).resolve().parent / "results" / "closed_loop_drogon100.json"
"""The committed 200-episode DROGON run (analytic frames, the former default)."""


def main(argv: list[str] | None = None) -> None:
    from envs.bev import FRAME_SOURCES
    from envs.suite import SuiteConfig, markdown_table, run_suite, summarize, write_json

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", required=True, choices=FRAME_SOURCES)
    ap.add_argument("--episodes", type=int, default=100, help="per scenario")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--json", type=Path, required=True)
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s")
    ref = json.loads(REFERENCE.read_text())
    rc = ref["config"]
    cfg = SuiteConfig(
        planners=tuple(rc["planners"]),
        predictors=tuple(rc["predictors"]),
        scenarios=tuple(rc["scenarios"]),
        episodes=args.episodes,
        seed=rc["seed"],
        replan_hz=rc["replan_hz"],
        num_samples=rc["num_samples"],
        horizon_steps=rc["horizon_steps"],
        env=rc["env"],
        predictor_kwargs={"drogon": {"bev": args.frames}},
    )

    def progress(done: int, total: int) -> None:
        logging.info("%d/%d episodes", done, total)

    res = run_suite(cfg, workers=args.workers, progress=progress)
    res["frames"] = args.frames
    res["command"] = "python " + " ".join(sys.argv)
    same = [r for r in ref["rows"] if r["episode"] < args.episodes]
    res["reference"] = {
        "path": str(REFERENCE.relative_to(REFERENCE.parent.parent.parent)),
        "frames": "analytic",
        "table": summarize(same),
        "by_scenario": summarize(same, by_scenario=True),
    }
    write_json(res, args.json)
    print(f"frames: {args.frames}")
    print(markdown_table(res["table"]))
    print(markdown_table(res["by_scenario"], by_scenario=True))
    print(f"reference ({REFERENCE.name}, same episodes, analytic frames):")
    print(markdown_table(res["reference"]["table"]))
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
