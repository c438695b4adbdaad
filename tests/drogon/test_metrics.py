from __future__ import annotations

import numpy as np
import pytest

from drogon.metrics import (
    METRICS,
    TrajectoryAccumulator,
    average_precision,
    get_metric,
    intention_accuracy,
    intention_map,
)


def _straight(n_frames: int, offset: float) -> np.ndarray:
    xy = np.zeros((n_frames, 2))
    xy[:, 1] = offset
    return xy


def test_ade_fde_at_horizons_known_values():
    t = 40
    gt = np.zeros((1, t, 2))
    pred = np.zeros((1, t, 2))
    pred[0, :, 0] = np.arange(1, t + 1) * 0.1  # error grows 0.1 m per frame
    acc = TrajectoryAccumulator(0.1)
    acc.add(pred, gt, np.ones((1, t), bool))
    r = acc.result()
    # ADE@1s = mean(0.1..1.0) = 0.55, FDE@1s = 1.0 ; ADE@4s = mean(0.1..4.0) = 2.05
    assert r["ade_m"]["1.0"] == pytest.approx(0.55)
    assert r["fde_m"]["1.0"] == pytest.approx(1.0)
    assert r["ade_m"]["4.0"] == pytest.approx(2.05)
    assert r["fde_m"]["4.0"] == pytest.approx(4.0)
    assert r["num_agents"] == {"1.0": 1, "2.0": 1, "3.0": 1, "4.0": 1}


def test_best_of_k_by_full_horizon_ade_and_valid_masks():
    t = 40
    gt = np.zeros((2, t, 2))
    k0 = np.stack([_straight(t, 1.0), _straight(t, 3.0)])  # agent errors 1 and 3
    k1 = np.stack([_straight(t, 2.0), _straight(t, 0.5)])
    pred = np.stack([k0, k1], axis=1)  # (2, 2, T, 2)
    valid = np.ones((2, t), bool)
    valid[1, 30:] = False  # agent 1 does not count at 4 s, only up to 3 s
    acc = TrajectoryAccumulator(0.1)
    acc.add(pred, gt, valid)
    r = acc.result()
    assert r["ade_m"]["3.0"] == pytest.approx((1.0 + 0.5) / 2)
    assert r["ade_m"]["4.0"] == pytest.approx(1.0)
    assert r["num_agents"]["4.0"] == 1 and r["num_agents"]["3.0"] == 2


def test_intention_metrics_known_values():
    probs = np.array([[0.9, 0.1], [0.4, 0.6], [0.7, 0.3], [0.2, 0.8]])
    labels = np.array([0, 0, 1, -1])
    assert intention_accuracy(probs, labels) == pytest.approx(1 / 3)
    # class 0 scores [.9,.4,.7], positives [1,1,0]: ranks .9(+) .7(-) .4(+) -> AP=(1 + 2/3)/2
    assert average_precision(probs[:3, 0], labels[:3] == 0) == pytest.approx(5 / 6)
    # class 1 scores [.1,.6,.3], positive only the third: ranks .6(-) .3(+) -> AP = 1/2
    assert intention_map(probs, labels) == pytest.approx((5 / 6 + 1 / 2) / 2)
    assert np.isnan(intention_accuracy(probs, np.full(4, -1)))


def test_metric_registry():
    assert set(METRICS) >= {"ade", "fde", "intention_accuracy", "intention_map"}
    with pytest.raises(ValueError, match="known"):
        get_metric("rmse")
