"""Pictures of closed-loop results: one PNG per suite table.

:func:`plot_suite` draws, for every (planner, predictor) pair of a suite table
(:func:`envs.suite.summarize`), the collision rate with its 95 % Wilson interval,
route completion and the combined score side by side, so the safety/progress
trade of each predictor can be read at a glance.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

Z95 = 1.959964
"""Two-sided 95 % normal quantile for the Wilson interval."""


def wilson_interval(successes: float, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a binomial rate.

    Args:
        successes: number of events (may be fractional when derived from a rate).
        n: trials (> 0).
        z: normal quantile.

    Returns:
        ``(low, high)`` in [0, 1].

    Raises:
        ValueError: ``n < 1`` or ``successes`` outside ``[0, n]``.
    """
    if n < 1:
        raise ValueError(f"wilson_interval needs n >= 1 trials, got {n}")
    if not 0 <= successes <= n:
        raise ValueError(f"successes={successes} outside [0, {n}]")
    p = successes / n
    den = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return max(0.0, centre - half), min(1.0, centre + half)


def _label(row: dict) -> str:
    pred = row["predictor"]
    return f"{row['planner']}\n{pred}" if pred != "none" else f"{row['planner']}\n(blind)"


def plot_suite(table: list[dict], path: str | Path, title: str = "") -> Path:
    """Draw a suite table as three bar panels and write ``path`` (PNG).

    Args:
        table: rows with ``planner``, ``predictor``, ``episodes``, ``collision``,
            ``route_completion`` and ``score`` (rates in [0, 1]).
        path: output PNG.
        title: figure title.

    Returns:
        ``path``.

    Raises:
        ValueError: an empty table or a row missing one of those keys.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not table:
        raise ValueError("plot_suite needs at least one row")
    need = ("planner", "predictor", "episodes", "collision", "route_completion", "score")
    for r in table:
        missing = [k for k in need if k not in r]
        if missing:
            raise ValueError(f"suite row {r.get('planner')}/{r.get('predictor')} lacks {missing}")
    labels = [_label(r) for r in table]
    x = np.arange(len(table))
    fig, axes = plt.subplots(1, 3, figsize=(4.0 * 3, 3.6), dpi=110)
    col = np.array([100 * float(r["collision"]) for r in table])
    n = [int(r["episodes"]) for r in table]
    ci = np.array([wilson_interval(c / 100 * k, k) for c, k in zip(col, n, strict=True)]) * 100
    err = np.stack([col - ci[:, 0], ci[:, 1] - col])
    colors = plt.get_cmap("tab10")(np.arange(len(table)) % 10)
    axes[0].bar(x, col, yerr=err, capsize=4, color=colors)
    axes[0].set_ylabel("collision rate (%), 95 % CI")
    axes[1].bar(x, [100 * float(r["route_completion"]) for r in table], color=colors)
    axes[1].set_ylabel("route completed (%)")
    axes[1].set_ylim(0, 100)
    axes[2].bar(x, [float(r["score"]) for r in table], color=colors)
    axes[2].set_ylabel("score")
    axes[2].set_ylim(0, 1)
    for ax in axes:
        ax.set_xticks(x, labels, fontsize=7)
        ax.grid(axis="y", alpha=0.3)
    fig.suptitle(title or f"closed loop, {sum(n)} episodes", fontsize=10)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path
