"""Paired comparison of two arms of closed-loop suites: is B really better than A?

A suite runs every (planner, predictor) pair on the same seeded episodes, so two pairs
can be compared episode by episode: the traffic, the route and the time limit are the
same, only the driving differs. Pairing removes the variance between episodes (some
routes are hard for every planner), which a comparison of the two table rows keeps.

An **arm** is one (planner, predictor) pair's rows, taken from one or more suite
results (``closed-loop --json``); results of several suite seeds pool into one arm.
Episodes pair by ``(scenario, seed, episode)``, where ``seed`` is the episode's own
seed (:func:`envs.suite.episode_seed`, derived from the suite seed), so episodes of
different suite seeds never pair with each other. The two arms must have run with the
same env settings and number of egos (:data:`MUST_MATCH`); their planner settings,
predictor options, ``K`` and replanning rate may differ, which is what one compares.

For every metric, over the pairs in which both arms have a value (``time_to_goal_s``:
the episodes both arms completed):

* the means of A and of B and their difference ``B - A``;
* a 95 % confidence interval of the difference: percentile bootstrap over episode
  pairs, resampled within each scenario (a stratified bootstrap, so every resample has
  the suite's mix of scenarios), ``resamples`` draws from a seeded generator;
* a two-sided p-value. Metrics that are 0/1 per episode (collision, completion,
  comfort) get the **exact McNemar test**: under "A and B are alike", each of the
  ``n_ab`` discordant pairs (exactly one arm has the event) is the other way round
  with probability 1/2, so ``p = min(1, 2 P[Binomial(n_ab, 1/2) <= min(n_a, n_b)])``.
  Other metrics get a **paired sign-flip randomization test** of the mean difference
  (``resamples`` random sign flips of the per-pair differences, ``p = (1 + hits) /
  (1 + resamples)``).

Neither test corrects for looking at several metrics at once; read a p-value near
0.05 with that in mind.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

DEFAULT_METRICS = (
    "collision",
    "at_fault_collision",
    "route_completion",
    "comfort",
    "route_progress",
    "time_to_goal_s",
    "score",
    "driving_score",
)
"""Metrics compared unless others are asked for (see ``docs/closed_loop_metrics.md``)."""

LOWER_IS_BETTER = frozenset(
    {
        "collision",
        "at_fault_collision",
        "time_to_goal_s",
        "red_light",
        "stop_sign",
        "junction_blocking",
        "wrong_way",
        "wrong_way_m",
    }
)
"""Metrics where lower is better (all others: higher is better)."""

RATES = frozenset(
    {
        "collision",
        "at_fault_collision",
        "route_completion",
        "comfort",
        "drivable_area_compliance",
        "ttc_compliance",
        "speed_limit_compliance",
        "wrong_way",
    }
)
"""Metrics that are fractions of an episode or 0/1: shown in % and differences in points
(the others in their own units: s, m, counts per episode, scores)."""

MUST_MATCH = ("env", "egos")
"""Suite settings both arms must share for their episodes to be the same episodes."""

PAIR_KEY = ("scenario", "seed", "episode")
"""Row fields that identify an episode across suites."""

CONFIDENCE = 0.95


class CompareError(ValueError):
    """The arms cannot be compared; the message says why and what to pass instead."""


@dataclass(frozen=True)
class Arm:
    """One side of a comparison: a (planner, predictor) pair, from some result files.

    ``files`` empty: the result files given to the comparison as a whole."""

    planner: str
    predictor: str
    files: tuple[str, ...] = ()

    @property
    def label(self) -> str:
        where = f" @ {', '.join(Path(f).name for f in self.files)}" if self.files else ""
        return f"{self.planner}:{self.predictor}{where}"

    @classmethod
    def parse(cls, text: str) -> Arm:
        """``PLANNER:PREDICTOR`` or ``PLANNER:PREDICTOR@FILE[,FILE...]``."""
        spec, at, files = text.partition("@")
        planner, sep, predictor = spec.partition(":")
        if not sep or not planner.strip() or not predictor.strip():
            raise CompareError(
                f"arm {text!r}: expected PLANNER:PREDICTOR[@FILE,...], "
                "e.g. prediction:drogon or prediction:drogon@results.json"
            )
        names = tuple(f.strip() for f in files.split(",") if f.strip())
        if at and not names:
            raise CompareError(f"arm {text!r}: no file after '@'")
        return cls(planner.strip(), predictor.strip(), names)


def load_result(path: str | Path) -> dict:
    """One suite result (``closed-loop --json``), checked for what pairing needs."""
    path = Path(path)
    if not path.is_file():
        raise CompareError(f"{path}: no such file (pass a closed-loop --json result)")
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise CompareError(f"{path}: not JSON ({exc})") from exc
    if not isinstance(data, dict) or not isinstance(data.get("rows"), list) or "config" not in data:
        raise CompareError(
            f"{path}: not a closed-loop suite result (no 'rows' and 'config'); "
            "write one with drogon-sim closed-loop --json FILE"
        )
    missing = [
        k for k in PAIR_KEY + ("planner", "predictor") if data["rows"] and k not in data["rows"][0]
    ]
    if missing:
        raise CompareError(f"{path}: rows lack {missing}, which pairing needs")
    return data


def _arm_rows(
    arm: Arm, default_files: Sequence[str], cache: dict[str, dict]
) -> tuple[dict, dict, dict]:
    """``(key -> row, settings, key -> suite seed)`` of an arm (the seed of the file the
    row came from, None where its config has none); every file must agree on
    :data:`MUST_MATCH`."""
    files = arm.files or tuple(default_files)
    if not files:
        raise CompareError(f"arm {arm.label}: no result files (pass FILE... or ARM@FILE)")
    rows: dict[tuple, dict] = {}
    seed_of: dict[tuple, int | None] = {}
    settings: dict | None = None
    found: set[tuple[str, str]] = set()
    for f in files:
        if f not in cache:
            cache[f] = load_result(f)
        data = cache[f]
        found |= {(r["planner"], r["predictor"]) for r in data["rows"]}
        mine = [
            r
            for r in data["rows"]
            if (r["planner"], r["predictor"]) == (arm.planner, arm.predictor)
        ]
        if not mine:
            continue
        s = {k: data["config"].get(k) for k in MUST_MATCH}
        if settings is None:
            settings = s
        elif s != settings:
            raise CompareError(
                f"arm {arm.label}: {f} ran with other settings ({s} against {settings})"
            )
        for r in mine:
            key = tuple(r[k] for k in PAIR_KEY)
            if key in rows:
                raise CompareError(
                    f"arm {arm.label}: episode {dict(zip(PAIR_KEY, key, strict=True))} appears "
                    f"twice (in {f} and an earlier file); pass each suite result once"
                )
            rows[key] = r
            seed_of[key] = data["config"].get("seed")
    if not rows:
        known = ", ".join(f"{p}:{q}" for p, q in sorted(found)) or "none"
        raise CompareError(f"arm {arm.label}: no rows in {list(files)}; the pairs there: {known}")
    return rows, settings or {}, seed_of


def _binary(values: np.ndarray) -> bool:
    return bool(np.all((values == 0.0) | (values == 1.0)))


def mcnemar_exact_p(n_a: int, n_b: int) -> float:
    """Two-sided exact McNemar p-value from the discordant counts (``n_a`` pairs where
    only A has the event, ``n_b`` where only B has it)."""
    if n_a < 0 or n_b < 0:
        raise ValueError(f"discordant counts must be >= 0, got {n_a}, {n_b}")
    n = n_a + n_b
    if n == 0:
        return 1.0
    k = min(n_a, n_b)
    tail = sum(math.comb(n, i) for i in range(k + 1)) / 2.0**n
    return min(1.0, 2.0 * tail)


def stratified_bootstrap_ci(
    diff: np.ndarray,
    strata: np.ndarray,
    resamples: int,
    rng: np.random.Generator,
    confidence: float = CONFIDENCE,
) -> tuple[float, float]:
    """Percentile interval of the mean of ``diff``, resampling within each stratum."""
    means = np.zeros(resamples)
    n = len(diff)
    for s in np.unique(strata):
        d = diff[strata == s]
        idx = rng.integers(0, len(d), size=(resamples, len(d)))
        means += d[idx].sum(axis=1)
    means /= n
    lo, hi = np.quantile(means, [(1 - confidence) / 2, (1 + confidence) / 2])
    return float(lo), float(hi)


def sign_flip_p(diff: np.ndarray, resamples: int, rng: np.random.Generator) -> float:
    """Two-sided randomization p-value of a paired mean difference (random sign flips)."""
    observed = abs(float(diff.mean()))
    if observed == 0.0:
        return 1.0
    signs = rng.choice(np.array([-1.0, 1.0]), size=(resamples, len(diff)))
    flipped = np.abs((signs * diff).mean(axis=1))
    hits = int(np.sum(flipped >= observed - 1e-12))
    return (1 + hits) / (1 + resamples)


def compare_metric(
    a: np.ndarray,
    b: np.ndarray,
    strata: np.ndarray,
    resamples: int,
    seed: int,
) -> dict:
    """The paired statistics of one metric (values of A and of B, pair by pair)."""
    n = len(a)
    out: dict = {"pairs": n}
    if n == 0:
        return {**out, "a": None, "b": None, "diff": None, "ci": None, "p": None, "test": None}
    diff = b - a
    rng = np.random.default_rng(seed)
    out.update(a=float(a.mean()), b=float(b.mean()), diff=float(diff.mean()))
    out["ci"] = list(stratified_bootstrap_ci(diff, strata, resamples, rng))
    if _binary(a) and _binary(b):
        n_a = int(np.sum((a == 1) & (b == 0)))
        n_b = int(np.sum((a == 0) & (b == 1)))
        out.update(test="mcnemar", only_a=n_a, only_b=n_b, p=mcnemar_exact_p(n_a, n_b))
    else:
        out.update(test="sign-flip", p=sign_flip_p(diff, resamples, rng))
    return out


def compare(
    a: Arm,
    b: Arm,
    files: Sequence[str] = (),
    metrics: Sequence[str] | None = None,
    resamples: int = 10_000,
    seed: int = 0,
    by_scenario: bool = False,
    by_seed: bool = False,
) -> dict:
    """Compare arm ``b`` against arm ``a`` on their common episodes (module docstring).

    ``metrics``: row fields to compare (default: those of :data:`DEFAULT_METRICS` that
    the rows have).

    Returns:
        ``{"a", "b", "pairs", "only_in_a", "only_in_b", "scenarios", "suite_seeds",
        "settings", "resamples", "seed", "metrics": {name: stats}}`` and, with
        ``by_scenario``, ``"by_scenario": {scenario: {name: stats}}``; with ``by_seed``,
        ``"by_seed": {suite seed (a string): {name: stats}}``. ``stats``:
        ``pairs``, ``a``, ``b``, ``diff`` (B - A), ``ci`` ([low, high]), ``p``, ``test``
        and, for 0/1 metrics, ``only_a`` / ``only_b`` (discordant pairs).

    Raises:
        CompareError: an arm has no rows, the arms' settings differ, or they share no
            episode (each named).
    """
    if resamples < 100:
        raise CompareError(f"resamples={resamples}: use at least 100 (10,000 is the default)")
    if metrics is not None and not metrics:
        raise CompareError("no metric to compare")
    cache: dict[str, dict] = {}
    rows_a, set_a, seed_of = _arm_rows(a, files, cache)
    rows_b, set_b, _ = _arm_rows(b, files, cache)
    bad = [k for k in MUST_MATCH if set_a.get(k) != set_b.get(k)]
    if bad:
        raise CompareError(
            f"{a.label} and {b.label} ran on different episodes: "
            + "; ".join(f"{k}: {set_a.get(k)!r} against {set_b.get(k)!r}" for k in bad)
        )
    keys = sorted(set(rows_a) & set(rows_b))
    if not keys:
        raise CompareError(
            f"{a.label} and {b.label} share no episode: run both with the same --seed, "
            "--scenarios and --episodes (their rows pair by scenario, episode seed and number)"
        )
    known = sorted(
        {m for r in rows_a.values() for m in r} & {m for r in rows_b.values() for m in r}
    )
    if metrics is None:  # the defaults the rows have (older results lack some)
        metrics = [m for m in DEFAULT_METRICS if m in known]
    unknown = [m for m in metrics if m not in known]
    if unknown:
        raise CompareError(f"unknown metric(s) {unknown}; the rows have: {known}")

    def _stats(sel: list[tuple]) -> dict:
        out = {}
        for i, m in enumerate(metrics):
            both = [
                (float(rows_a[k][m]), float(rows_b[k][m]), k[0])
                for k in sel
                if isinstance(rows_a[k].get(m), int | float)
                and isinstance(rows_b[k].get(m), int | float)
            ]
            va = np.array([x for x, _, _ in both], np.float64)
            vb = np.array([y for _, y, _ in both], np.float64)
            strata = np.array([s for _, _, s in both], dtype=object)
            out[m] = compare_metric(va, vb, strata, resamples, seed + i)
        return out

    result = {
        "a": a.label,
        "b": b.label,
        "pairs": len(keys),
        "only_in_a": len(set(rows_a) - set(rows_b)),
        "only_in_b": len(set(rows_b) - set(rows_a)),
        "scenarios": sorted({k[0] for k in keys}),
        "suite_seeds": sorted(
            {int(c["config"]["seed"]) for c in cache.values() if "seed" in c["config"]}
        ),
        "settings": set_a,
        "resamples": resamples,
        "seed": seed,
        "confidence": CONFIDENCE,
        "metrics": _stats(keys),
    }
    if by_scenario:
        result["by_scenario"] = {
            s: _stats([k for k in keys if k[0] == s]) for s in result["scenarios"]
        }
    if by_seed:  # pairs share their episode seed, so their suite seed: A's file's
        seeds = sorted({seed_of[k] for k in keys if seed_of[k] is not None})
        result["by_seed"] = {str(s): _stats([k for k in keys if seed_of[k] == s]) for s in seeds}
    return result


def _fmt(metric: str, v: float | None, signed: bool = False) -> str:
    if v is None:
        return "-"
    if metric in RATES:
        return f"{100 * v:+.1f} pp" if signed else f"{100 * v:.1f}%"
    unit = " s" if metric.endswith("_s") else " m" if metric.endswith("_m") else ""
    return f"{v:+.2f}{unit}" if signed else f"{v:.2f}{unit}"


def _fmt_p(p: float | None) -> str:
    if p is None:
        return "-"
    return "< 0.001" if p < 0.001 else f"{p:.3f}"


def verdict(metric: str, stats: dict, alpha: float = 0.05) -> str:
    """``B better`` / ``B worse`` where the test rejects "alike" at ``alpha``, else ``alike``."""
    if stats.get("p") is None or stats["p"] >= alpha or not stats["diff"]:
        return "alike"
    up = stats["diff"] > 0
    return "B worse" if up == (metric in LOWER_IS_BETTER) else "B better"


def markdown(result: dict, metrics: dict | None = None) -> str:
    """The comparison as a Markdown table (one row per metric)."""
    metrics = metrics if metrics is not None else result["metrics"]
    lines = [
        "| metric | pairs | A | B | B - A | 95% CI | p | test | reading |",
        "|---|---:|---:|---:|---:|---|---:|---|---|",
    ]
    for m, s in metrics.items():
        ci = (
            "-"
            if s["ci"] is None
            else f"[{_fmt(m, s['ci'][0], True)}, {_fmt(m, s['ci'][1], True)}]"
        )
        test = s["test"] or "-"
        if test == "mcnemar":
            test = f"McNemar ({s['only_a']} A only, {s['only_b']} B only)"
        p = _fmt_p(s["p"])
        lines.append(
            f"| {m} | {s['pairs']} | {_fmt(m, s['a'])} | {_fmt(m, s['b'])} | "
            f"{_fmt(m, s['diff'], True)} | {ci} | {p} | {test} | {verdict(m, s)} |"
        )
    return "\n".join(lines)


def plot_compare(result: dict, path: str | Path) -> Path:
    """One panel per metric: B - A with its confidence interval, and the zero line."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    metrics = [(m, s) for m, s in result["metrics"].items() if s["diff"] is not None]
    if not metrics:
        raise CompareError("nothing to plot: no metric has a value in both arms")
    cols = min(4, len(metrics))
    rows = math.ceil(len(metrics) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 2.2 * rows), squeeze=False)
    for ax in axes.flat[len(metrics) :]:
        ax.axis("off")
    for ax, (m, s) in zip(axes.flat, metrics, strict=False):
        scale = 100.0 if m in RATES else 1.0
        lo, hi = (c * scale for c in s["ci"])
        d = s["diff"] * scale
        good = (d > 0) != (m in LOWER_IS_BETTER)
        colour = "0.5" if verdict(m, s) == "alike" else ("tab:green" if good else "tab:red")
        ax.errorbar([d], [0], xerr=[[d - lo], [hi - d]], fmt="o", color=colour, capsize=4)
        ax.axvline(0.0, color="k", lw=0.8)
        span = max(abs(lo), abs(hi), 1e-9) * 1.3
        ax.set_xlim(-span, span)
        ax.set_yticks([])
        unit = "pp" if m in RATES else "s" if m.endswith("_s") else "m" if m.endswith("_m") else ""
        p_text = _fmt_p(s["p"])
        p_text = p_text if p_text.startswith("<") else f"= {p_text}"
        ax.set_title(f"{m}\np {p_text}, n = {s['pairs']}", fontsize=8)
        ax.set_xlabel(f"B - A ({unit})" if unit else "B - A", fontsize=8)
        ax.tick_params(labelsize=7)
    fig.suptitle(f"A = {result['a']}   B = {result['b']}", fontsize=9)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
