"""The SUMO env: check_env, determinism, termination, bad actions, several envs per process."""

from __future__ import annotations

import numpy as np
import pytest

import envs
from envs.actions import ActionError
from envs.ego import EGO_ID
from envs.intersection_env import EnvError

pytestmark = pytest.mark.sumo


@pytest.mark.parametrize("env_id", sorted(envs.ENV_IDS))
def test_check_env_without_warnings(make_env, env_id):
    import warnings

    from gymnasium.utils.env_checker import check_env

    # Normalized actions, finite observation bounds: gymnasium has nothing to warn
    # about. The render check builds a second env while this one runs; it gets a
    # traci connection of its own.
    env = make_env(env_id, normalize_actions=True)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped)
    space = env.observation_space
    for key in ("ego", "agents", "path"):
        assert np.isfinite(space[key].low).all() and np.isfinite(space[key].high).all()


def test_normalized_actions_map_to_the_bounds(make_env):
    env = make_env(normalize_actions=True)
    at = env.unwrapped.action_type
    assert at.command(np.array([1.0]), 0.0).accel_mps2 == pytest.approx(3.0)
    assert at.command(np.array([-1.0]), 0.0).accel_mps2 == pytest.approx(-8.0)
    assert at.command(np.array([0.0]), 0.0).accel_mps2 == 0.0
    c = at.command(np.array([2.0]), 0.0)
    assert c.accel_mps2 == pytest.approx(3.0) and c.clipped


def test_seeded_reset_is_deterministic(make_env):
    env = make_env()
    a, ia = env.reset(seed=7)
    b, ib = env.reset(seed=7)
    c, _ = env.reset(seed=8)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])
    assert ia["route"] == ib["route"]
    assert any(not np.array_equal(a[k], c[k]) for k in a)
    assert env.observation_space.contains(a)


def test_collision_terminates_with_at_fault_rear_end(make_env):
    env = make_env(time_limit_s=20.0)
    env.reset(seed=3)
    u = env.unwrapped
    api = u.sim.api
    # A standing car 25 m ahead on the ego's lane; full throttle into it.
    lane = api.vehicle.getLaneID(EGO_ID)
    pos = api.vehicle.getLanePosition(EGO_ID)
    api.vehicle.add(
        "blocker",
        api.vehicle.getRouteID(EGO_ID),
        depart="now",
        departLane=lane.rsplit("_", 1)[1],
        departPos=f"{pos + 25.0:.1f}",
        departSpeed="0",
    )
    api.vehicle.setSpeedMode("blocker", 0)
    api.vehicle.setSpeed("blocker", 0.0)
    done, info = False, {}
    for _ in range(150):
        _, r, term, trunc, info = env.step(np.array([3.0], np.float32))
        if term or trunc:
            done = term
            break
    assert done and info["termination"] == "collision"
    m = info["metrics"]
    assert m["collision"] == 1.0 and m["at_fault_collision"] == 1.0 and m["score"] == 0.0
    ev = info["episode_log"].collisions
    assert any(e.other_id == "blocker" and e.kind == "rear" for e in ev)
    assert r < 0
    with pytest.raises(EnvError, match="reset"):
        env.step(np.array([0.0], np.float32))


def test_bad_actions_error_or_clip_and_env_survives(make_env):
    env = make_env()
    env.reset(seed=1)
    for bad in ([np.nan], [np.inf], [1.0, 2.0], np.zeros((1, 1)), "x"):
        with pytest.raises(ActionError):
            env.step(bad)
    _, _, _, _, info = env.step(np.array([50.0], np.float32))
    assert info["action_clipped"]
    _, _, _, _, info = env.step(np.array([0.0], np.float32))
    assert not info["action_clipped"]


def test_discrete_action_errors(make_env):
    env = make_env("drogon_sim/IntersectionDiscrete-v0")
    env.reset(seed=1)
    with pytest.raises(ActionError, match="out of range"):
        env.step(7)
    env.step(2)


