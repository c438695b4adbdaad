"""The DROGON adapter without SUMO: frame sources, checkpoint checks, the import graph."""

from __future__ import annotations

import re
import subprocess
import sys
from types import SimpleNamespace

import numpy as np
import pytest


@pytest.fixture(scope="module")
def scene():
    from tests.envs.test_bev import make_scene

    return make_scene()


def test_predictor_modules_do_not_import_the_registry():
    code = "import sys, envs.oracle, envs.drogon_adapter; print('envs.predictors' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_registry_keeps_the_prediction_names():
    import envs.prediction as p
    import envs.predictors as r

    for name in ("WorldPrediction", "resample_time", "NUM_ZONES", "pad_intention"):
        assert getattr(r, name) is getattr(p, name)


# ---------------------------------------------------------------------- adapter
def _tiny_predictor(tiny_config, **kw):
    torch = pytest.importorskip("torch")
    from drogon.model import Drogon
    from envs.drogon_adapter import DrogonEnvPredictor

    torch.manual_seed(0)
    return DrogonEnvPredictor(model=Drogon(tiny_config().model), **kw)


def _env(scene, **config):
    from tests.envs.test_bev import fake_env

    env = fake_env(12)
    base = dict(bev_size_px=80, bev_res_m=1.0, history_frames=10, ego_length_m=4.5, ego_width_m=1.8)
    env.config = SimpleNamespace(**{**base, **config})
    env.files = SimpleNamespace(root="fake-scenario")
    env.static_scene = lambda: scene
    return env


def test_an_unknown_frame_source_is_refused(tiny_config):
    with pytest.raises(ValueError, match=r"unknown BEV frame source 'rgb'; known: \['lidar'"):
        _tiny_predictor(tiny_config, bev="rgb")


def test_the_adapter_defaults_to_lidar_frames(tiny_config, scene):
    pred = _tiny_predictor(tiny_config)
    assert pred.bev_kind == pred.frames == "lidar"  # what the suite's tables show
    assert _tiny_predictor(tiny_config, bev="analytic").frames == "analytic"
    out = pred.predict(_env(scene), ("a", "b"), num_samples=3, horizon_steps=40)
    assert out.xy_m.shape == (2, 3, 40, 2) and out.valid.all()
    r = pred.renderer(_env(scene))
    assert r.kind == "lidar" and r.scans_cast > 10  # the frames and the route map


@pytest.mark.parametrize(
    ("setting", "value", "named"),
    [
        ("bev_size_px", 160, "grid size: model 80 px, env bev_size_px=160"),
        ("bev_res_m", 0.5, "resolution: model 1.0 m, env bev_res_m=0.5"),
        ("history_frames", 5, "tau: model 10 frames, env history_frames=5"),
    ],
)
def test_a_checkpoint_whose_bev_differs_from_the_envs_is_refused(
    tiny_config, scene, setting, value, named
):
    from envs.drogon_adapter import CheckpointMismatch

    pred = _tiny_predictor(tiny_config)
    with pytest.raises(CheckpointMismatch, match=re.escape(named)):
        pred.predict(_env(scene, **{setting: value}), ("a",), 3, 40)


def test_bev_channels_are_compared(tiny_config):
    from envs.drogon_adapter import bev_mismatches, model_bev_channels

    pred = _tiny_predictor(tiny_config)
    assert model_bev_channels(pred.impl.model) == 3
    env = SimpleNamespace(config=SimpleNamespace(bev_size_px=80, bev_res_m=1.0, history_frames=10))
    assert bev_mismatches(pred.cfg, 3, env) == []
    assert bev_mismatches(pred.cfg, 4, env) == ["channels: model 4, env 3"]


