"""Closed-loop throughput: simulated seconds per wall second, against highway-env.

Runs, in one process and one after the other, for ``--repeats`` rounds of about
``--seconds`` wall seconds each:

* ``drogon_sim/Intersection-v0`` (SUMO) wrapped in :class:`envs.wrappers.PredictionObservation`
  with Const-Vel predictions at ``--replan-hz``, driven by the ``idm`` planner and by
  the ``prediction`` planner (decisions at 10 Hz, every SUMO step);
* highway-env's ``intersection-v0`` with its default configuration (15 Hz
  simulation, 1 Hz policy), idle action;
* optionally DROGON predictions at 2 Hz (``--drogon``, needs the checkpoint);
* for reference, SUMO stepped through :class:`sim.runner.SumoSimulation` alone (no
  env, no planner): the ceiling any env on this runner can reach;
* the IDM case and the runner on traci instead of libsumo (what a second env in a
  process runs on: ``sumo_backend="auto"``);
* the IDM case in a gymnasium ``AsyncVectorEnv`` of 1 and of 2 worker processes
  (planners in the main process; simulated seconds summed over the envs).

Simulated seconds are the episodes' own time (the ego's, from insertion; highway-env:
``1 / policy_frequency`` per step); wall time includes resets. Each env is seeded
once and then reset without a seed, as in RL training (the SUMO env then keeps its
traffic running between episodes, ``reuse_traffic``). The table gives the median
over rounds, per wall second and per CPU second of this process (the machine may
be shared), and the ratio to highway-env. One thread.

Usage:
    python -m app.bench.env [--scenario urban-4way-signal] [--seconds 10] [--repeats 3]
                            [--replan-hz 2] [--drogon] [--json out.json]

(``python bench/bench_env.py`` is the same.)
"""

from __future__ import annotations

import os

if __name__ == "__main__":  # run as a script: one BLAS/OpenMP thread, set before numpy loads
    for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from collections.abc import Callable  # noqa: E402

import numpy as np  # noqa: E402


def _rates(
    sim_s: float,
    steps: int,
    wall_s: float,
    cpu_s: float,
    episodes: int,
    sumo_s: float | None = None,
) -> dict:
    out = {
        "sim_s_per_wall_s": sim_s / wall_s,
        "sim_s_per_cpu_s": sim_s / cpu_s,
        "steps_per_s": steps / wall_s,
        "episodes": episodes,
    }
    if sumo_s is not None:  # the share of the wall time spent inside SUMO's own step
        out["sumo_share"] = sumo_s / wall_s
    return out


class _SumoClock:
    """Wall time inside SUMO's step (:attr:`sim.runner.SumoSimulation.sumo_wall_s`) of an
    env's simulations, read at episode ends; a simulation the env starts anew (after a
    SUMO failure) is counted from its start."""

    def __init__(self, env) -> None:
        self._env = env.unwrapped
        self._sim = None
        self._seen = 0.0
        self.total_s = 0.0

    def read(self) -> None:
        sim = self._env.sim
        if sim is None:
            return
        if sim is not self._sim:
            self._sim, self._seen = sim, 0.0
        self.total_s += sim.sumo_wall_s - self._seen
        self._seen = sim.sumo_wall_s


def run_sumo(
    scenario: str,
    planner: str,
    predictor: str,
    replan_hz: float,
    seconds: float,
    seed: int,
    period: int = 1,
    cut_episode: bool = False,
    backend: str = "libsumo",
) -> dict:
    """One run of the SUMO env for about ``seconds`` of wall time.

    With ``cut_episode`` the run stops as soon as ``seconds`` have passed, counting the
    unfinished episode's simulated time so far (for slow cases such as DROGON, whose
    episodes last about as long in wall time as in simulated time); otherwise the last
    episode is finished first.
    """
    import gymnasium as gym

    import envs  # noqa: F401
    from envs.planners import make_planner
    from envs.wrappers import PredictionObservation

    env = PredictionObservation(
        gym.make(
            "drogon_sim/Intersection-v0",
            config={
                "scenario": scenario,
                "policy_period_steps": period,
                "sumo_backend": backend,
            },
        ),
        predictor,
        replan_hz=replan_hz,
    )
    pl = make_planner(planner)
    sim_s = 0.0
    steps = 0
    episodes = 0
    clock = _SumoClock(env)
    try:
        t0, c0 = time.perf_counter(), time.process_time()
        while time.perf_counter() - t0 < seconds:
            # Seeded once, as in RL training: later resets keep the SUMO traffic running.
            clock.read()  # SUMO's time so far (a new simulation counts from its start)
            obs, _ = env.reset(seed=seed if episodes == 0 else None)
            pl.reset()
            while True:
                obs, _, term, trunc, info = env.step(pl.act(obs))
                steps += 1
                if term or trunc:
                    episodes += 1
                    break
                if cut_episode and time.perf_counter() - t0 >= seconds:
                    break
            sim_s += info["time_s"]
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        clock.read()
    finally:
        env.close()
    return _rates(sim_s, steps, wall, cpu, episodes, clock.total_s)