def test_truncated_by_time_limit(make_env):
    env = make_env(time_limit_s=1.0)
    env.reset(seed=2)
    steps = 0
    for _ in range(20):
        _, _, term, trunc, info = env.step(np.array([-8.0], np.float32))
        steps += 1
        if term or trunc:
            break
    assert trunc and not term and steps == 10
    assert info["metrics"]["route_completion"] == 0.0
    assert info["episode_log"].termination == "time_limit"


def test_steering_off_road_terminates(make_env):
    env = make_env("drogon_sim/IntersectionSteering-v0")
    env.reset(seed=4)
    info = {}
    for _ in range(100):
        _, _, term, trunc, info = env.step(np.array([1.0, 0.5], np.float32))
        if term or trunc:
            break
    assert term and info["termination"] in ("offroad", "collision")
    assert info["metrics"]["drivable_area_compliance"] == 0.0 or info["termination"] == "collision"


def test_two_envs_step_side_by_side(make_env):
    a = make_env()
    b = make_env()
    oa, _ = a.reset(seed=1)
    ob, _ = b.reset(seed=1)
    assert a.unwrapped.sim.backend_used == "libsumo"
    assert b.unwrapped.sim.backend_used == "traci" and b.unwrapped.sim.label
    for k in oa:  # the same seed gives the same episode on either backend
        np.testing.assert_allclose(oa[k], ob[k], atol=1e-4)
    for _ in range(20):
        ra = a.step(np.array([0.5], np.float32))
        rb = b.step(np.array([0.5], np.float32))
        np.testing.assert_allclose(ra[0]["ego"], rb[0]["ego"], atol=1e-4)
        assert ra[2:4] == rb[2:4]
        if ra[2] or ra[3]:
            break
    a.close()
    a.close()
    b.reset(seed=2)  # the traci env lives on after the libsumo one closed
    b.close()
    b.close()


def test_libsumo_backend_refuses_a_second_env(make_env):
    a = make_env()
    a.reset(seed=1)
    b = make_env(sumo_backend="libsumo")
    with pytest.raises(EnvError, match="sumo_backend='auto'"):
        b.reset(seed=1)
    a.close()
    b.reset(seed=1)  # the first one released libsumo
    assert b.unwrapped.sim.backend_used == "libsumo"


def test_sumo_failure_mid_episode_ends_it_with_a_reason(make_env):
    from sim.runner import SumoError

    env = make_env()
    env.reset(seed=4)
    sim = env.unwrapped.sim

    def broken_step():
        raise SumoError("SUMO step failed at t=1.0 s: connection closed")

    sim.step = broken_step
    _, _, term, trunc, info = env.step(np.array([0.0], np.float32))
    assert term and not trunc and info["termination"] == "sumo_error"
    assert "connection closed" in info["error"] and env.unwrapped.sim is None
    obs, _ = env.reset()  # a fresh SUMO
    assert env.unwrapped.sim is not sim and env.observation_space.contains(obs)


def test_render_rgb_array(scenario_dir):
    import gymnasium as gym

    env = gym.make(
        "drogon_sim/Intersection-v0",
        config={"scenario": scenario_dir, "warmup_s": (4.0, 6.0)},
        render_mode="rgb_array",
    )
    try:
        env.reset(seed=5)
        img = env.render()
        assert img.shape == (480, 480, 3) and img.dtype == np.uint8
        assert (img == np.array([220, 30, 30], np.uint8)).all(-1).any()  # the ego is drawn
    finally:
        env.close()


def test_unseeded_reset_reuses_traffic_seeded_restarts(make_env):
    env = make_env(time_limit_s=2.0)
    env.reset(seed=9)
    u = env.unwrapped
    sim = u.sim
    for _ in range(5):
        env.step(np.array([0.0], np.float32))
    t = sim.time_s
    obs, _ = env.reset()
    assert u.sim is sim and u.sim.time_s > t + 1.9  # same SUMO, a 2-6 s gap later
    assert EGO_ID in u.sim.api.vehicle.getIDList() and env.observation_space.contains(obs)
    env.reset(seed=9)
    assert u.sim is not sim
