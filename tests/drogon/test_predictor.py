from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from drogon.checkpoint import save_model
from drogon.model import Drogon
from drogon.predictor import (
    PREDICTORS,
    ConstVelPredictor,
    DrogonPredictor,
    Prediction,
    Predictor,
    make_predictor,
)
from sim.conventions import se2

torch.set_num_threads(1)


def test_const_vel_extrapolates_the_last_step(scene_factory):
    s = scene_factory(3)
    n, tau = s.past_valid.shape
    past = np.zeros((n, tau, 2), np.float32)
    past[:, :, 0] = np.arange(tau) * 0.5  # 5 m/s along x
    pv = np.ones((n, tau), bool)
    pv[1, -1] = False  # agent 1 not observed at t0 -> invalid
    pv[2, -2] = False  # agent 2: gap, velocity from frames tau-3 and tau-1
    s = dataclasses.replace(s, past_xy_m=past, past_valid=pv)
    p = ConstVelPredictor(delta=40).predict(s, k=3)
    assert p.trajectories_m.shape == (n, 3, 40, 2)
    np.testing.assert_allclose(
        p.trajectories_m[0, 0, :, 0], 4.5 + 0.5 * np.arange(1, 41), atol=1e-5
    )
    np.testing.assert_allclose(p.trajectories_m[2, 2, -1], [4.5 + 20.0, 0.0], atol=1e-5)
    assert p.valid.tolist()[:3] == [True, False, True]
    assert not p.trajectories_m[1].any()
    np.testing.assert_allclose(p.weights.sum(-1), 1.0)
    assert isinstance(ConstVelPredictor(), Predictor)


def test_registry_and_unknown_names():
    assert set(PREDICTORS) >= {"drogon", "const-vel"}
    with pytest.raises(ValueError, match="known: \\['const-vel', 'drogon'"):
        make_predictor("oracle2")
    with pytest.raises(ValueError, match="checkpoint"):
        make_predictor("drogon")
    assert isinstance(make_predictor("const-vel", delta=10), ConstVelPredictor)


def test_to_world():
    traj = np.zeros((1, 1, 2, 2), np.float32)
    traj[0, 0, 1] = [1.0, 0.0]
    p = Prediction(traj, np.ones((1, 1), np.float32), np.ones((1, 5)) / 5, np.array([True]))
    w = p.to_world(se2(10.0, 0.0, np.pi / 2))
    np.testing.assert_allclose(w.trajectories_m[0, 0, 1], [10.0, 1.0], atol=1e-6)


def test_drogon_predictor_from_checkpoint(tmp_path, scene_factory):
    torch.manual_seed(0)
    from drogon.config import make_config

    model = Drogon(make_config("small").model)
    path = save_model(tmp_path / "model.safetensors", model, {"step": 0})
    pred = DrogonPredictor.from_checkpoint(tmp_path, mode="prob")
    s = scene_factory(5)
    pv = s.past_valid.copy()
    pv[1, -1] = False
    # history only: no future frames
    hist = dataclasses.replace(
        s,
        past_valid=pv,
        future_xy_m=np.zeros((s.num_agents, 0, 2), np.float32),
        future_valid=np.zeros((s.num_agents, 0), bool),
    )
    p = pred.predict(hist, k=20)
    n = s.num_agents
    assert p.trajectories_m.shape == (n, 20, 40, 2) and p.intention.shape == (n, 5)
    assert p.valid[1] == False and p.valid[0] == True  # noqa: E712
    np.testing.assert_allclose(p.weights.sum(-1), 1.0, atol=1e-5)
    np.testing.assert_allclose(p.intention.sum(-1), 1.0, atol=1e-5)
    again = DrogonPredictor.from_checkpoint(path, mode="prob").predict(hist, k=20)
    np.testing.assert_array_equal(p.trajectories_m, again.trajectories_m)  # seeded z
    short = dataclasses.replace(s, past_xy_m=s.past_xy_m[:, :5], past_valid=s.past_valid[:, :5])
    with pytest.raises(ValueError, match="tau=10"):
        pred.predict(short)
    # the latent scale reaches the model: other samples, the same weights; a bad one refused
    wide = DrogonPredictor.from_checkpoint(path, mode="prob", latent_scale=3.0).predict(hist, 20)
    assert not np.allclose(wide.trajectories_m, p.trajectories_m)
    np.testing.assert_array_equal(wide.weights, p.weights)
    with pytest.raises(ValueError, match="latent scale must be a positive number, got 0"):
        DrogonPredictor.from_checkpoint(path, latent_scale=0)
