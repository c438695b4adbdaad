"""Fixtures and hooks shared by every test package."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

import pytest

ROOT = Path(__file__).resolve().parents[1]


def load_bench_script(name: str) -> ModuleType:
    """``bench/<name>.py`` imported as module ``name`` (registered in ``sys.modules``,
    where dataclasses look their module up)."""
    spec = importlib.util.spec_from_file_location(name, ROOT / "bench" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Skip ``timing`` tests (wall-clock asserts) unless ``-m`` names the marker.

    A wall-clock assert depends on the machine and its load, so the default suite leaves
    them out; ``pytest -m timing`` (``make test-timing``) runs them.
    """
    if "timing" in (config.getoption("markexpr", "") or ""):
        return
    skip = pytest.mark.skip(reason="wall-clock assert; run with -m timing (make test-timing)")
    for item in items:
        if "timing" in item.keywords:
            item.add_marker(skip)


TINY_OVERRIDES = {
    "grid_size_px": 80,
    "grid_res_m": 1.0,
    "out_size_px": 20,
    "stem_channels": (8,),
    "map_channels": 4,
    "conv3d_channels": 8,
    "d": 16,
    "rel_dim": 16,
    "theta_hidden": 16,
    "f_dim": 16,
    "m": 16,
    "q_hidden": 16,
    "z_dim": 4,
    "intent_hidden": 16,
    "enc_channels": (4, 8),
    "dec_channels": (8, 4),
    "skip_channels": 2,
    "heatmap_sigma_m": 3.0,
    "batch_size": 2,
    "warmup_steps": 2,
    "log_every": 1,
    "eval_every": 0,
    "val_batches": 2,
}
"""A tiny layout (80x80 at 1 m in, 20x20 heatmaps) for tests of the training machinery."""


@pytest.fixture(scope="session")
def tiny_config():
    """``tiny_config(variant="drogon", **overrides)``: the tiny DROGON config."""
    from drogon.config import make_config

    return lambda variant="drogon", **over: make_config(
        "small", variant, {**TINY_OVERRIDES, **over}
    )