def test_agents_that_leave_the_grid_are_handed_over_to_const_vel(tiny_config, scene):
    from envs.prediction import const_vel_prediction

    env = _env(scene)
    # "a" drives +x at 8 m/s some 33 m ahead of the grid's centre: its straight path
    # leaves the 80 m grid within 4 s; "b" is parked well inside.
    cv = const_vel_prediction(env, ("a", "b"), 3, 40)
    pred = _tiny_predictor(tiny_config, standing="model")  # the parked car stays DROGON's
    handed = pred.predict(env, ("a", "b"), num_samples=3, horizon_steps=40)
    assert pred.last_handed_over == ("a",)
    raw_pred = _tiny_predictor(tiny_config, outside_grid="model", standing="model")
    raw = raw_pred.predict(env, ("a", "b"), num_samples=3, horizon_steps=40)
    assert raw_pred.last_handed_over == ()
    np.testing.assert_allclose(handed.xy_m[0], cv.xy_m[0], atol=1e-5)
    np.testing.assert_allclose(handed.weights[0], cv.weights[0])
    assert not np.allclose(raw.xy_m[0], cv.xy_m[0], atol=0.5)  # the model's own, elsewhere
    np.testing.assert_allclose(handed.xy_m[1], raw.xy_m[1], atol=1e-5)  # inside: DROGON's
    assert handed.valid.all()
    # no agent to predict: nothing handed over, and the model's own output is empty too
    none = pred.predict(env, (), num_samples=3, horizon_steps=40)
    assert pred.last_handed_over == () and pred.last_model_prediction is none
    assert none.agent_ids == () and none.time_s == handed.time_s


def test_standing_agents_are_handed_over_by_default(tiny_config, scene):
    from envs.prediction import const_vel_prediction

    env = _env(scene)  # "b" is parked inside the grid, "a" drives off it
    cv = const_vel_prediction(env, ("a", "b"), 3, 40)
    pred = _tiny_predictor(tiny_config)  # standing="const-vel", the default
    out = pred.predict(env, ("a", "b"), num_samples=3, horizon_steps=40)
    assert pred.standing == "const-vel" and pred.last_handed_over == ("a", "b")
    np.testing.assert_allclose(out.xy_m[1], cv.xy_m[1], atol=1e-5)  # stays where it is
    np.testing.assert_allclose(out.weights[1], cv.weights[1])
    # with the grid hand-over off, only the parked car
    grid_off = _tiny_predictor(tiny_config, outside_grid="model")
    grid_off.predict(env, ("a", "b"), num_samples=3, horizon_steps=40)
    assert grid_off.last_handed_over == ("b",)
    # the model's own for the parked car when asked
    own = _tiny_predictor(tiny_config, standing="model")
    own.predict(env, ("a", "b"), num_samples=3, horizon_steps=40)
    assert own.last_handed_over == ("a",)
    # the speed test: 0.4 m/s stands, 0.6 m/s does not, one step says nothing
    t = 0.1 * np.arange(1, 41)[None, :, None]
    paths = np.concatenate([t * np.array([0.4, 0.0]), t * np.array([0.0, 0.6])])
    np.testing.assert_array_equal(pred.stands(paths), [True, False])
    assert pred.stands(paths[:, :1]).tolist() == [False, False]


def test_snap_drift_keeps_starts_and_stills_the_drift():
    from envs.drogon_adapter import snap_drift

    t = np.linspace(0.1, 4.0, 40)[:, None]  # (T, 1)
    at = np.array([[[10.0, 5.0]]])  # (N=1, 1, 2)
    drift = at[0] + t * np.array([0.3, 0.2])  # (T, 2): ends 1.4 m away, drift
    start = at[0] + 0.5 * t**2 * np.array([1.0, 0.0])  # 8 m in 4 s: a start
    back = at[0] + t * np.array([-0.45, 0.0])  # ends 1.8 m away: drift
    xy = np.stack([drift, start, back])[None]  # (1, K=3, T, 2)
    out = snap_drift(xy, at, 2.0)
    np.testing.assert_array_equal(out[0, 0], np.broadcast_to(at[0], (40, 2)))
    np.testing.assert_array_equal(out[0, 1], xy[0, 1])  # the start is kept
    np.testing.assert_array_equal(out[0, 2], np.broadcast_to(at[0], (40, 2)))
    np.testing.assert_array_equal(snap_drift(xy, at, 1.5)[0, 2], xy[0, 2])  # 1.8 m >= 1.5
    assert not np.shares_memory(out, xy) and xy[0, 0, -1, 0] != 10.0  # the input untouched


