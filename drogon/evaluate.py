"""Evaluation: the paper's single-modal and multi-modal (best-of-K) tables.

Each *method* is a named way to predict (Const-Vel; a checkpoint in
single-modal, Best-K and Prob-K sampling). :func:`evaluate` runs every method
on the same samples and returns a dict keyed by method name::

    {"DROGON": {"tables": ["single"], "k": 1,
                "ade_m": {"1.0": ..., "2.0": ..., "3.0": ..., "4.0": ...},
                "fde_m": {...}, "num_agents": {...},
                "intention_accuracy": 0.8, "intention_map": 0.7},
     "DROGON-Prob-20": {"tables": ["multi"], "k": 20, ...},
     "Const-Vel": {"tables": ["single", "multi"], "k": 1, ...}}

Const-Vel is deterministic, so its best-of-K equals its single-modal figure
and it is listed in both tables from one entry.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from drogon.config import VARIANT_TITLES, ModelConfig
from drogon.metrics import HORIZONS_S, TrajectoryAccumulator, horizon_key
from drogon.predictor import ConstVelPredictor, DrogonPredictor, Prediction
from drogon.sampling import sampling_label
from sim.sample import SceneSample

log = logging.getLogger(__name__)

LabelFn = Callable[[SceneSample], np.ndarray]


@dataclass
class Method:
    """One row of a result table.

    Attributes:
        name: row name (the JSON key).
        tables: ``["single"]``, ``["multi"]`` or both.
        k: samples per agent.
        run: scenes -> predictions.
        labels: scene -> ``(N,)`` goal labels for the intention metrics (None: n/a).
    """

    name: str
    tables: list[str]
    k: int
    run: Callable[[Sequence[SceneSample]], list[Prediction]]
    labels: LabelFn | None = None


def zone_labels(num_goals: int) -> LabelFn:
    def fn(s: SceneSample) -> np.ndarray:
        z = np.asarray(s.zone, np.int64)
        return np.where((z >= 0) & (z < num_goals), z, -1)

    return fn


def grid_labels(cfg: ModelConfig) -> LabelFn:
    from drogon.model import goal_cell_labels

    def fn(s: SceneSample) -> np.ndarray:
        fut = torch.as_tensor(np.asarray(s.future_xy_m, np.float32))
        fv = torch.as_tensor(np.asarray(s.future_valid, bool))
        last = torch.as_tensor(np.asarray(s.past_xy_m, np.float32)[:, -1])
        return goal_cell_labels(fut, fv, last, cfg).numpy()

    return fn


def const_vel_method(delta: int = 40, dt_s: float = 0.1) -> Method:
    pred = ConstVelPredictor(delta=delta, dt_s=dt_s)
    return Method("Const-Vel", ["single", "multi"], 1, lambda ss: [pred.predict(s, 1) for s in ss])


def checkpoint_methods(
    path: str | Path,
    k: int = 20,
    device: str = "cpu",
    seed: int = 0,
    name: str | None = None,
    with_mean: bool = True,
    goal_temperature: float = 1.0,
    latent_scale: float = 1.0,
) -> list[Method]:
    """Single-modal, Best-K and Prob-K rows for one checkpoint (one row if deterministic),
    and with ``with_mean`` a Mean-K single-modal row: the weighted mean of the Prob-K
    samples (:func:`mixture_mean`). ``goal_temperature``: Prob-K's allotment
    (:func:`drogon.sampling.allot_goals`), ``latent_scale``: the spread of z for Best-K
    and Prob-K (:meth:`drogon.model.Drogon.predict`); a row is named with those that are
    not 1 (:func:`drogon.sampling.sampling_label`)."""
    pred = DrogonPredictor.from_checkpoint(
        path, mode="single", device=device, seed=seed, goal_temperature=goal_temperature,
        latent_scale=latent_scale,
    )  # fmt: skip
    cfg = pred.cfg
    title = name or VARIANT_TITLES.get(cfg.variant, cfg.variant)
    labels = None
    if cfg.use_intention:
        labels = grid_labels(cfg) if cfg.goal_grid else zone_labels(cfg.num_goals)
    rows = [Method(title, ["single"], 1, lambda ss: pred.predict_many(ss, 1, "single"), labels)]
    if cfg.generative:
        last: dict[int, list[Prediction]] = {}

        def prob(ss: Sequence[SceneSample]) -> list[Prediction]:
            last.clear()
            last[id(ss)] = pred.predict_many(ss, k, "prob")
            return last[id(ss)]

        def mean(ss: Sequence[SceneSample]) -> list[Prediction]:
            # the Prob-K samples of the same batch (evaluate runs the rows in order)
            preds = last.get(id(ss)) or pred.predict_many(ss, k, "prob")
            return [mixture_mean(p) for p in preds]

        rows.append(
            Method(
                f"{title}-Best-{k}{sampling_label(1.0, latent_scale)}",
                ["multi"],
                k,
                lambda ss: pred.predict_many(ss, k, "best"),
                labels,
            )
        )
        label = sampling_label(goal_temperature, latent_scale)
        rows.append(Method(f"{title}-Prob-{k}{label}", ["multi"], k, prob, labels))
        if with_mean:
            rows.append(Method(f"{title}-Mean-{k}", ["single"], 1, mean, labels))
    return rows


def mixture_mean(p: Prediction) -> Prediction:
    """One trajectory per agent: the weighted mean of its K samples.

    The single prediction that minimises the expected squared error under the
    predicted mixture (the mode, DROGON's single-modal output, does not hedge
    between intentions).
    """
    w = p.weights / np.clip(p.weights.sum(-1, keepdims=True), 1e-12, None)  # (N, K)
    traj = (p.trajectories_m * w[..., None, None]).sum(1, keepdims=True)  # (N, 1, T, 2)
    return Prediction(traj.astype(np.float32), np.ones_like(w[:, :1]), p.intention, p.valid, p.dt_s)


AGENT_FILTERS = ("in-grid", "all")
"""``in-grid``: agents whose valid ground-truth future stays inside the BEV extent
(a heatmap model cannot place a point outside its grid); ``all``: every agent
observed at t0."""


def in_grid(sample: SceneSample, half_extent_m: float) -> np.ndarray:
    """``(N,)`` True where every valid future position lies inside the grid."""
    fut = np.abs(np.asarray(sample.future_xy_m))
    inside = (fut < half_extent_m).all(-1) | ~np.asarray(sample.future_valid, bool)
    return inside.all(-1)


def evaluate(
    methods: Sequence[Method],
    samples: Sequence[SceneSample],
    batch_size: int = 8,
    dt_s: float = 0.1,
    progress: bool = True,
    agents: str = "in-grid",
    half_extent_m: float = 40.0,
) -> dict:
    """Run every method on every sample; results keyed by method name.

    Args:
        agents: which agents count (:data:`AGENT_FILTERS`); the same for every method.
        half_extent_m: half the BEV side, for ``in-grid``.
    """
    if agents not in AGENT_FILTERS:
        raise ValueError(f"unknown agent filter {agents!r}; known: {list(AGENT_FILTERS)}")
    if not methods:
        raise ValueError("evaluate needs at least one method")
    names = [m.name for m in methods]
    if len(set(names)) != len(names):
        raise ValueError(f"method names must be unique, got {names}")
    acc = {m.name: TrajectoryAccumulator(dt_s, HORIZONS_S) for m in methods}
    by: dict[str, dict[str, dict[str, TrajectoryAccumulator]]] = {
        m.name: {kind: {} for kind in BREAKDOWNS} for m in methods
    }
    order = range(0, len(samples), batch_size)
    for start in tqdm(order, disable=not progress, desc="evaluate", unit="batch"):
        scenes = [samples[i] for i in range(start, min(start + batch_size, len(samples)))]
        groups = [breakdown_labels(s, dt_s) for s in scenes]
        for m in methods:
            preds = m.run(scenes)
            for s, p, grp in zip(scenes, preds, groups, strict=True):
                ok = p.valid & np.asarray(s.past_valid, bool)[:, -1]
                if agents == "in-grid":
                    ok &= in_grid(s, half_extent_m)
                if not ok.any():
                    continue
                intention = labels = None
                if m.labels is not None:
                    intention, labels = p.intention[ok], m.labels(s)[ok]
                traj, fut = p.trajectories_m[ok], np.asarray(s.future_xy_m)[ok]
                fv = np.asarray(s.future_valid, bool)[ok]
                acc[m.name].add(traj, fut, fv, intention, labels)
                for kind, names in grp.items():
                    names = names[ok]
                    for value in np.unique(names):
                        sel = names == value
                        sub = by[m.name][kind].setdefault(
                            str(value), TrajectoryAccumulator(dt_s, HORIZONS_S)
                        )
                        sub.add(
                            traj[sel],
                            fut[sel],
                            fv[sel],
                            None if intention is None else intention[sel],
                            None if labels is None else labels[sel],
                        )
    results = {}
    for m in methods:
        results[m.name] = {
            "tables": list(m.tables),
            "k": m.k,
            "agents": agents,
            **acc[m.name].result(),
            "by": {
                kind: {v: a.result() for v, a in sorted(groups.items(), key=_group_order)}
                for kind, groups in by[m.name].items()
            },
        }
    return results


BREAKDOWNS = ("maneuver", "class", "zone")
"""Ways every table is broken down: ground-truth maneuver (:mod:`drogon.maneuvers`),
agent class (:class:`sim.conventions.AgentClass`) and intention zone label."""


def breakdown_labels(sample: SceneSample, dt_s: float = 0.1) -> dict[str, np.ndarray]:
    """``{kind: (N,) names}`` for every :data:`BREAKDOWNS` kind of one sample's agents."""
    from drogon.maneuvers import classify
    from sim.conventions import AgentClass

    n = len(np.asarray(sample.zone))
    maneuver = classify(
        sample.past_xy_m, sample.past_valid, sample.future_xy_m, sample.future_valid, dt_s
    )
    cls = np.asarray(sample.agent_class, np.int64)
    names = {int(c): c.name.lower() for c in AgentClass}
    agent_class = np.array([names.get(int(c), "unknown") for c in cls], dtype=object)
    zone = np.asarray(sample.zone, np.int64)
    zone_name = np.array([f"zone {z}" if z >= 0 else "unknown" for z in zone], dtype=object)
    assert len(maneuver) == len(agent_class) == len(zone_name) == n
    return {"maneuver": maneuver, "class": agent_class, "zone": zone_name}


