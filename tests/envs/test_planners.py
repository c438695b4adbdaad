"""Planner decisions on hand-built observations and predictions."""

from __future__ import annotations

import math

import numpy as np
import pytest

from envs.observations import AGENT_FEATURES, EGO_FEATURES
from envs.planners import (
    IdmParams,
    IdmPlanner,
    PredictionAwarePlanner,
    idm_accel,
    leader,
    make_planner,
)

N, K, T = 4, 2, 40


def _obs(speed=10.0, limit=14.0, agents=(), signal=(0.0, 100.0)):
    ego = np.zeros(len(EGO_FEATURES), np.float32)
    ego[[0, 2, 3, 4, 8, 9]] = [speed, 4.5, 1.8, limit, signal[0], signal[1]]
    tab = np.zeros((N, len(AGENT_FEATURES)), np.float32)
    for i, (x, y, vx, vy) in enumerate(agents):
        h = math.atan2(vy, vx) if (vx or vy) else 0.0
        tab[i] = [1, x, y, vx, vy, math.cos(h), math.sin(h), 4.5, 1.8, 0]
    path = np.stack([np.arange(32) * 2.5, np.zeros(32)], 1).astype(np.float32)
    return {"ego": ego, "agents": tab, "path": path}


def _with_pred(obs, futures, weights=None):
    """futures: {row: [(K, T, 2) array, ...]}"""
    xy = np.zeros((N, K, T, 2), np.float32)
    valid = np.zeros((N, T), np.float32)
    w = np.full((N, K), 1.0 / K, np.float32)
    for r, f in futures.items():
        xy[r] = f
        valid[r] = 1.0
        if weights is not None:
            w[r] = weights[r]
    return {
        **obs,
        "pred_xy": xy,
        "pred_valid": valid,
        "pred_weights": w,
        "pred_intention": np.full((N, 5), 0.2, np.float32),
        "pred_age_s": np.zeros(1, np.float32),
    }


def _line(x0, y0, vx, vy):
    t = 0.1 * np.arange(1, T + 1)
    return np.stack([x0 + vx * t, y0 + vy * t], -1)


def test_idm_free_road_leader_and_signal():
    p = IdmParams()
    assert idm_accel(10.0, 14.0, None, 0.0, p) == pytest.approx(2.0 * (1 - (10 / 14) ** 4))
    idm = IdmPlanner()
    assert idm.act(_obs())[0] == pytest.approx(2.0 * (1 - (10 / 14) ** 4))
    # A standing car 15 m ahead in the lane: hard braking; the same car in the next lane: none.
    assert idm.act(_obs(agents=[(15.0, 0.3, 0.0, 0.0)]))[0] < -3.0
    assert idm.act(_obs(agents=[(15.0, 3.5, 0.0, 0.0)]))[0] > 0.0
    gap, v = leader(_obs(agents=[(15.0, 0.3, 5.0, 0.0)]))
    assert gap == pytest.approx(15.0 - 4.5) and v == pytest.approx(5.0)
    assert idm.act(_obs(signal=(1.0, 20.0)))[0] < -1.0


def test_prediction_planner_brakes_for_predicted_crossing_car_blind_does_not():
    # A car 20 m ahead and 20 m to the right, driving left at 10 m/s, crosses the ego's
    # path at x = 20 m in 2 s, when the ego (10 m/s) would be there.
    obs = _obs(agents=[(20.0, -20.0, 0.0, 10.0)])
    crossing = np.stack([_line(20.0, -20.0, 0.0, 10.0)] * K)
    blind = make_planner("idm").act(obs)[0]
    aware = PredictionAwarePlanner()
    a = aware.act(_with_pred(obs, {0: crossing}))[0]
    assert blind > 0.0
    assert a < 0.0
    assert aware.last_risks[2.0] == 1.0 and aware.last_risks[-6.0] == 0.0
    # The same car predicted to turn away (stays 20 m to the right): no braking.
    away = np.stack([_line(20.0, -20.0, 10.0, 0.0)] * K)
    assert aware.act(_with_pred(obs, {0: away}))[0] == pytest.approx(blind)


def test_prediction_planner_weighs_samples():
    obs = _obs(agents=[(20.0, -20.0, 0.0, 10.0)])
    both = np.stack([_line(20.0, -20.0, 0.0, 10.0), _line(20.0, -20.0, 10.0, 0.0)])
    aware = PredictionAwarePlanner()
    unlikely = aware.act(_with_pred(obs, {0: both}, weights={0: [0.05, 0.95]}))[0]
    likely = aware.act(_with_pred(obs, {0: both}, weights={0: [0.5, 0.5]}))[0]
    assert unlikely > 0.0 and likely < 0.0
    assert aware.last_risks[2.0] == pytest.approx(0.5)


def test_prediction_planner_ignores_followers_and_needs_predictions():
    obs = _obs(agents=[(-8.0, 0.0, 15.0, 0.0)])  # a faster car behind in the lane
    follower = np.stack([_line(-8.0, 0.0, 15.0, 0.0)] * K)
    a = PredictionAwarePlanner().act(_with_pred(obs, {0: follower}))[0]
    assert a == pytest.approx(IdmPlanner().act(obs)[0])
    with pytest.raises(KeyError, match="PredictionObservation"):
        PredictionAwarePlanner().act(obs)
    with pytest.raises(KeyError, match="known"):
        make_planner("yolo")
