"""How well predictors forecast inside the closed loop, where the ego is a planner.

    python bench/in_loop_accuracy.py --scenarios urban-4way-signal,priority-4way \
        --episodes 5 --seed 0 --json bench/results/in_loop_accuracy.json

Open-loop tables score a predictor on recorded SUMO traffic. In the closed loop the
ego is driven by the prediction-aware planner instead, and the others react to it.
This script drives the suite's episodes (same seeds as ``drogon-sim closed-loop
--seed S``) with the prediction-aware planner on DROGON's futures (agents that leave
its grid and agents that stand handed over to Const-Vel, the adapter's defaults), and
scores, on the same states, three predictions of every replan: what the planner got
(``drogon``), the model's own output for every agent before the hand-over (``drogon
(model only)``), and Const-Vel's. Once the episode is over, each is scored against
where the agents really went:

* ``fde_top_m``: error of the most likely sample at the horizon;
* ``fde_expected_m``: the weight-averaged error over the K samples (what a
  planner that trusts the weights expects to be off by);
* ``fde_min_m``: the best of K;
* ``weight_near``: the weight the predictor puts within 2 m of the truth;
* ``weight_far``: the weight it puts more than 4 m from the truth (futures that
  did not happen, which a risk test counts as much as real ones).

Each is split by what the agent did at the prediction time (``standing`` below
0.5 m/s, or ``moving``) and, for moving agents, by whether its constant-velocity path
leaves the grid within the horizon (``moving, leaves grid``: the agents handed over),
and whether it is inside the junction (``moving, in the junction``: on an internal edge).

``--lanes SETTING`` also scores, on the same states, what the planner would have got
with the adapter's ``lanes`` setting ``SETTING`` (the model's own output with that lane
prior, the same agents handed over): ``drogon (lanes=SETTING)``. The episodes are still
driven on the adapter's defaults.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

HORIZONS_STEPS = (10, 20, 30, 40)
NEAR_M, FAR_M = 2.0, 4.0
STANDING_MPS = 0.5


def score(
    pred, truth: dict[str, np.ndarray], groups: dict[str, tuple[str, ...]], acc: dict
) -> None:
    """Add one prediction's errors to ``acc[(group, horizon)]`` lists.

    ``truth[agent]`` is ``(T, 2)`` world centres after the prediction time (NaN where the
    agent was not seen); ``groups[agent]`` the groups it counts in besides ``all``."""
    for i, aid in enumerate(pred.agent_ids):
        if not pred.valid[i] or aid not in truth:
            continue
        w = pred.weights[i].astype(np.float64)
        w = w / max(w.sum(), 1e-9)
        for h in HORIZONS_STEPS:
            if h > pred.xy_m.shape[2] or h > truth[aid].shape[0]:
                continue
            true = truth[aid][h - 1]
            if not np.all(np.isfinite(true)):
                continue
            d = np.linalg.norm(pred.xy_m[i, :, h - 1].astype(np.float64) - true, axis=-1)  # (K,)
            row = {
                "fde_top_m": float(d[int(np.argmax(w))]),
                "fde_expected_m": float(np.dot(w, d)),
                "fde_min_m": float(d.min()),
                "weight_near": float(w[d <= NEAR_M].sum()),
                "weight_far": float(w[d > FAR_M].sum()),
            }
            for g in ("all", *groups.get(aid, ())):
                for k, v in row.items():
                    acc[(g, h)][k].append(v)


def lanes_variant(env, pred, raw, handed: set, lanes: str):
    """What the planner would have got with the adapter's ``lanes`` setting instead, on
    the same state: the model's own output ``raw`` with that lane prior, and the agents
    handed over (``handed``) as in ``pred``."""
    from envs.drogon_adapter import DrogonEnvPredictor
    from envs.prediction import WorldPrediction

    skip = np.array([a in handed for a in raw.agent_ids], bool)
    if lanes == "model":
        out = raw
    else:
        out = DrogonEnvPredictor.keep_lanes(env, raw, skip=skip, through=lanes == "through")
    xy, w, valid = out.xy_m.copy(), out.weights.copy(), out.valid.copy()
    xy[skip], w[skip], valid[skip] = pred.xy_m[skip], pred.weights[skip], pred.valid[skip]
    return WorldPrediction(pred.agent_ids, xy, w, pred.intention, valid, pred.time_s)


def run_episode(env, planner, driver, seed: int, horizon: int, lanes: str | None = None):
    """Drive one episode; returns, per replan, ``(step, what the planner got, the model's
    own output, Const-Vel's, groups per agent[, with the ``lanes`` setting])``, and the
    agents' positions per step."""
    from envs.prediction import const_vel_prediction

    obs, _ = env.reset(seed=seed)
    u = env.unwrapped
    dt = 0.1
    records = []
    positions: list[dict[str, np.ndarray]] = []
    seen = -1
    while True:
        if env.replans != seen:  # a new prediction was made for this observation
            seen = env.replans
            pred = env._last
            ids = list(pred.agent_ids)
            xy, _, valid = u.history.tracks(ids, 2)
            handed = set(driver.last_handed_over)
            groups = {}
            edges = dict(zip(u.agents.ids, u.agents.road_ids, strict=True))
            for j, a in enumerate(ids):
                v = float(np.linalg.norm(xy[j, 1] - xy[j, 0]) / dt) if valid[j].all() else 0.0
                if v < STANDING_MPS:
                    groups[a] = ("standing",)
                else:
                    groups[a] = (
                        "moving",
                        "moving, leaves grid" if a in handed else "moving, in grid",
                    )
                    if edges.get(a, "").startswith(":"):  # on an internal edge
                        groups[a] += ("moving, in the junction",)
            cvp = const_vel_prediction(u, tuple(ids), 1, horizon)
            raw = driver.last_model_prediction
            rec = (len(positions), pred, raw, cvp, groups)
            if lanes is not None:
                rec += (lanes_variant(u, pred, raw, handed, lanes),)
            records.append(rec)
        frame = u.history.frames[-1]
        positions.append({a: frame.xy_m[j].astype(np.float64) for j, a in enumerate(frame.ids)})
        obs, _, term, trunc, info = env.step(planner.act(obs))
        if term or trunc:
            frame = u.history.frames[-1]
            positions.append({a: frame.xy_m[j].astype(np.float64) for j, a in enumerate(frame.ids)})
            return records, positions, info


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--scenarios", default="urban-4way-signal,priority-4way")
    ap.add_argument("--episodes", type=int, default=5, help="per scenario")
    ap.add_argument("--seed", type=int, default=0, help="suite seed")
    ap.add_argument("--samples", type=int, default=20)
    ap.add_argument("--frames", default=None, help="DROGON's frames: lidar (default) or analytic")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument(
        "--lanes",
        choices=("model", "keep", "through"),
        default=None,
        help="also score, on the same states, DROGON with this lanes setting of the adapter",
    )
    ap.add_argument("--json", type=Path, default=Path("bench/results/in_loop_accuracy.json"))
    args = ap.parse_args(argv)

    import gymnasium as gym
    import torch

    import envs  # noqa: F401
    from envs.planners import make_planner
    from envs.predictors import DEFAULT_CHECKPOINT, make_env_predictor
    from envs.suite import episode_seed, resolve_roots
    from envs.wrappers import PredictionObservation
    from scenarios.atomic import atomic_write_text

    torch.set_num_threads(args.threads)
    horizon = max(HORIZONS_STEPS)
    scenarios = tuple(s.strip() for s in args.scenarios.split(",") if s.strip())
    roots = resolve_roots(scenarios, None)
    driver = make_env_predictor("drogon", **({"bev": args.frames} if args.frames else {}))
    names = ("drogon", "drogon (model only)", "const-vel")
    if args.lanes is not None:
        names += (f"drogon (lanes={args.lanes})",)
    acc = {name: defaultdict(lambda: defaultdict(list)) for name in names}
    episodes = []
    t0 = time.monotonic()
    for sc in scenarios:
        env = PredictionObservation(
            gym.make(
                "drogon_sim/Intersection-v0", config={"scenario": roots[sc], "time_limit_s": 40}
            ),
            driver,
            replan_hz=2.0,
            num_samples=args.samples,
            horizon_steps=horizon,
        )
        try:
            for ep in range(args.episodes):
                seed = episode_seed(args.seed, sc, ep)
                planner = make_planner("prediction")
                planner.reset()
                records, positions, info = run_episode(
                    env, planner, driver, seed, horizon, args.lanes
                )
                for step, pred, raw, cvp, groups, *variant in records:
                    truth = {}
                    for aid in pred.agent_ids:
                        track = np.full((horizon, 2), np.nan)
                        for h in range(1, horizon + 1):
                            if step + h < len(positions) and aid in positions[step + h]:
                                track[h - 1] = positions[step + h][aid]
                        truth[aid] = track
                    for name, p in zip(names, (pred, raw, cvp, *variant), strict=True):
                        score(p, truth, groups, acc[name])
                m = info.get("metrics", {})
                episodes.append(
                    {
                        "scenario": sc,
                        "episode": ep,
                        "seed": seed,
                        "replans": len(records),
                        "completed": m.get("route_completion"),
                        "collision": m.get("collision"),
                    }
                )
                print(
                    f"in-loop accuracy: {sc} episode {ep} ({len(records)} predictions, "
                    f"{time.monotonic() - t0:.0f} s)",
                    flush=True,
                )
        finally:
            env.close()
    summary: dict = {}
    for name, a in acc.items():
        summary[name] = {
            f"{g}@{h / 10:.0f}s": {
                **{k: float(np.mean(v)) for k, v in d.items()},
                "n": len(d["fde_top_m"]),
            }
            for (g, h), d in sorted(a.items())
        }
    out = {
        "setup": {
            "driver": "drogon",
            "frames": driver.frames,
            "checkpoint": str(DEFAULT_CHECKPOINT.relative_to(ROOT)),
            "scenarios": list(scenarios),
            "episodes_per_scenario": args.episodes,
            "seed": args.seed,
            "samples": args.samples,
            "near_m": NEAR_M,
            "far_m": FAR_M,
            "standing_mps": STANDING_MPS,
            "lanes_variant": args.lanes,
        },
        "summary": summary,
        "episodes": episodes,
    }
    args.json.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.json, json.dumps(out, indent=1, sort_keys=True, default=str))
    for name, s in summary.items():
        for key in ("standing@2s", "moving, in grid@2s", "moving, leaves grid@2s", "all@4s"):
            if key in s:
                r = s[key]
                print(
                    f"{name:>20} {key:<24} n={r['n']:5d} top {r['fde_top_m']:.2f} "
                    f"expected {r['fde_expected_m']:.2f} min {r['fde_min_m']:.2f} "
                    f"near {r['weight_near']:.2f} far {r['weight_far']:.2f}"
                )
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
