"""How long SUMO's own step takes inside the env, after a full env step and after the
simulation step alone, within the same episodes.

    python bench/sumo_step_split.py [--scenario urban-4way-signal] [--episodes 30] [--json out.json]

The env (IDM planner, Const-Vel predictions at 2 Hz) alternates, in blocks of ten SUMO
steps within each episode, between its full step (the simulation step, then the
observation, the prediction wrapper and the planner's decision) and the simulation step
alone (``_sim_step`` with the ego holding its speed: the traffic frame, the ego update,
collisions and the episode log, nothing else). SUMO's ``simulationStep`` is timed either
way (``SumoSimulation.sumo_wall_s``, as the throughput bench reads it); the first step of
each block, which follows the other kind, is left out. The ego is
in the network in both, with the same traffic, so a difference is what the Python run
between two SUMO steps costs SUMO's own step (for example by evicting its data from the
CPU caches). One process, one thread; medians and means in ms.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
from pathlib import Path

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

BLOCK = 10
"""SUMO steps per block of one kind."""


def measure(scenario: str, episodes: int, seed: int, max_steps: int = 200) -> dict:
    """SUMO step times (s) after each kind of step, over ``episodes`` episodes: the growth
    of :attr:`sim.runner.SumoSimulation.sumo_wall_s` over each one-SUMO-step env step."""
    import gymnasium as gym

    import envs  # noqa: F401
    from envs.actions import EgoCommand
    from envs.planners import make_planner
    from envs.wrappers import PredictionObservation

    times: dict[str, list[float]] = {"full env step": [], "simulation step alone": []}
    env = PredictionObservation(
        gym.make("drogon_sim/Intersection-v0", config={"scenario": scenario}), "const-vel"
    )
    try:
        planner, u = make_planner("idm"), env.unwrapped
        hold = EgoCommand(0.0, None, None, False)
        for ep in range(episodes):
            obs, _ = env.reset(seed=seed if ep == 0 else None)
            planner.reset()
            for i in range(max_steps):
                full = (i // BLOCK) % 2 == 0
                sim, before = u.sim, u.sim.sumo_wall_s
                if full:
                    obs, _, term, trunc, _ = env.step(planner.act(obs))
                    done = term or trunc
                else:
                    done = bool(u._sim_step(hold))
                if done:
                    break
                if i % BLOCK:  # the first step of a block follows the other kind
                    kind = "full env step" if full else "simulation step alone"
                    times[kind].append(sim.sumo_wall_s - before)
            print(f"episode {ep + 1}/{episodes}", flush=True)
    finally:
        env.close()
    return times


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenario", default="urban-4way-signal")
    ap.add_argument("--episodes", type=int, default=30)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    if args.episodes < 1:
        ap.error("--episodes: expected >= 1")
    times = measure(args.scenario, args.episodes, args.seed)
    out = {
        "setup": vars(args) | {"json": str(args.json) if args.json else None, "block": BLOCK},
        "sumo_step_ms": {
            k: {
                "steps": len(v),
                "median": 1e3 * statistics.median(v),
                "mean": 1e3 * statistics.fmean(v),
            }
            for k, v in times.items()
            if v
        },
    }
    for k, r in out["sumo_step_ms"].items():
        print(
            f"SUMO's step after a {k}: median {r['median']:.3f} ms, mean {r['mean']:.3f} ms ({r['steps']} steps)"
        )
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(out, indent=1))
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
