"""Why the prediction-aware planner drove as it did: one suite episode replayed, decision
by decision.

``drogon-sim explain --scenario urban-4way-signal --episode 45 --predictor drogon`` runs
the episode that ``closed-loop`` runs under the same suite seed (the same traffic, the
same predictions) and records, at every 10 Hz decision of
:class:`envs.planners.PredictionAwarePlanner`:

- the ego's speed, its distance to the junction's entry and the light ahead;
- ``cap``: the acceleration IDM and the curve speed allow (step 1 of the planner), and
  ``accel``: what the planner commanded; ``held`` where it commanded less than ``cap``
  because of a predicted conflict (more than :data:`HELD_BY_MPS2` below it, and the
  profile it wanted over ``max_risk``);
- ``wanted``: the fastest comfortable candidate within ``cap``, and its risk;
- the agents behind that risk: each scored agent's weight of predicted samples that come
  within the margin of the ``wanted`` profile (:class:`envs.planners.AgentRisks`), its
  position in the ego's frame, its speed, and whether it stands.

A planner that hesitates (the ego waits at a junction it could enter, or brakes for
an agent that passes) shows who made it hesitate and with how much predicted weight; the
per-step records go to JSON, and the lines where the ego was held back are printed.
"""

from __future__ import annotations

import time

import numpy as np

from envs.observations import AGENT_FEATURES, EGO_FEATURES
from envs.suite import (
    SuiteConfig,
    SuiteError,
    Task,
    _run_task,
    close_worker_env,
    episode_seed,
    resolve_roots,
)

HELD_BY_MPS2 = 0.1
"""A decision counts as held back when the command is this far below ``cap`` (m/s^2)."""

STANDS_BELOW_MPS = 0.5
"""An agent slower than this counts as standing in the records (m/s)."""

AGENT_KINDS = ("vulnerable", "standing", "same direction", "crossing", "oncoming")
"""How an agent moves relative to the ego (:func:`agent_kind`)."""

PARALLEL_COS = 0.7
"""Agents heading within about 45 deg of the ego's heading (or of its reverse) count as
driving the same direction (oncoming); the others as crossing."""


def agent_kind(cos_h: float, speed_mps: float, vulnerable: bool) -> str:
    """One of :data:`AGENT_KINDS`: a pedestrian or cyclist; else standing (slower than
    :data:`STANDS_BELOW_MPS`); else by its heading in the ego's frame."""
    if vulnerable:
        return "vulnerable"
    if speed_mps < STANDS_BELOW_MPS:
        return "standing"
    if cos_h > PARALLEL_COS:
        return "same direction"
    if cos_h < -PARALLEL_COS:
        return "oncoming"
    return "crossing"


_E = {k: i for i, k in enumerate(EGO_FEATURES)}
_A = {k: i for i, k in enumerate(AGENT_FEATURES)}


