"""The ``drogon-sim`` command line: one group, one subcommand per job.

Subcommands live beside the code they drive (``scenarios/cli.py``,
``sim/cli.py``, ``drogon/cli.py``, ``envs/commands.py``; the demo and the
benchmarks in this package) and are imported lazily, so ``drogon-sim scenario
list`` does not pay for importing torch. ``python -m app.cli`` is the same
command (``torchrun ... -m app.cli train`` for DDP).
"""

from __future__ import annotations

import importlib
import logging

import click

# name -> "module:attribute" of a click command or group.
COMMANDS: dict[str, str] = {
    "scenario": "scenarios.cli:scenario",
    "generate": "sim.cli:generate",
    "stats": "sim.cli:stats",
    "render": "sim.cli:render",
    "closed-loop": "envs.commands:closed_loop",
    "explain": "envs.commands:explain",
    "compare": "envs.commands:compare",
    "simulate": "sim.cli:simulate",
    "export": "drogon.data.export_cli:export",
    "demo": "app.demo:demo",
    "train": "drogon.cli:train_cmd",
    "evaluate": "drogon.cli:evaluate_cmd",
    "latent": "drogon.cli:latent_cmd",
    "curve": "drogon.cli:curve_cmd",
    "finetune": "drogon.finetune:finetune_cmd",
    "bench": "app.bench.cli:bench",
}


class LazyGroup(click.Group):
    """A click group whose subcommands are imported on first use."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted(COMMANDS)

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        target = COMMANDS.get(cmd_name)
        if target is None:
            return None
        module, attr = target.split(":")
        return getattr(importlib.import_module(module), attr)


@click.group(cls=LazyGroup)
@click.option("-v", "--verbose", count=True, help="More log output (-v info, -vv debug).")
def main(verbose: int) -> None:
    """drogon-sim: SUMO intersections -> LiDAR BEV -> DROGON -> closed-loop tests."""
    level = logging.WARNING if verbose == 0 else logging.INFO if verbose == 1 else logging.DEBUG
    logging.basicConfig(level=level, format="%(asctime)s %(levelname)s %(name)s: %(message)s")


if __name__ == "__main__":
    main()
