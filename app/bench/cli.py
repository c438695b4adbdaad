"""``drogon-sim bench``: every benchmark, one Markdown table (and JSON).

Runs the benchmarks of :mod:`app.bench.registry` one after the other and writes one
table: what each row measures, the median value, the baseline measured in the
same run, the ratio, the goal and whether it is met. Timing runs must not share
the CPU with other heavy jobs.
"""

from __future__ import annotations

import json
import os
import platform
import time
from datetime import datetime, timezone
from pathlib import Path

import click

from app.bench.registry import BENCHMARKS, BenchReport, resolve_names
from app.bench.sizes import FULL, QUICK
from app.bench.table import BenchRow, format_markdown
from scenarios.atomic import atomic_write_text


def _split(values: tuple[str, ...]) -> list[str]:
    return [v.strip() for item in values for v in item.split(",") if v.strip()]


def _machine() -> dict:
    import torch

    return {
        "cpu": platform.processor() or platform.machine(),
        "cores": os.cpu_count(),
        "python": platform.python_version(),
        "torch": torch.__version__,
    }


def report_markdown(report: BenchReport, machine: dict, created: str, total_s: float) -> str:
    """The document ``--out`` gets: a header line, the table and how ratios read."""
    sizes = report.sizes
    head = (
        f"# drogon-sim benchmarks\n\n"
        f"`drogon-sim bench{' --quick' if sizes.name == 'quick' else ''}`, {created}, "
        f"{machine['cores']} cores ({machine['cpu']}), torch {machine['torch']}; "
        f"{sizes.name} sizes, {total_s:.0f} s in all.\n"
    )
    if list(report.wall_s) != list(BENCHMARKS):
        head += f"\nOnly: {', '.join(report.wall_s)}.\n"
    if sizes.name == "quick":
        head += "\nQuick sizes: a smoke test; the figures are not representative.\n"
    notes = (
        "\nValues are medians over repeats. Ratio: value / baseline, except for latency "
        "rows, where it is baseline / value (the speed-up). Rates per wall second depend "
        "on what else runs on the machine; the ratios to a baseline of the same run are "
        "steadier.\n"
    )
    walls = ", ".join(f"{k} {v:.0f} s" for k, v in report.wall_s.items())
    return head + "\n" + format_markdown(report.rows) + notes + f"\nWall time: {walls}.\n"


def merge_results(old: dict, new: dict) -> dict:
    """``new``'s benchmarks replace theirs in ``old``; the others are kept as they were.

    Rows stay in table order (the registry's), each benchmark's measurement time is in
    ``created_by_bench`` (an ``old`` without it counts its ``created`` for all its rows),
    and ``total_wall_s`` is the sum of the kept and new benchmarks' wall times.
    """
    ran = set(new["wall_s"])
    by_bench: dict[str, list[dict]] = {}
    for r in old["rows"]:
        if r["bench"] not in ran:
            by_bench.setdefault(r["bench"], []).append(r)
    for r in new["rows"]:
        by_bench.setdefault(r["bench"], []).append(r)
    order = {name: i for i, name in enumerate(BENCHMARKS)}
    rows = [
        r for b in sorted(by_bench, key=lambda b: order.get(b, len(order))) for r in by_bench[b]
    ]

    def keep(key: str) -> dict:
        return {**{k: v for k, v in old.get(key, {}).items() if k not in ran}, **new[key]}

    created = {k: old["created"] for k in old.get("wall_s", {})}
    created.update(old.get("created_by_bench", {}))
    created = {k: v for k, v in created.items() if k not in ran}
    wall = keep("wall_s")
    return {
        **new,
        "created_by_bench": {**created, **new["created_by_bench"]},
        "total_wall_s": float(sum(wall.values())),
        "wall_s": wall,
        "rows": rows,
        "details": keep("details"),
        "errors": keep("errors"),
    }


def _write_atomic(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, text)


@click.command("bench")
@click.option(
    "--out",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Write the Markdown table here (it is always printed).",
)
@click.option(
    "--json",
    "json_path",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Write rows and raw measurements as JSON here.",
)
@click.option("--quick", is_flag=True, help="Tiny sizes (smoke test, < 1 minute in all).")
@click.option(
    "--only",
    multiple=True,
    metavar="NAME[,NAME]",
    help=f"Run only these benchmarks (repeatable or comma-separated): {', '.join(BENCHMARKS)}.",
)
@click.option(
    "--update",
    is_flag=True,
    help="With --json FILE that exists: replace only the rows of the benchmarks run now "
    "and keep the others (each benchmark's measurement time is recorded).",
)
@click.option("--list", "list_only", is_flag=True, help="List the benchmarks and exit.")
def bench(
    out: Path | None,
    json_path: Path | None,
    quick: bool,
    only: tuple[str, ...],
    update: bool,
    list_only: bool,
) -> None:
    """Run every benchmark and write one table with baselines and goals.

    Example: drogon-sim bench --only inference,drogon --json bench/results/bench.json --update
    """
    if update and json_path is None:
        raise click.UsageError("--update needs --json FILE (the results to update)")
    if list_only:
        for name, fn in BENCHMARKS.items():
            click.echo(f"{name:<10} {(fn.__doc__ or '').strip()}")
        return
    try:
        names = resolve_names(_split(only))
    except KeyError as exc:
        raise click.UsageError(str(exc).strip("'\"")) from None
    from app.bench.registry import run_benchmarks

    sizes = QUICK if quick else FULL
    previous = None
    if update and json_path.exists():
        previous = json.loads(json_path.read_text())
        if previous.get("sizes") != sizes.name:
            raise click.UsageError(
                f"--update: {json_path} holds {previous.get('sizes')} sizes, this run "
                f"{sizes.name}; rows of different sizes are not mixed"
            )
    created = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    t0 = time.perf_counter()
    report = run_benchmarks(names, sizes)
    total = time.perf_counter() - t0
    machine = _machine()
    payload = {
        "created": created,
        "created_by_bench": dict.fromkeys(report.wall_s, created),
        "sizes": sizes.name,
        "machine": machine,
        "total_wall_s": total,
        "wall_s": report.wall_s,
        "rows": [r.to_dict() for r in report.rows],
        "details": report.details,
        "errors": report.errors,
    }
    if previous is not None:
        payload = merge_results(previous, payload)
        report = BenchReport(
            sizes,
            [BenchRow.from_dict(r) for r in payload["rows"]],
            payload["details"],
            payload["wall_s"],
            payload["errors"],
        )
        total = payload["total_wall_s"]
    text = report_markdown(report, machine, created, total)
    click.echo(text)
    if out is not None:
        _write_atomic(out, text)
    if json_path is not None:
        _write_atomic(json_path, json.dumps(payload, indent=1, default=str))
    if report.errors:
        raise click.ClickException(
            f"{len(report.errors)} benchmark(s) failed: "
            + "; ".join(f"{k}: {v}" for k, v in report.errors.items())
        )