def _group_order(item: tuple[str, object]) -> tuple[int, str]:
    from drogon.maneuvers import MANEUVERS

    name = item[0]
    return (MANEUVERS.index(name) if name in MANEUVERS else len(MANEUVERS), name)


def _cell(entry: dict, h: float) -> str:
    key = horizon_key(h)
    a, f = entry["ade_m"].get(key), entry["fde_m"].get(key)
    if a is None or f is None:
        return "-"
    return f"{a:.2f} / {f:.2f}"


def _pct(x: float | None) -> str:
    return "-" if x is None else f"{100 * x:.1f}"


def markdown_tables(results: dict, k: int = 20) -> str:
    """The two tables (ADE / FDE in metres) as Markdown."""
    lines = []
    for table, title in (("single", "Single-modal"), ("multi", f"Multi-modal (best of {k})")):
        rows = [(n, e) for n, e in results.items() if table in e["tables"]]
        if not rows:
            continue
        head = " | ".join(f"{h:.1f} s" for h in HORIZONS_S)
        lines.append(f"| {title} | {head} | Intention acc. (%) | mAP (%) |")
        lines.append("|---" * (len(HORIZONS_S) + 3) + "|")
        for name, e in rows:
            cells = " | ".join(_cell(e, h) for h in HORIZONS_S)
            lines.append(
                f"| {name} | {cells} | {_pct(e.get('intention_accuracy'))} | "
                f"{_pct(e.get('intention_map'))} |"
            )
        n = rows[0][1]["num_agents"].get(horizon_key(HORIZONS_S[-1]), 0)
        lines.append("")
        which = rows[0][1].get("agents", "in-grid")
        lines.append(f"ADE / FDE in metres; {n} agents ({which}) at {HORIZONS_S[-1]:.1f} s.")
        lines.append("")
    for kind in BREAKDOWNS:
        lines += breakdown_table(results, kind)
    return "\n".join(lines)


def breakdown_table(results: dict, kind: str, horizon_s: float | None = None) -> list[str]:
    """Markdown lines: ADE / FDE at one horizon (default the last) per ``kind`` group."""
    h = HORIZONS_S[-1] if horizon_s is None else horizon_s
    key = horizon_key(h)
    groups: list[str] = []
    for e in results.values():
        for g, r in e.get("by", {}).get(kind, {}).items():
            if g not in groups and r["num_agents"].get(key):
                groups.append(g)
    if not groups:
        return []
    first = next(iter(results.values()))["by"][kind]
    head = " | ".join(f"{g} ({first.get(g, {}).get('num_agents', {}).get(key, 0)})" for g in groups)
    lines = [f"| By {kind}, {h:.1f} s | {head} |", "|---" * (len(groups) + 1) + "|"]
    for name, e in results.items():
        cells = []
        for g in groups:
            r = e.get("by", {}).get(kind, {}).get(g)
            cells.append(_cell(r, h) if r else "-")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    lines += ["", f"ADE / FDE in metres at {h:.1f} s; agents per group in brackets.", ""]
    return lines
