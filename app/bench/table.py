"""Benchmark rows, their goals, and the one Markdown table they make.

A :class:`BenchRow` is one measured figure: what it measures, the median value, the
baseline measured in the same run, their ratio, and the goal it is held to
(:class:`Goal`, checked against the row's numbers). :func:`format_markdown` turns
a list of rows into the table ``drogon-sim bench`` writes.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

OPS = (">=", "<=")
"""Comparison operators a :class:`Goal` may use."""

COLUMNS = (
    "benchmark",
    "what it measures",
    "value (median)",
    "baseline (same run)",
    "ratio",
    "goal",
    "met",
)
"""Header of the Markdown table, in order."""


@dataclass(frozen=True)
class Goal:
    """One threshold a row's figure must reach.

    Attributes:
        on: which figure: ``"value"``, ``"ratio"`` or a key of :attr:`BenchRow.extra`.
        op: ``">="`` or ``"<="``.
        threshold: the bound, in the figure's unit (ratios are plain numbers).
    """

    on: str
    op: str
    threshold: float

    def __post_init__(self) -> None:
        if self.op not in OPS:
            raise ValueError(f"Goal.op must be one of {list(OPS)}, got {self.op!r}")

    def check(self, row: BenchRow) -> bool | None:
        """Whether ``row`` meets this goal; None when the figure was not measured."""
        x = row.figure(self.on)
        if x is None or not math.isfinite(x):
            return None
        return x >= self.threshold if self.op == ">=" else x <= self.threshold


@dataclass(frozen=True)
class BenchRow:
    """One line of the benchmark table.

    Attributes:
        bench: name of the benchmark that measured it (``drogon-sim bench --only`` name).
        measures: what is measured, in words (set-up, sizes, threads).
        value: the median over repeats, in ``unit``; None when it was not measured.
        unit: unit of ``value`` and ``baseline_value`` (``"frames/s"``, ``"ms"``, ...).
        baseline: what the baseline is, in words (empty when the row has none).
        baseline_value: the baseline's median, measured in the same run, in ``unit``.
        ratio: the row's ratio to its baseline (see ``ratio_note``); None without one.
        ratio_note: how ``ratio`` is formed, e.g. ``"value / baseline"``.
        goal: the goal in words.
        goals: the thresholds ``goal`` stands for; all must hold for the row to be met.
        runs: ``value`` of every repeat (the median is taken over these).
        extra: other named figures (goals may refer to them by key).
        note: why the row has no value (skipped, failed), or a remark.
    """

    bench: str
    measures: str
    value: float | None
    unit: str
    baseline: str = ""
    baseline_value: float | None = None
    ratio: float | None = None
    ratio_note: str = "value / baseline"
    goal: str = ""
    goals: tuple[Goal, ...] = ()
    runs: tuple[float, ...] = ()
    extra: dict[str, float] = field(default_factory=dict)
    note: str = ""

    def figure(self, name: str) -> float | None:
        """The figure a :class:`Goal` names: ``value``, ``ratio`` or an ``extra`` key."""
        if name == "value":
            return self.value
        if name == "ratio":
            return self.ratio
        if name in self.extra:
            return self.extra[name]
        raise KeyError(
            f"goal refers to unknown figure {name!r} of row {self.measures!r}; "
            f"known: ['value', 'ratio'] + {sorted(self.extra)}"
        )

    @property
    def met(self) -> bool | None:
        """True when every goal holds, False when one fails, None without goals or value."""
        if not self.goals:
            return None
        checks = [g.check(self) for g in self.goals]
        if any(c is False for c in checks):
            return False
        return None if any(c is None for c in checks) else True

    @classmethod
    def from_dict(cls, d: dict) -> BenchRow:
        """The row :meth:`to_dict` wrote (``met`` is recomputed from the goals)."""
        names = {f.name for f in dataclasses.fields(cls)}
        kw = {k: v for k, v in d.items() if k in names}
        kw["goals"] = tuple(Goal(**g) for g in d.get("goals", ()))
        kw["runs"] = tuple(d.get("runs", ()))
        return cls(**kw)

    def to_dict(self) -> dict:
        """JSON-able form, with ``met`` added."""
        d = dataclasses.asdict(self)
        d["runs"] = list(self.runs)
        d["met"] = self.met
        return d


def format_number(x: float) -> str:
    """A figure with as many digits as it deserves: 12,345 / 123 / 12.3 / 1.23 / 0.123."""
    if not math.isfinite(x):
        return str(x)
    a = abs(x)
    if a >= 1000:
        return f"{x:,.0f}"
    if a >= 100:
        return f"{x:.0f}"
    if a >= 10:
        return f"{x:.1f}"
    if a >= 1:
        return f"{x:.2f}"
    return f"{x:.3f}"


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def row_cells(row: BenchRow) -> list[str]:
    """The row's cells, in :data:`COLUMNS` order."""
    unit = f" {row.unit}" if row.unit else ""
    value = "-" if row.value is None else format_number(row.value) + unit
    if row.note and row.value is None:
        value = f"- ({row.note})"
    if row.baseline_value is not None:
        baseline = f"{format_number(row.baseline_value)}{unit} ({row.baseline})"
    else:
        baseline = row.baseline or "-"
    ratio = "-" if row.ratio is None else f"{row.ratio:.2f}x"
    met = {True: "met", False: "missed", None: "-"}[row.met]
    return [
        _cell(x) for x in (row.bench, row.measures, value, baseline, ratio, row.goal or "-", met)
    ]


def format_markdown(rows: list[BenchRow]) -> str:
    """The rows as one Markdown table (header, separator, one line per row)."""
    lines = [
        "| " + " | ".join(COLUMNS) + " |",
        "|---|---|---:|---|---:|---|---|",
    ]
    lines += ["| " + " | ".join(row_cells(r)) + " |" for r in rows]
    return "\n".join(lines) + "\n"
