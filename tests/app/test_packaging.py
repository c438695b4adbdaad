"""The application layer as installed: the entry point, package discovery, and the
benchmark modules ``drogon-sim bench`` imports (no file paths into the checkout)."""

from __future__ import annotations

import importlib
import subprocess
import sys
from pathlib import Path

import pytest
from setuptools import find_packages

ROOT = Path(__file__).resolve().parents[2]
MEASURING = {
    "builds": "measure_builds",
    "record": "measure_recording",
    "generate": "measure_generation",
    "lidar": "measure_step",
    "inference": "make_predictor",
    "env": "measure_cases",
    "ethucy": "measure_ethucy",
}


def _pyproject() -> dict:
    tomllib = pytest.importorskip("tomllib")  # Python 3.11+
    return tomllib.loads((ROOT / "pyproject.toml").read_text())


def test_entry_point_and_discovery_include_the_app_package():
    meta = _pyproject()
    module, attr = meta["project"]["scripts"]["drogon-sim"].split(":")
    assert (module, attr) == ("app.cli", "main")
    assert callable(getattr(importlib.import_module(module), attr))
    found = find_packages(ROOT, include=meta["tool"]["setuptools"]["packages"]["find"]["include"])
    assert {"app", "app.bench", "scenarios", "sim", "drogon", "envs"} <= set(found)
    assert not [p for p in found if p.split(".")[0] in ("tests", "bench")]


def test_every_command_target_resolves():
    from app.cli import COMMANDS

    for name, target in COMMANDS.items():
        module, attr = target.split(":")
        assert getattr(importlib.import_module(module), attr).name == name


def test_benchmark_modules_are_in_the_package_and_import_without_side_effects():
    for name, fn in MEASURING.items():
        assert callable(getattr(importlib.import_module(f"app.bench.{name}"), fn)), name
    # Importing them (as the registry does) leaves the thread settings of the process alone.
    code = (
        "import os; os.environ.pop('OMP_NUM_THREADS', None); "
        "import app.bench.lidar, app.bench.env, app.bench.inference; "
        "print(os.environ.get('OMP_NUM_THREADS'))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "None"


def test_listing_the_benchmarks_imports_none_of_them():
    code = (
        "import sys; from app.bench.registry import BENCHMARKS; "
        "print(sorted(m for m in sys.modules if m.startswith('app.bench.')))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "['app.bench.registry', 'app.bench.sizes', 'app.bench.table']"