def run_runner(scenario: str, seconds: float, seed: int, backend: str = "libsumo") -> dict:
    """The ceiling: SUMO and :meth:`sim.runner.SumoSimulation.step` alone, no env."""
    from envs.scenario_source import resolve_scenario
    from sim.runner import SumoSimulation

    files = resolve_scenario(scenario)
    steps = 0
    wall = cpu = sumo = 0.0
    while wall < seconds:  # 300 simulated seconds per run, inside the scenario's demand
        with SumoSimulation(
            files.sumocfg, seed=seed + steps, extra_args=("--end", "1e7"), backend=backend
        ) as sim:
            sim.fast_forward(30.0)
            s0 = sim.sumo_wall_s
            t0, c0 = time.perf_counter(), time.process_time()
            for _ in range(3000):
                sim.step()
            wall += time.perf_counter() - t0
            cpu += time.process_time() - c0
            sumo += sim.sumo_wall_s - s0
            steps += 3000
    return _rates(0.1 * steps, steps, wall, cpu, 0, sumo)


def run_highway(seconds: float, seed: int) -> dict:
    import gymnasium as gym
    import highway_env  # noqa: F401

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        env = gym.make("intersection-v0")
    hz = env.unwrapped.config["policy_frequency"]
    sim_s = 0.0
    steps = 0
    episodes = 0
    try:
        t0, c0 = time.perf_counter(), time.process_time()
        env.reset(seed=seed)
        idle = 1  # DiscreteMetaAction IDLE
        while time.perf_counter() - t0 < seconds:
            _, _, term, trunc, _ = env.step(idle)
            steps += 1
            sim_s += 1.0 / hz
            if term or trunc:
                episodes += 1
                env.reset()
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    finally:
        env.close()
    return _rates(sim_s, steps, wall, cpu, episodes)


def run_vector(
    scenario: str, planner: str, workers: int, replan_hz: float, seconds: float, seed: int
) -> dict:
    """``workers`` SUMO envs (each with Const-Vel predictions) in a gymnasium
    ``AsyncVectorEnv``, one process each, driven by one planner per env in this
    process. Simulated seconds are 0.1 s per env step (autoreset steps excluded);
    CPU time includes the worker processes."""
    import gymnasium as gym

    import envs  # noqa: F401
    from envs.planners import make_planner
    from envs.wrappers import PredictionObservation

    def make():
        return PredictionObservation(
            gym.make("drogon_sim/Intersection-v0", config={"scenario": scenario}),
            "const-vel",
            replan_hz=replan_hz,
        )

    venv = gym.vector.AsyncVectorEnv([make] * workers)
    planners = [make_planner(planner) for _ in range(workers)]
    sim_s = 0.0
    steps = 0
    episodes = 0
    try:
        obs, _ = venv.reset(seed=[seed + i for i in range(workers)])
        done = [False] * workers
        t0 = time.perf_counter()
        c0 = os.times()
        while time.perf_counter() - t0 < seconds:
            acts = []
            for i, pl in enumerate(planners):
                if done[i]:
                    pl.reset()
                acts.append(pl.act({k: v[i] for k, v in obs.items()}))
            obs, _, term, trunc, _ = venv.step(np.stack(acts))
            live = sum(not d for d in done)
            sim_s += 0.1 * live
            steps += live
            done = list(term | trunc)
            episodes += int(sum(done))
        wall = time.perf_counter() - t0
    finally:
        venv.close()
    c1 = os.times()
    cpu = (c1.user + c1.system + c1.children_user + c1.children_system) - (
        c0.user + c0.system + c0.children_user + c0.children_system
    )
    return _rates(sim_s, steps, wall, max(cpu, 1e-9), episodes)


HIGHWAY = "highway-env intersection-v0"
"""Name of the baseline case in :func:`default_cases` (ratios are taken against it)."""