def decision_record(t_s: float, obs: dict, planner, action, ids: tuple[str, ...]) -> dict:
    """One decision of a :class:`~envs.planners.PredictionAwarePlanner`, read from what
    its ``act(obs)`` just recorded (``last_accel_cap``, ``last_risks``,
    ``last_agent_risks``), as a JSON-ready dict; ``ids`` names the rows of
    ``obs["agents"]``."""
    ego = obs["ego"]
    cap = float(planner.last_accel_cap)
    accel = float(np.asarray(action).reshape(-1)[0])
    accs = sorted(float(a) for a in planner.params.accels_mps2)
    within = [a for a in accs if a <= cap]
    wanted = max(within) if within else accs[0]
    risks = {f"{a:g}": round(float(r), 4) for a, r in sorted(planner.last_risks.items())}
    agents = []
    tab = obs["agents"]
    for row, p in sorted(planner.last_agent_risks.for_accel(wanted).items(), key=lambda kv: -kv[1]):
        a = tab[row]
        speed = float(np.hypot(a[_A["vx_mps"]], a[_A["vy_mps"]]))
        vulnerable = bool(a[_A["vulnerable"]] > 0.5)
        agents.append(
            {
                "id": ids[row] if row < len(ids) else str(row),
                "p": round(p, 4),
                "x_m": round(float(a[_A["x_m"]]), 2),
                "y_m": round(float(a[_A["y_m"]]), 2),
                "speed_mps": round(speed, 2),
                "stands": speed < STANDS_BELOW_MPS,
                "vulnerable": vulnerable,
                "kind": agent_kind(float(a[_A["cos_h"]]), speed, vulnerable),
            }
        )
    return {
        "t_s": round(t_s, 2),
        "speed_mps": round(float(ego[_E["speed_mps"]]), 3),
        "to_entry_m": round(float(ego[_E["dist_to_entry_m"]]), 2),
        "signal": round(float(ego[_E["signal_state"]]), 2),
        "signal_dist_m": round(float(ego[_E["signal_dist_m"]]), 2),
        "cap_mps2": round(cap, 3),
        "accel_mps2": round(accel, 3),
        "held": bool(
            accel < cap - HELD_BY_MPS2
            and planner.last_risks.get(wanted, 0.0) > planner.params.max_risk
        ),
        "wanted_mps2": wanted,
        "wanted_risk": round(float(planner.last_risks.get(wanted, 0.0)), 4),
        "risks": risks,
        "standing_s": round(float(planner._stand_s), 2),
        "agents": agents,
    }


def explain_episode(cfg: SuiteConfig, scenario: str, episode: int) -> dict:
    """Replay episode ``episode`` of ``scenario`` under ``cfg`` (one planner,
    ``prediction``; one predictor) and record every decision.

    Returns:
        ``{"row": the suite's row of the episode, "decisions": [decision_record, ...]}``.

    Raises:
        SuiteError: ``cfg`` does not name exactly the ``prediction`` planner and one
            predictor, or asks for several egos.
    """
    if cfg.planners != ("prediction",) or len(cfg.predictors) != 1 or cfg.egos != 1:
        raise SuiteError(
            "explain replays one episode of the prediction planner with one predictor and one "
            f"ego; got planners={list(cfg.planners)}, predictors={list(cfg.predictors)}, "
            f"egos={cfg.egos}"
        )
    if episode < 0:
        raise SuiteError(f"episode={episode}: expected >= 0")
    roots = resolve_roots((scenario,), None)
    name = next(iter(roots))
    task = Task("prediction", cfg.predictors[0], name, roots[name], episode,
                episode_seed(cfg.seed, name, episode))  # fmt: skip
    decisions: list[dict] = []

    def observer(env, obs, planner, action) -> None:
        u = env.unwrapped
        t = 0.1 * len(decisions)
        decisions.append(decision_record(t, obs, planner, action, tuple(u.observed_ids)))

    try:  # a fresh env, closed after: the episode starts as the suite's does
        close_worker_env()
        row = _run_task(task, cfg, time.perf_counter(), observer)
    finally:
        close_worker_env()
    return {"row": row, "decisions": decisions}


def format_decision(d: dict) -> str:
    """One line of a decision record (the agents that made the wanted profile risky)."""
    sig = {0.0: "green", 0.5: "yellow", 1.0: "red"}.get(d["signal"], f"{d['signal']:g}")
    line = (
        f"t {d['t_s']:5.1f} s  v {d['speed_mps']:5.2f} m/s  entry {d['to_entry_m']:6.1f} m  "
        f"light {sig:>6} at {d['signal_dist_m']:5.1f} m  cap {d['cap_mps2']:+.2f}  "
        f"accel {d['accel_mps2']:+.2f}  risk({d['wanted_mps2']:+g}) {d['wanted_risk']:.2f}"
    )
    who = []
    for a in d["agents"]:
        moving = a["kind"] + ("" if a["stands"] else f", {a['speed_mps']:.1f} m/s")
        who.append(f"{a['id']} p={a['p']:.2f} at ({a['x_m']:+.1f}, {a['y_m']:+.1f}) {moving}")
    return line + ("  <- " + "; ".join(who) if who else "")
