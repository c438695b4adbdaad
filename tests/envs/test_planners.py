"""Planner decisions on hand-built observations and predictions."""

from __future__ import annotations

import math

import numpy as np
import pytest

from envs.observations import AGENT_FEATURES, EGO_FEATURES
from envs.planners import (
    AGENT_HEADINGS,
    IdmParams,
    IdmPlanner,
    PredictionAwarePlanner,
    PredictionPlannerParams,
    acc_accel,
    curve_speed_accel,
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
    # A car 22 m ahead and 22 m to the right, driving left at 10 m/s, crosses the ego's
    # path at x = 22 m in 2.2 s, when the ego (10 m/s) would be there; comfortable
    # braking (jerk-limited -4 m/s^2) stops the ego well before.
    obs = _obs(agents=[(22.0, -22.0, 0.0, 10.0)])
    crossing = np.stack([_line(22.0, -22.0, 0.0, 10.0)] * K)
    blind = make_planner("idm").act(obs)[0]
    aware = PredictionAwarePlanner()
    a = aware.act(_with_pred(obs, {0: crossing}))[0]
    assert blind > 0.0
    assert a < 0.0
    assert aware.last_risks[2.0] == 1.0 and aware.last_risks[-4.0] == 0.0
    # The same car predicted to turn away (stays 22 m to the right): no braking, the
    # acceleration rises towards IDM's at the jerk limit.
    away = np.stack([_line(22.0, -22.0, 10.0, 0.0)] * K)
    fresh = PredictionAwarePlanner()
    step = fresh.params.jerk_up_mps3 * fresh.params.dt_s
    assert fresh.act(_with_pred(obs, {0: away}))[0] == pytest.approx(min(blind, step))


@pytest.mark.parametrize("heading", AGENT_HEADINGS)
def test_every_agent_heading_brakes_for_a_crossing_car_and_not_for_one_turning_away(heading):
    obs = _obs(agents=[(22.0, -22.0, 0.0, 10.0)])
    params = PredictionPlannerParams(agent_heading=heading)
    crossing = np.stack([_line(22.0, -22.0, 0.0, 10.0)] * K)
    aware = PredictionAwarePlanner(params)
    assert aware.act(_with_pred(obs, {0: crossing}))[0] < 0.0
    assert aware.last_risks[2.0] == 1.0 and aware.last_risks[-4.0] == 0.0
    away = np.stack([_line(22.0, -22.0, 10.0, 0.0)] * K)
    fresh = PredictionAwarePlanner(params)
    assert fresh.act(_with_pred(obs, {0: away}))[0] > 0.0
    assert max(fresh.last_risks.values()) == 0.0


def test_prediction_planner_weighs_samples():
    obs = _obs(agents=[(22.0, -22.0, 0.0, 10.0)])
    both = np.stack([_line(22.0, -22.0, 0.0, 10.0), _line(22.0, -22.0, 10.0, 0.0)])
    aware = PredictionAwarePlanner()
    unlikely = aware.act(_with_pred(obs, {0: both}, weights={0: [0.05, 0.95]}))[0]
    aware = PredictionAwarePlanner()
    likely = aware.act(_with_pred(obs, {0: both}, weights={0: [0.5, 0.5]}))[0]
    assert unlikely > 0.0 and likely < 0.0
    assert aware.last_risks[2.0] == pytest.approx(0.5)


def test_prediction_planner_ignores_followers_and_needs_predictions():
    obs = _obs(agents=[(-8.0, 0.0, 15.0, 0.0)])  # a faster car behind in the lane
    follower = np.stack([_line(-8.0, 0.0, 15.0, 0.0)] * K)
    aware = PredictionAwarePlanner()
    a = aware.act(_with_pred(obs, {0: follower}))[0]
    step = aware.params.jerk_up_mps3 * aware.params.dt_s
    assert a == pytest.approx(min(IdmPlanner().act(obs)[0], step))
    with pytest.raises(KeyError, match="PredictionObservation"):
        PredictionAwarePlanner().act(obs)
    with pytest.raises(KeyError, match="known"):
        make_planner("yolo")


def test_curve_speed_slows_before_a_bend_only():
    p = PredictionPlannerParams()
    straight = _obs()
    assert curve_speed_accel(straight, 10.0, p) == math.inf
    # A quarter circle of radius 8 m starting 20 m ahead: curve speed
    # min(sqrt(2.5 * 8), 0.6 * 8) = 4.47 m/s; at 14 m/s the ego must slow now.
    s = np.arange(32) * 2.5
    ang = np.clip((s - 20.0) / 8.0, 0.0, math.pi / 2)
    x = np.where(s < 20.0, s, 20.0 + 8.0 * np.sin(ang))
    y = np.where(s < 20.0, 0.0, 8.0 * (1 - np.cos(ang)))
    x = np.where(s > 20.0 + 8.0 * math.pi / 2, 28.0, x)
    y = np.where(s > 20.0 + 8.0 * math.pi / 2, 8.0 + (s - 20.0 - 8.0 * math.pi / 2), y)
    bend = {**straight, "path": np.stack([x, y], 1).astype(np.float32)}
    allowed = math.sqrt(4.47**2 + 2 * p.curve_decel_mps2 * 20.0)
    assert curve_speed_accel(bend, 14.0, p) < 0.0
    assert curve_speed_accel(bend, 14.0, p) == pytest.approx(
        (allowed - 14.0) / p.curve_tau_s, abs=1.5
    )
    assert curve_speed_accel(bend, 3.0, p) == math.inf


def test_acc_is_calmer_than_idm_for_a_cut_in_at_equal_speed():
    p = IdmParams()
    # A car cuts in 4 m ahead at the ego's 10 m/s: IDM brakes hard, the ACC model mildly.
    assert idm_accel(10.0, 14.0, 4.0, 10.0, p) < -6.0
    assert -p.comfort_decel_mps2 - 0.1 <= acc_accel(10.0, 14.0, 4.0, 10.0, p) < 0.0
    # A standing obstacle close ahead: both brake hard.
    assert acc_accel(10.0, 14.0, 8.0, 0.0, p) < -5.0
    assert acc_accel(10.0, 14.0, None, 0.0, p) == idm_accel(10.0, 14.0, None, 0.0, p)


def test_prediction_planner_brakes_hard_only_for_an_imminent_conflict():
    # A car crossing 12 m ahead in 1 s: only emergency braking avoids it, at once.
    obs = _obs(agents=[(12.0, -10.0, 0.0, 10.0)])
    near = np.stack([_line(12.0, -10.0, 0.0, 10.0)] * K)
    aware = PredictionAwarePlanner()
    a = aware.act(_with_pred(obs, {0: near}))[0]
    assert a <= min(aware.params.emergency_accels_mps2[0], aware.params.accels_mps2[0])


def test_emergency_before_entry_stops_short_of_a_conflict_comfort_cannot_avoid():
    # A slow car (3 m/s) crosses the ego's lane 13 m ahead from about 1.2 s on: every
    # comfortable profile of the ego (10 m/s) meets it, none within the second; braking
    # at -6 m/s^2 at once stops the ego 8.3 m on, short of it and of the junction 10 m
    # ahead, which braking at -4 m/s^2 at the jerk limit (about 13 m) would enter.
    obs = _obs(agents=[(13.0, -6.0, 0.0, 3.0)])
    obs["ego"][5] = 10.0  # 10 m before the junction
    slow = np.stack([_line(13.0, -6.0, 0.0, 3.0)] * K)
    pred = _with_pred(obs, {0: slow})
    plain = PredictionAwarePlanner()
    a_plain = plain.act(pred)[0]
    assert min(plain.last_risks[a] for a in plain.params.accels_mps2) > plain.params.max_risk
    assert min(plain.last_soon_risks.values()) <= plain.params.max_risk  # not imminent
    assert a_plain > plain.params.emergency_accels_mps2[0]  # it brakes comfortably
    early = PredictionAwarePlanner(emergency_before_entry=True)
    assert early.act(pred)[0] == pytest.approx(early.params.emergency_accels_mps2[0])
    # nor where comfortable braking would still stop it before the junction, or inside it
    obs["ego"][5] = 30.0
    far = PredictionAwarePlanner(emergency_before_entry=True)
    assert far.act(_with_pred(obs, {0: slow}))[0] == pytest.approx(a_plain)
    obs["ego"][5] = -2.0
    inside = PredictionAwarePlanner(emergency_before_entry=True)
    assert inside.act(_with_pred(obs, {0: slow}))[0] == pytest.approx(a_plain)


def test_touch_tiebreak_inside_holds_an_ego_that_would_move_into_a_crossing_car():
    # The ego stands 2 m inside the junction. A car crosses its path from the left in
    # about 1.9 s, its near side 0.3 m ahead of the ego's nose: every profile comes within
    # the 0.5 m margin (all equally risky), and only those that move the ego on touch it.
    obs = _obs(speed=0.0)
    obs["ego"][5] = -2.0
    cross = np.stack([_line(3.45, 15.0, 0.0, -8.0)] * K)
    pred = _with_pred({**obs, "agents": _obs(agents=[(3.45, 15.0, 0.0, -8.0)])["agents"]},
                      {0: cross})  # fmt: skip
    plain = PredictionAwarePlanner(touch_tiebreak_inside=False)
    assert plain.act(pred)[0] > 0.0  # the faster of equally risky profiles: on into it
    assert min(plain.last_risks.values()) == 1.0
    assert plain.last_contact_risks[0.0] == 0.0 and plain.last_contact_risks[2.0] == 1.0
    held = PredictionAwarePlanner()  # the default
    assert held.act(pred)[0] <= 0.0


def test_prediction_planner_uses_every_weighted_sample():
    # K = 20 samples of one crossing car: 7 of them (weight 0.35 in all) cross the
    # ego's path, the other 13 turn away; the risk of driving on is their weight.
    k = 20
    obs = _obs(agents=[(22.0, -22.0, 0.0, 10.0)])
    futures = np.stack(
        [
            _line(22.0, -22.0, 0.0, 10.0) if i < 7 else _line(22.0, -22.0, 10.0, 0.0)
            for i in range(k)
        ]
    )
    xy = np.zeros((N, k, T, 2), np.float32)
    xy[0] = futures
    w = np.full((N, k), 1.0 / k, np.float32)
    w[0] = np.where(np.arange(k) < 7, 0.05, 0.65 / 13)
    pred = {
        **obs,
        "pred_xy": xy,
        "pred_valid": np.zeros((N, T), np.float32) + (np.arange(N) == 0)[:, None],
        "pred_weights": w,
        "pred_intention": np.full((N, 5), 0.2, np.float32),
        "pred_age_s": np.zeros(1, np.float32),
    }
    aware = PredictionAwarePlanner()
    a = aware.act(pred)[0]
    assert aware.last_risks[2.0] == pytest.approx(0.35, abs=1e-6)
    assert aware.last_risks[-4.0] == 0.0
    assert a < 0.0  # 0.35 > max_risk: it brakes


def test_box_bodies_pass_a_car_that_three_discs_brake_for():
    # A car standing in the next lane 32 m ahead, 3.1 m centre to centre beside the ego's
    # path: the rectangles stay 1.3 m apart, more than a 1 m margin; three discs of
    # radius hypot(L/6, W/2) = 1.17 m put them 0.76 m apart, within it, for the profiles
    # that reach the car within the horizon (+1 and +2 m/s^2).
    def standing(y):
        return _with_pred(
            _obs(agents=[(32.0, y, 0.0, 0.0)]), {0: np.stack([_line(32, y, 0, 0)] * K)}
        )

    assert PredictionPlannerParams().body == "boxes"
    boxes = make_planner("prediction", safety_margin_m=1.0)
    boxes.act(standing(3.1))
    assert boxes.last_risks[2.0] == 0.0
    discs = make_planner("prediction", body="discs", safety_margin_m=1.0)
    discs.act(standing(3.1))
    assert discs.last_risks[2.0] == 1.0 and discs.last_risks[0.0] == 0.0
    # 2.5 m centre to centre (0.7 m between the rectangles): within 1 m, not within 0.5 m
    boxes.act(standing(2.5))
    assert boxes.last_risks[2.0] == 1.0 and boxes.last_risks[0.0] == 0.0
    tight = make_planner("prediction", safety_margin_m=0.5)
    tight.act(standing(2.5))
    assert tight.last_risks[2.0] == 0.0
    with pytest.raises(ValueError, match="unknown body model 'capsules'.*boxes"):
        make_planner("prediction", body="capsules")
