"""The multi-ego PettingZoo env: the API test, own routes and views, refused actions,
and N planners together in the suite."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("pettingzoo")

FAST = {"warmup_s": (4.0, 6.0), "time_limit_s": 20.0}
"""Config overrides that keep SUMO tests short (as tests/envs/conftest.py)."""

pytestmark = pytest.mark.sumo


@pytest.fixture
def multi(scenario_dir):
    from envs.multi_agent import MultiEgoIntersectionEnv

    made = []

    def _make(num_egos: int = 3, **config):
        env = MultiEgoIntersectionEnv(
            {"scenario": scenario_dir, **FAST, "time_limit_s": 6.0, **config}, num_egos=num_egos
        )
        made.append(env)
        return env

    yield _make
    for e in made:
        e.close()
        e.close()


def test_parallel_api_test_passes(multi):
    from pettingzoo.test import parallel_api_test

    parallel_api_test(multi(3), num_cycles=200)


def test_each_ego_has_its_route_and_sees_the_others(multi):
    env = multi(4)
    obs, infos = env.reset(seed=3)
    assert env.agents == ["ego_0", "ego_1", "ego_2", "ego_3"]
    origins = {infos[a]["route"][0] for a in env.agents}
    assert len(origins) == 4  # four arms, one ego on each
    for a in env.agents:
        assert env.observation_space(a).contains(obs[a])
        others = {s.ego.vid for b, s in env.slots.items() if b != a}
        assert others <= set(env.slots[a].agents.ids)  # the other egos are agents to it
        assert env.slots[a].ego.vid not in env.slots[a].agents.ids
    again, _ = env.reset(seed=3)
    for a in env.agents:
        np.testing.assert_array_equal(obs[a]["ego"], again[a]["ego"])


def test_done_agents_leave_and_their_actions_are_refused_by_name(multi):
    env = multi(2, time_limit_s=20.0)
    env.reset(seed=1, options={"routes": {"ego_0": (1, 3)}})
    assert env.slots["ego_0"].ego.route.origin_arm == 1
    brake = np.array([-8.0], np.float32)
    with pytest.raises(ValueError, match=r"no action for live agent\(s\) \['ego_1'\]"):
        env.step({"ego_0": brake})
    with pytest.raises(KeyError, match="unknown agent 'ego_9'"):
        env.step({"ego_0": brake, "ego_1": brake, "ego_9": brake})
    finished = None
    for _ in range(200):  # ego_0 floors it until its episode ends, ego_1 stands
        _, _, term, trunc, infos = env.step({"ego_0": np.array([3.0], np.float32), "ego_1": brake})
        if term["ego_0"] or trunc["ego_0"]:
            finished = infos["ego_0"]
            break
    assert finished is not None and "metrics" in finished
    assert env.agents == ["ego_1"]
    assert env.slots["ego_0"].ego.vid not in env.sim.api.vehicle.getIDList()
    with pytest.raises(ValueError, match=r"agent 'ego_0' is done \(\w+\) and takes no action"):
        env.step({"ego_0": brake, "ego_1": brake})


def test_bad_arguments_are_named(scenario_dir):
    from envs.config import ConfigError
    from envs.multi_agent import MultiEgoIntersectionEnv

    with pytest.raises(ValueError, match=r"num_egos=9: expected an integer in \[2, 8\]"):
        MultiEgoIntersectionEnv({"scenario": scenario_dir}, num_egos=9)
    with pytest.raises(ConfigError, match="unknown config key"):
        MultiEgoIntersectionEnv({"scenario": scenario_dir, "egos": 2})


def test_suite_puts_n_planners_on_the_road(scenario_dir):
    from envs.suite import SuiteConfig, SuiteError, markdown_table, run_suite

    with pytest.raises(SuiteError, match=r"cannot run with egos=3.*'const-vel'"):
        SuiteConfig(planners=("prediction",), predictors=("oracle",), scenarios=("x",), egos=3)
    cfg = SuiteConfig(
        planners=("idm", "prediction"),
        predictors=("const-vel",),
        scenarios=(scenario_dir,),
        episodes=1,
        egos=3,
        env={**FAST, "time_limit_s": 4.0},
        horizon_steps=20,
        num_samples=2,
    )
    out = run_suite(cfg)
    assert [(r["planner"], r["ego"]) for r in out["rows"]] == [
        ("idm", "ego_0"),
        ("idm", "ego_1"),
        ("idm", "ego_2"),
        ("prediction", "ego_0"),
        ("prediction", "ego_1"),
        ("prediction", "ego_2"),
    ]
    assert all(r["egos"] == 3 and r["red_light"] is not None for r in out["rows"])
    assert "| prediction | const-vel | tracks | 3 |" in markdown_table(out["table"])
