"""The prediction wrapper: shapes, frames, replanning rate, argument checks."""

from __future__ import annotations

import numpy as np
import pytest

from envs.wrappers import PredictionObservation, WrapperArgumentError

pytestmark = pytest.mark.sumo


def test_shapes_and_replanning_rate(make_env):
    env = make_env(
        warmup_s=(25.0, 25.0),
        wrap=lambda e: PredictionObservation(
            e, "const-vel", replan_hz=2.0, num_samples=3, horizon_steps=20
        ),
    )
    obs, _ = env.reset(seed=11)
    n = env.observation_space["agents"].shape[0]
    assert obs["pred_xy"].shape == (n, 3, 20, 2)
    assert obs["pred_valid"].shape == (n, 20) and obs["pred_weights"].shape == (n, 3)
    assert obs["pred_intention"].shape == (n, 5)
    assert env.observation_space.contains(obs)
    present = obs["agents"][:, 0] > 0
    assert present.any()
    # Const-vel rows start next to the agent: (x, y) + v * 0.1 s, in the ego frame.
    r = int(np.flatnonzero(present)[0])
    exp = obs["agents"][r, 1:3] + 0.1 * obs["agents"][r, 3:5]
    np.testing.assert_allclose(obs["pred_xy"][r, 0, 0], exp, atol=0.05)
    assert (obs["pred_valid"][present] == 1).all() and (obs["pred_valid"][~present] == 0).all()
    ages = []
    for _ in range(12):
        obs, _, term, trunc, _ = env.step(np.array([0.0], np.float32))
        ages.append(round(float(obs["pred_age_s"][0]), 1))
        if term or trunc:
            break
    assert env.replans == 3  # at reset, 0.5 s and 1.0 s
    assert ages[:6] == [0.1, 0.2, 0.3, 0.4, 0.0, 0.1]
    # Between replans the tail of the held prediction is marked invalid.
    assert obs["pred_valid"][r, -1] == 0.0 or ages[-1] == 0.0


def test_world_frame_matches_ego_frame(make_env):
    env = make_env(
        warmup_s=(25.0, 25.0),
        wrap=lambda e: PredictionObservation(e, "const-vel", frame="world", num_samples=1),
    )
    obs, _ = env.reset(seed=12)
    u = env.unwrapped
    pred = u.render_overlays["prediction"]
    r = 0
    i = pred.agent_ids.index(u.observed_ids[r])
    np.testing.assert_allclose(obs["pred_xy"][r, 0], pred.xy_m[i, 0], rtol=1e-6)


def test_none_predictor_rows_invalid(make_env):
    env = make_env(wrap=lambda e: PredictionObservation(e, "none"))
    obs, _ = env.reset(seed=13)
    assert obs["pred_valid"].sum() == 0.0


def test_argument_validation(make_env):
    base = make_env()
    for kw, msg in (
        ({"replan_hz": 0.0}, "replan_hz"),
        ({"replan_hz": float("nan")}, "replan_hz"),
        ({"num_samples": 0}, "num_samples"),
        ({"horizon_steps": 500}, "horizon_steps"),
        ({"frame": "map"}, "frame"),
    ):
        with pytest.raises(WrapperArgumentError, match=msg):
            PredictionObservation(base, "const-vel", **kw)
    with pytest.raises(KeyError, match="known"):
        PredictionObservation(base, "crystal-ball")
