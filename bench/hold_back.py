"""Where the prediction-aware planner loses time: the decisions at which each predictor
held the ego back, over the suite's own episodes, by the kind of agent that did it.

    python bench/hold_back.py --scenarios urban-4way-signal,priority-4way --episodes 100 \
        --predictors const-vel,drogon --json bench/results/closed_loop_hold_back.json

Every episode is replayed with :func:`envs.explain.explain_episode` (the suite's seeds
and settings: seed 0, K = 20, 40 s, as the 200-episode suite), so its outcome is the
suite's row. A decision is *held back* when the planner commanded less than IDM allowed
because the profile it wanted was over ``max_risk``; it is charged to the agent with the
largest weight of hitting samples, by that agent's kind (``envs.explain.AGENT_KINDS``:
a pedestrian or cyclist, a standing agent, one driving the ego's direction, crossing, or
oncoming). The JSON holds each episode's held-back seconds by kind and its outcome, and
per predictor the totals, also over the episodes where that predictor times out and
another arrives. ``--predictor-config`` sets predictor options as ``closed-loop`` does
(recorded in the JSON's setup, with every predictor's resolved settings). Resumable: a
run started again skips the episodes already in the JSON (same settings); the JSON is
written after every episode.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

SETUP_KEYS = ("seed", "samples", "time_limit_s", "replan_hz", "horizon_steps")


def summarize_episode(out: dict) -> dict:
    """One replayed episode (``explain_episode``'s result) -> its outcome and held-back
    seconds by agent kind."""
    from envs.explain import AGENT_KINDS

    by_kind = dict.fromkeys(AGENT_KINDS, 0.0)
    held = 0
    for d in out["decisions"]:
        if d["held"]:
            held += 1
            if d["agents"]:
                by_kind[d["agents"][0]["kind"]] += 0.1
    row = out["row"]
    return {
        "termination": row.get("termination"),
        "arrived": row.get("termination") == "arrived",
        "collision": bool(row.get("collision")),
        "sim_s": row.get("sim_s"),
        "held_s": round(0.1 * held, 1),
        "held_s_by_kind": {k: round(v, 1) for k, v in by_kind.items()},
    }


def summarize(episodes: dict[str, dict[str, dict]]) -> dict[str, dict]:
    """Per predictor: episodes, arrivals, mean held-back seconds per episode (by kind),
    and the same over the episodes where it times out and another predictor arrives."""
    from envs.explain import AGENT_KINDS

    out = {}
    keys = set.intersection(*(set(e) for e in episodes.values())) if episodes else set()
    for name, eps in episodes.items():
        mine = [eps[k] for k in sorted(keys)]
        lost = [
            eps[k]
            for k in sorted(keys)
            if eps[k]["termination"] == "time_limit"
            and any(o[k]["arrived"] for n, o in episodes.items() if n != name)
        ]

        def mean(rows: list[dict], kind: str | None = None) -> float:
            if not rows:
                return 0.0
            vals = [r["held_s"] if kind is None else r["held_s_by_kind"][kind] for r in rows]
            return round(sum(vals) / len(rows), 2)

        out[name] = {
            "episodes": len(mine),
            "arrived": sum(r["arrived"] for r in mine),
            "held_s_per_episode": mean(mine),
            "held_s_per_episode_by_kind": {k: mean(mine, k) for k in AGENT_KINDS},
            "timed_out_where_another_arrived": len(lost),
            "held_s_in_those": mean(lost),
            "held_s_in_those_by_kind": {k: mean(lost, k) for k in AGENT_KINDS},
        }
    return out


def _replay(args: tuple) -> tuple[str, str, dict]:
    predictor, scenario, episode, setup = args
    import torch

    torch.set_num_threads(1)
    from envs.explain import explain_episode
    from envs.suite import SuiteConfig

    cfg = SuiteConfig(
        planners=("prediction",), predictors=(predictor,), scenarios=(scenario,),
        episodes=episode + 1, seed=setup["seed"], num_samples=setup["samples"],
        replan_hz=setup["replan_hz"], horizon_steps=setup["horizon_steps"],
        env={"time_limit_s": setup["time_limit_s"]},
        predictor_kwargs=setup.get("predictor_kwargs", {}),
    )  # fmt: skip
    return (
        predictor,
        f"{scenario}/{episode}",
        summarize_episode(explain_episode(cfg, scenario, episode)),
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--scenarios", default="urban-4way-signal,priority-4way")
    ap.add_argument("--episodes", type=int, default=100, help="per scenario")
    ap.add_argument("--predictors", default="const-vel,drogon")
    ap.add_argument("--seed", type=int, default=0, help="suite seed")
    ap.add_argument("--samples", type=int, default=20, help="K")
    ap.add_argument("--time-limit-s", type=float, default=40.0)
    ap.add_argument("--replan-hz", type=float, default=2.0)
    ap.add_argument("--horizon-steps", type=int, default=40)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument(
        "--predictor-config",
        default=None,
        help="""predictor options as closed-loop takes them, e.g. '{"drogon": {"standing": "model"}}'""",
    )
    ap.add_argument("--json", type=Path, required=True)
    args = ap.parse_args(argv)
    if args.episodes < 1 or args.workers < 1 or args.samples < 1:
        ap.error("--episodes, --workers and --samples: expected >= 1")
    from envs.predictors import ENV_PREDICTORS
    from scenarios.atomic import atomic_write_text

    predictors = [p for p in args.predictors.split(",") if p]
    scenarios = [s for s in args.scenarios.split(",") if s]
    bad = [p for p in predictors if p not in ENV_PREDICTORS or p == "none"]
    if bad or not predictors or not scenarios:
        ap.error(f"--predictors {bad or predictors}: expected names of {sorted(ENV_PREDICTORS)}")
    setup = {
        "seed": args.seed,
        "samples": args.samples,
        "time_limit_s": args.time_limit_s,
        "replan_hz": args.replan_hz,
        "horizon_steps": args.horizon_steps,
    }
    import click

    from envs.commands import _per_name_json

    try:
        options = _per_name_json(
            args.predictor_config, "--predictor-config", '{"drogon": {"standing": "model"}}'
        )
    except click.UsageError as exc:
        ap.error(str(exc))
    unknown = sorted(set(options) - set(predictors))
    if unknown:
        ap.error(f"--predictor-config names {unknown}, which --predictors does not run")
    if options:  # recorded only when given
        setup["predictor_kwargs"] = options
    from envs.predictors import predictor_settings

    # every setting each predictor replays with, defaults resolved: a run resumed after a
    # default changed is refused rather than mixed with episodes of the old setting
    setup["predictor_settings"] = {
        p: predictor_settings(p, **options.get(p, {})) for p in predictors
    }
    doc = {"setup": setup, "episodes": {p: {} for p in predictors}}
    if args.json.exists():
        old = json.loads(args.json.read_text())
        if old.get("setup") != setup:
            ap.error(f"{args.json} holds another setup {old.get('setup')}; use another --json")
        for p in predictors:
            doc["episodes"][p] = old["episodes"].get(p, {})
    todo = [
        (p, s, e, setup)
        for p in predictors
        for s in scenarios
        for e in range(args.episodes)
        if f"{s}/{e}" not in doc["episodes"][p]
    ]
    t0 = time.monotonic()

    def write() -> None:
        doc["summary"] = summarize(doc["episodes"])
        args.json.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(args.json, json.dumps(doc, indent=1, sort_keys=True))

    import multiprocessing as mp

    from sim.generate import single_threaded_children

    with single_threaded_children(), mp.get_context("spawn").Pool(args.workers) as pool:
        for i, (p, key, ep) in enumerate(pool.imap_unordered(_replay, todo), 1):
            doc["episodes"][p][key] = ep
            write()
            print(
                f"[{i}/{len(todo)}] {p} {key}: {ep['termination']}, held back {ep['held_s']} s "
                f"({time.monotonic() - t0:.0f} s)",
                flush=True,
            )
    write()
    for p, r in doc["summary"].items():
        print(
            f"{p}: {r['arrived']}/{r['episodes']} arrived, held back "
            f"{r['held_s_per_episode']} s per episode {r['held_s_per_episode_by_kind']}"
        )
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