def test_snap_touches_only_standing_agents(tiny_config, scene):
    from envs.prediction import const_vel_prediction

    env = _env(scene)  # "b" is parked inside the grid, "a" drives off it
    cv = const_vel_prediction(env, ("a", "b"), 4, 40)
    raw_pred = _tiny_predictor(tiny_config, outside_grid="model", standing="model")
    raw = raw_pred.predict(env, ("a", "b"), num_samples=4, horizon_steps=40)
    huge = _tiny_predictor(tiny_config, outside_grid="model", standing="snap",
                           standing_drift_m=1e6)  # fmt: skip
    out = huge.predict(env, ("a", "b"), num_samples=4, horizon_steps=40)
    # every sample of the parked car drifts less than 1e6 m: it stands where it is
    np.testing.assert_allclose(out.xy_m[1], np.broadcast_to(cv.xy_m[1, 0, :1], (4, 40, 2)))
    np.testing.assert_allclose(out.weights, raw.weights)  # weights unchanged
    np.testing.assert_allclose(out.xy_m[0], raw.xy_m[0])  # the moving car: the model's own
    assert huge.last_handed_over == ()
    tiny = _tiny_predictor(tiny_config, outside_grid="model", standing="snap",
                           standing_drift_m=1e-6)  # fmt: skip
    np.testing.assert_allclose(  # nothing is nearer than 1e-6 m: the model's samples stay
        tiny.predict(env, ("a", "b"), num_samples=4, horizon_steps=40).xy_m, raw.xy_m
    )


