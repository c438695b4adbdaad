from __future__ import annotations

import math

import pytest
import torch

from drogon import losses


def _peaked(s: int, r: int, c: int) -> torch.Tensor:
    logits = torch.full((1, 1, s, s), -20.0)
    logits[0, 0, r, c] = 0.0
    return logits


def test_penetration_off_road_is_one_on_road_zero():
    logits = torch.randn(2, 3, 8, 8)
    off = torch.ones(2, 8, 8)
    on = torch.zeros(2, 8, 8)
    torch.testing.assert_close(losses.penetration_penalty(logits, off), torch.ones(2))
    torch.testing.assert_close(losses.penetration_penalty(logits, on), torch.zeros(2))


def test_penetration_counts_only_the_thresholded_mass():
    # one heatmap: peak on road, a faint tail (below epsilon_B of the peak) off road
    logits = torch.full((1, 1, 4, 4), -30.0)
    logits[0, 0, 0, 0] = 0.0
    logits[0, 0, 3, 3] = math.log(0.02)  # 2% of the peak < epsilon_B = 10%
    d = torch.zeros(1, 4, 4)
    d[0, 3, 3] = 1.0
    assert float(losses.penetration_penalty(logits, d)) == pytest.approx(0.0, abs=1e-3)
    # two equal peaks, one off road: half the thresholded mass is off road
    logits[0, 0, 3, 3] = 0.0
    assert float(losses.penetration_penalty(logits, d)) == pytest.approx(0.5, abs=1e-3)


def test_velocity_range_error_values():
    e = losses.velocity_range_error
    t = torch.tensor
    assert float(e(t(1.0), t(1.5), t(2.0))) == 0.0  # inside the range
    assert float(e(t(1.0), t(0.25), t(2.0))) == 0.75  # below min
    assert float(e(t(2.0), t(3.5), t(1.0))) == 1.5  # above max
    assert float(e(t(1.0), t(1.0), t(1.0))) == 0.0


def test_inconsistency_of_constant_speed_is_zero_and_of_a_jump_is_known():
    dt = 0.5
    last = torch.zeros(1, 2)
    xy = torch.tensor([[[1.0, 0.0], [2.0, 0.0], [3.0, 0.0], [4.0, 0.0]]])  # 2 m/s
    assert float(losses.inconsistency_penalty(xy, last, torch.tensor([2.0]), dt)) == pytest.approx(
        0.0, abs=1e-4
    )
    # speeds v0=2, v1=2, v2=6, v3=2, v4=2 : E(2,2,6)=0, E(2,6,2)=4, E(6,2,2)=0 -> mean 4/3
    xy = torch.tensor([[[1.0, 0.0], [4.0, 0.0], [5.0, 0.0], [6.0, 0.0]]])
    val = losses.inconsistency_penalty(xy, last, torch.tensor([2.0]), dt)
    assert float(val) == pytest.approx(4.0 / 3.0, abs=1e-3)


def test_dispersion_of_constant_errors_is_zero_and_known_otherwise():
    gt = torch.zeros(1, 4, 2)
    pred = torch.tensor([[[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]]])
    valid = torch.ones(1, 4, dtype=torch.bool)
    assert float(losses.dispersion_penalty(pred, gt, valid)) == pytest.approx(0.0, abs=1e-6)
    pred = torch.tensor([[[1.0, 0.0], [3.0, 0.0], [0.0, 0.0], [9.0, 0.0]]])  # d = 1, 3, 0, 9
    valid = torch.tensor([[True, True, True, False]])  # d over valid = 1, 3, 0 -> var 14/9
    assert float(losses.dispersion_penalty(pred, gt, valid)) == pytest.approx(14 / 9, abs=1e-4)


def test_reconstruction_is_zero_for_a_perfect_heatmap():
    target = torch.softmax(torch.randn(2, 3, 6 * 6), -1).reshape(2, 3, 6, 6)
    valid = torch.ones(2, 3, dtype=torch.bool)
    rec = losses.heatmap_reconstruction(torch.log(target), target, valid)
    torch.testing.assert_close(rec, torch.zeros(2), atol=1e-5, rtol=0)
    worse = losses.heatmap_reconstruction(torch.zeros(2, 3, 6, 6), target, valid)
    assert bool((worse > 0.01).all())


def test_kl_standard_normal():
    z = torch.zeros(3, 4)
    torch.testing.assert_close(losses.kl_standard_normal(z, z), torch.zeros(3))
    mu = torch.ones(1, 2)
    assert float(losses.kl_standard_normal(mu, torch.zeros(1, 2))) == pytest.approx(1.0)
