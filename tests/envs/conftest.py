"""Shared fixtures: scenario folders built once per test session (netconvert from the wheel)."""

from __future__ import annotations

import dataclasses

import pytest

FAST = {"warmup_s": (4.0, 6.0), "time_limit_s": 20.0}
"""Config overrides that keep SUMO tests short."""


@pytest.fixture(scope="session")
def scenario_dir(tmp_path_factory) -> str:
    """A built ``priority-4way`` preset."""
    from envs.scenario_source import resolve_scenario

    return str(resolve_scenario("priority-4way", tmp_path_factory.mktemp("cache")).root)


@pytest.fixture(scope="session")
def deterministic_scenario_dir(tmp_path_factory) -> str:
    """``priority-4way`` with deterministic drivers (sigma 0, nobody reckless)."""
    from scenarios import presets
    from scenarios.build import build
    from scenarios.spec import DriverBehaviourSpec

    spec = presets.get_preset("priority-4way")
    spec = dataclasses.replace(
        spec, name="priority-4way-det", behaviour=DriverBehaviourSpec(sigma=0.0, reckless_share=0.0)
    )
    out = tmp_path_factory.mktemp("det") / "priority-4way-det"
    return str(build(spec, out).root)


@pytest.fixture
def make_env(scenario_dir):
    """``make_env(env_id=..., **config)`` -> a gymnasium env, closed after the test."""
    import gymnasium as gym

    import envs  # noqa: F401 - registers the ids

    made = []

    def _make(env_id: str = "drogon_sim/Intersection-v0", wrap=None, **config):
        cfg = {"scenario": scenario_dir, **FAST, **config}
        env = gym.make(env_id, config=cfg)
        if wrap is not None:
            env = wrap(env)
        made.append(env)
        return env

    yield _make
    for e in made:
        e.close()