def default_cases(
    scenario: str = "urban-4way-signal",
    seconds: float = 10.0,
    seed: int = 0,
    replan_hz: float = 2.0,
    drogon: bool = False,
) -> dict[str, Callable[[], dict]]:
    """The measured cases, name -> zero-argument function returning one run's rates."""
    cases: dict[str, Callable[[], dict]] = {
        "sumo idm + const-vel": lambda: run_sumo(
            scenario, "idm", "const-vel", replan_hz, seconds, seed
        ),
        "sumo prediction + const-vel": lambda: run_sumo(
            scenario, "prediction", "const-vel", replan_hz, seconds, seed
        ),
        "sumo idm + const-vel, 2 Hz decisions": lambda: run_sumo(
            scenario, "idm", "const-vel", replan_hz, seconds, seed, period=5
        ),
        "sumo runner alone (no env; ceiling)": lambda: run_runner(scenario, seconds, seed),
        "sumo idm + const-vel, traci": lambda: run_sumo(
            scenario, "idm", "const-vel", replan_hz, seconds, seed, backend="traci"
        ),
        "sumo runner alone, traci": lambda: run_runner(scenario, seconds, seed, "traci"),
        "sumo idm + const-vel, AsyncVectorEnv 1 worker": lambda: run_vector(
            scenario, "idm", 1, replan_hz, seconds, seed
        ),
        "sumo idm + const-vel, AsyncVectorEnv 2 workers": lambda: run_vector(
            scenario, "idm", 2, replan_hz, seconds, seed
        ),
        HIGHWAY: lambda: run_highway(seconds, seed),
    }
    if drogon:
        cases["sumo prediction + drogon 2 Hz"] = lambda: run_sumo(
            scenario, "prediction", "drogon", 2.0, seconds, seed, cut_episode=True
        )
    return cases


def measure_cases(
    cases: dict[str, Callable[[], dict]], repeats: int = 3, baseline: str | None = HIGHWAY
) -> dict[str, dict]:
    """Run every case ``repeats`` times, interleaved, and take medians.

    Returns:
        name -> ``sim_s_per_wall_s``, ``sim_s_per_cpu_s``, ``steps_per_s`` and, for
        the SUMO cases, ``sumo_share`` (the wall time's share inside SUMO's own step)
        (medians), ``episodes`` (summed), ``vs_highway_wall`` / ``vs_highway_cpu`` (ratios of the
        medians to the ``baseline`` case's; absent without a baseline) and ``runs``.
    """
    runs: dict[str, list[dict]] = {k: [] for k in cases}
    for _ in range(repeats):
        for name, fn in cases.items():  # interleaved, so load changes hit every case alike
            runs[name].append(fn())
    out: dict[str, dict] = {}
    for name, rs in runs.items():
        out[name] = {
            "sim_s_per_wall_s": statistics.median(r["sim_s_per_wall_s"] for r in rs),
            "sim_s_per_cpu_s": statistics.median(r["sim_s_per_cpu_s"] for r in rs),
            "steps_per_s": statistics.median(r["steps_per_s"] for r in rs),
            "episodes": sum(r["episodes"] for r in rs),
            "runs": rs,
        }
        if all("sumo_share" in r for r in rs):
            out[name]["sumo_share"] = statistics.median(r["sumo_share"] for r in rs)
    if baseline is not None and baseline in out:
        hw, hw_cpu = out[baseline]["sim_s_per_wall_s"], out[baseline]["sim_s_per_cpu_s"]
        for r in out.values():
            r["vs_highway_wall"] = r["sim_s_per_wall_s"] / hw
            r["vs_highway_cpu"] = r["sim_s_per_cpu_s"] / hw_cpu
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenario", default="urban-4way-signal")
    ap.add_argument("--seconds", type=float, default=10.0, help="wall seconds per measurement")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--replan-hz", type=float, default=2.0)
    ap.add_argument("--drogon", action="store_true", help="also DROGON predictions at 2 Hz")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:
        pass
    cases = default_cases(args.scenario, args.seconds, args.seed, args.replan_hz, args.drogon)
    out = measure_cases(cases, args.repeats)
    print(
        "| case | sim s / wall s (median) | sim s / CPU s | env steps / s | episodes | vs highway-env (wall, CPU) |"
    )
    print("|---|---|---|---|---|---|")
    for name, r in out.items():
        print(
            f"| {name} | {r['sim_s_per_wall_s']:.1f} | {r['sim_s_per_cpu_s']:.1f} | "
            f"{r['steps_per_s']:.0f} | {r['episodes']} | "
            f"{r['vs_highway_wall']:.1f}x, {r['vs_highway_cpu']:.1f}x |"
        )
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"args": vars(args), "results": out, "cpu": os.cpu_count()}, f, indent=1)


if __name__ == "__main__":
    main()
