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
from app.bench.table import format_markdown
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
@click.option("--list", "list_only", is_flag=True, help="List the benchmarks and exit.")
def bench(
    out: Path | None, json_path: Path | None, quick: bool, only: tuple[str, ...], list_only: bool
) -> None:
    """Run every benchmark and write one table with baselines and goals."""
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
    created = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    t0 = time.perf_counter()
    report = run_benchmarks(names, sizes)
    total = time.perf_counter() - t0
    machine = _machine()
    text = report_markdown(report, machine, created, total)
    click.echo(text)
    if out is not None:
        _write_atomic(out, text)
    if json_path is not None:
        payload = {
            "created": created,
            "sizes": sizes.name,
            "machine": machine,
            "total_wall_s": total,
            "wall_s": report.wall_s,
            "rows": [r.to_dict() for r in report.rows],
            "details": report.details,
            "errors": report.errors,
        }
        _write_atomic(json_path, json.dumps(payload, indent=1, default=str))
    if report.errors:
        raise click.ClickException(
            f"{len(report.errors)} benchmark(s) failed: "
            + "; ".join(f"{k}: {v}" for k, v in report.errors.items())
        )