def test_the_grid_edge_and_its_margin(tiny_config, scene):
    pred = _tiny_predictor(tiny_config, grid_margin_m=2.0)  # 80 m grid: edge at 40 m
    wfl = np.array([[0.0, -1.0, 10.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # local +x = world +y
    paths = np.zeros((3, 2, 2))
    paths[0, :, 0] = 10.0 + 37.0  # world x 47 = local y -37: inside
    paths[1, 1] = (10.0, 38.5)  # local x 38.5: within the 2 m margin
    paths[2, 1] = (10.0 - 39.0, 0.0)  # local y 39
    np.testing.assert_array_equal(pred.leaves_grid(paths, wfl), [False, True, True])


def test_bad_hand_over_settings_are_named(tiny_config):
    with pytest.raises(
        ValueError, match=r"unknown outside_grid 'drop'; known: \['const-vel', 'model'\]"
    ):
        _tiny_predictor(tiny_config, outside_grid="drop")
    with pytest.raises(ValueError, match="grid_margin_m=-1.0"):
        _tiny_predictor(tiny_config, grid_margin_m=-1.0)
    with pytest.raises(
        ValueError, match=r"unknown standing 'hold'; known: \['model', 'snap', 'const-vel'\]"
    ):
        _tiny_predictor(tiny_config, standing="hold")
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError, match="standing_drift_m=.*expected a distance > 0"):
            _tiny_predictor(tiny_config, standing="snap", standing_drift_m=bad)


# ---------------------------------------------------------------------- lanes
def test_keep_to_lane_removes_the_drift_within_the_lane_and_keeps_lane_changes():
    from envs.road import LanePath, keep_to_lane

    lane = LanePath.from_points(np.array([[0.0, 0.0], [50.0, 0.0]]))  # +x, ends at x = 50
    t = np.arange(1, 41)[:, None] * 0.1  # (T, 1)
    x = 30.0 + 8.0 * t[:, 0]  # 30.8 .. 62 m: leaves the lane at x = 50 (step 25)
    drift = np.stack([x, 0.2 + 0.3 * t[:, 0]], -1)  # 1.4 m off-centre at the end, in lane
    change = np.stack([x, 0.2 + 0.9 * t[:, 0]], -1)  # past 1.6 m at 1.6 s: a lane change
    out = keep_to_lane(lane, 3.2, np.stack([drift, change]), np.array([30.0, 0.2]))
    on = x < 50.0
    np.testing.assert_allclose(out[0, on, 0], x[on])  # the model's progress along the lane
    np.testing.assert_allclose(out[0, on, 1], 0.2)  # at the lateral offset it has now
    last = np.flatnonzero(on)[-1]  # past the lane's end: the last step's shift
    np.testing.assert_allclose(out[0, ~on], drift[~on] + (out[0, last] - drift[last]))
    np.testing.assert_array_equal(out[1], change)  # the lane change is the model's
    # on a bend the kept sample lies on the centre line
    bend = LanePath.from_points(np.array([[0.0, 0.0], [10.0, 0.0], [20.0, 10.0], [20.0, 60.0]]))
    s = np.linspace(1.0, 40.0, 40)
    wobble = bend.point_at(s) + np.stack([0.0 * s, 0.3 * np.sin(s)], -1)
    kept = keep_to_lane(bend, 3.2, wobble[None], bend.point_at(0.5))
    _, lat = bend.project(kept[0])
    np.testing.assert_allclose(lat, 0.0, atol=1e-9)


def _lane_env(scene):
    from envs.road import LanePath
    from tests.envs.test_bev import agent_frame

    env = _env(scene)
    env.agents = agent_frame(11)  # "a" at (13.8, -3) driving +x, "b" parked at (-12, 4)
    lane = LanePath.from_points(np.array([[-100.0, -3.0], [100.0, -3.0]]), ("e_0",))
    edge = SimpleNamespace(function="", lanes=[SimpleNamespace(id="e_0", width_m=3.2)])
    env.road = SimpleNamespace(
        net=SimpleNamespace(edges={"e": edge}), lane_path=lambda lid: lane if lid == "e_0" else None
    )
    return env


def test_lanes_keep_moves_only_in_lane_samples_of_vehicles_on_a_lane(tiny_config, scene):
    env = _lane_env(scene)
    kw = dict(outside_grid="model", standing="model")
    raw = _tiny_predictor(tiny_config, lanes="model", **kw).predict(env, ("a", "b"), 6, 40)
    pred = _tiny_predictor(tiny_config, **kw)  # lanes="keep", the default
    out = pred.predict(env, ("a", "b"), 6, 40)
    np.testing.assert_array_equal(pred.last_model_prediction.xy_m, raw.xy_m)  # the model's own
    np.testing.assert_array_equal(out.xy_m[1], raw.xy_m[1])  # "b" is 7 m off the lane: alone
    np.testing.assert_array_equal(out.weights, raw.weights)
    moved = 0
    for k in range(6):
        a, r = out.xy_m[0, k], raw.xy_m[0, k]
        if np.array_equal(a, r):  # kept: it leaves the lane sideways
            assert (np.abs(r[:, 1] + 3.0) >= 1.6).any()
        else:  # moved onto the centre line (the car is on it now), x as the model's
            np.testing.assert_allclose(a[:, 1], -3.0, atol=1e-4)
            np.testing.assert_allclose(a[:, 0], r[:, 0], atol=1e-4)
            moved += 1
    assert pred.lanes == "keep" and moved > 0
    # lanes="through" on a road without the net's connections: the same as keep
    through = _tiny_predictor(tiny_config, lanes="through", **kw).predict(env, ("a", "b"), 6, 40)
    np.testing.assert_array_equal(through.xy_m, out.xy_m)
    skipped = pred.keep_lanes(env, raw, skip=np.array([True, False]))  # "a" handed over
    np.testing.assert_array_equal(skipped.xy_m, raw.xy_m)
    # a pedestrian, or a car across its lane, is left alone
    env.agents.agent_class[0] = 5
    np.testing.assert_array_equal(pred.predict(env, ("a", "b"), 6, 40).xy_m, raw.xy_m)
    env.agents.agent_class[0] = 0
    env.agents.yaw_rad[0] = 1.0
    np.testing.assert_array_equal(pred.predict(env, ("a", "b"), 6, 40).xy_m, raw.xy_m)
    # an env without a road map keeps the model's samples
    del env.road
    np.testing.assert_array_equal(pred.predict(env, ("a", "b"), 6, 40).xy_m, raw.xy_m)


def test_an_unknown_lanes_setting_is_named(tiny_config):
    with pytest.raises(
        ValueError, match=r"unknown lanes 'snap'; known: \['model', 'keep', 'through'\]"
    ):
        _tiny_predictor(tiny_config, lanes="snap")


def _exits_env(scene):
    """``_lane_env`` whose lane "e_0" ends at x = 20 and leads straight on only (arm 3),
    while a lane beside it turns right (arm 4)."""
    from envs.road import Connection, LanePath

    env = _lane_env(scene)
    lane = LanePath.from_points(np.array([[-100.0, -3.0], [20.0, -3.0]]), ("e_0",))
    env.road.lane_path = lambda lid: lane if lid == "e_0" else None
    conns = (
        Connection("e_0", "s_0", 3, LanePath.from_points(np.array([[20.0, -3.0], [60.0, -3.0]]))),
        Connection(
            "e_1",
            "r_1",
            4,
            LanePath.from_points(np.array([[20.0, -3.0], [26.0, -9.0], [26.0, -50.0]])),
        ),
    )
    env.road.connections_from_edge = lambda edge: conns if edge == "e" else ()
    return env


def _prediction(ids, xy, weights):
    from envs.prediction import WorldPrediction

    n = len(ids)
    return WorldPrediction(
        tuple(ids), np.asarray(xy, np.float32), np.asarray(weights, np.float32),
        np.full((n, 5), 0.2, np.float32), np.ones(n, bool), 0.0,
    )  # fmt: skip


def test_lane_exits_drop_the_samples_that_leave_by_an_arm_the_lane_does_not_lead_to(scene):
    from envs.drogon_adapter import DrogonEnvPredictor

    env = _exits_env(scene)  # "a" at (13.8, -3) on lane e_0, driving +x
    t = np.arange(1, 41) * 0.1
    x = 13.8 + 6.0 * t
    on = np.stack([x, -3.0 + 0.0 * t], -1)  # straight on: its lane leads there
    right = np.stack([np.minimum(x, 26.0), np.where(x > 20.0, -3.0 - (x - 20.0), -3.0)], -1)
    b = np.zeros((4, 40, 2))  # "b" is off any lane: left alone
    xy = np.stack([np.stack([on, right, right, on]), b])
    w = np.array([[0.1, 0.3, 0.2, 0.4], [0.25] * 4])
    pred = _prediction(("a", "b"), xy, w)
    out = DrogonEnvPredictor.lane_exits(env, pred)
    np.testing.assert_allclose(out.weights[0], [0.2, 0.0, 0.0, 0.8], atol=1e-6)  # 0.1 : 0.4
    np.testing.assert_array_equal(out.weights[1], pred.weights[1])
    np.testing.assert_array_equal(out.xy_m, pred.xy_m)
    np.testing.assert_array_equal(out.intention, pred.intention)
    # skipped rows, an agent with only such samples, and a road without connections: unchanged
    np.testing.assert_array_equal(
        DrogonEnvPredictor.lane_exits(env, pred, skip=np.array([True, False])).weights, pred.weights
    )
    only = _prediction(("a",), np.stack([right, right])[None], [[0.5, 0.5]])
    np.testing.assert_array_equal(DrogonEnvPredictor.lane_exits(env, only).weights, only.weights)
    del env.road.connections_from_edge
    assert DrogonEnvPredictor.lane_exits(env, pred) is pred


def test_lanes_through_keeps_samples_to_the_connection_a_vehicle_is_on(scene):
    import dataclasses

    from envs.drogon_adapter import DrogonEnvPredictor
    from envs.road import Connection, LanePath

    env = _exits_env(scene)  # "a" at (13.8, -3) driving +x; "b" parked at (-12, 4)
    env.agents = dataclasses.replace(env.agents, road_ids=(":J_0", "e"))  # "a" in the junction
    straight = Connection(
        "e_0", "s_0", 3, LanePath.from_points(np.array([[0.0, -3.0], [60.0, -3.0]])), (":J_0_0",)
    )
    env.road.net.edges[":J_0"] = SimpleNamespace(function="internal", lanes=[])
    env.road.connections_via = lambda edge: (straight,) if edge == ":J_0" else ()
    env.road.lane_width_m = lambda lane: 3.2
    t = np.arange(1, 41) * 0.1
    wobble = np.stack([13.8 + 6.0 * t, -3.0 + 0.5 * np.sin(4.0 * t)], -1)
    away = np.stack([13.8 + 0.0 * t, -3.0 - 6.0 * t], -1)  # off to the right: no sample of it
    pred = _prediction(("a", "b"), np.stack([np.stack([wobble, away]), np.zeros((2, 40, 2))]),
                       [[0.5, 0.5], [0.5, 0.5]])  # fmt: skip
    out = DrogonEnvPredictor.keep_lanes(env, pred, through=True)
    np.testing.assert_allclose(out.xy_m[0, 0, :, 1], -3.0, atol=1e-5)  # on its connection
    np.testing.assert_allclose(out.xy_m[0, 0, :, 0], wobble[:, 0], atol=1e-5)  # as far along
    np.testing.assert_array_equal(out.xy_m[0, 1], pred.xy_m[0, 1])
    np.testing.assert_array_equal(out.xy_m[1], pred.xy_m[1])
    np.testing.assert_array_equal(out.weights, pred.weights)
    # without through, skipped, or turned across its connection: the model's samples
    assert DrogonEnvPredictor.keep_lanes(env, pred) is pred
    skip = np.array([True, False])
    assert DrogonEnvPredictor.keep_lanes(env, pred, skip=skip, through=True) is pred
    env.agents.yaw_rad[0] = 1.0
    assert DrogonEnvPredictor.keep_lanes(env, pred, through=True) is pred


def test_an_unknown_exits_setting_is_named(tiny_config):
    with pytest.raises(ValueError, match=r"unknown exits 'any'; known: \['model', 'lane'\]"):
        _tiny_predictor(tiny_config, exits="any")
