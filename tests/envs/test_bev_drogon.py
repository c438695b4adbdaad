"""The BEV observation and the DROGON adapter on live frames."""

from __future__ import annotations

import numpy as np
import pytest

pytestmark = pytest.mark.sumo


def test_bev_observation(make_env):
    env = make_env(
        observation=("kinematics", "bev"), bev_size_px=64, bev_res_m=1.0, warmup_s=(20.0, 20.0)
    )
    obs, _ = env.reset(seed=1)
    bev = obs["bev"]
    assert bev.shape == (3, 64, 64) and bev.dtype == np.float32
    assert 0.0 <= bev.min() and bev.max() <= 1.0 and bev[2].max() > 0  # returns were drawn
    assert env.observation_space.contains(obs)


@pytest.mark.slow
def test_drogon_adapter_shapes_with_an_untrained_model(make_env):
    torch = pytest.importorskip("torch")
    from drogon.config import SMALL
    from drogon.model import Drogon
    from envs.drogon_adapter import DrogonEnvPredictor
    from envs.wrappers import PredictionObservation

    torch.set_num_threads(1)
    torch.manual_seed(0)
    pred = DrogonEnvPredictor(model=Drogon(SMALL.model))
    env = make_env(
        warmup_s=(20.0, 20.0), wrap=lambda e: PredictionObservation(e, pred, num_samples=3)
    )
    obs, _ = env.reset(seed=2)
    present = obs["agents"][:, 0] > 0
    assert present.any()
    assert obs["pred_xy"].shape[1:] == (3, 40, 2)
    assert (obs["pred_valid"][present].sum(1) == 40).all()
    np.testing.assert_allclose(obs["pred_weights"][present].sum(1), 1.0, rtol=1e-5)
    np.testing.assert_allclose(obs["pred_intention"][present].sum(1), 1.0, rtol=1e-5)


def test_renderer_reuses_a_frame_only_for_the_same_local_frame(make_env):
    from envs.bev import BevRenderer
    from scenarios.scene import StaticScene
    from sim.conventions import BevGrid, invert_se2, se2

    env = make_env(warmup_s=(20.0, 20.0))
    env.reset(seed=3)
    scene = StaticScene.load(env.unwrapped.files.static_scene)
    fresh = BevRenderer(scene, BevGrid(48, 1.0), "analytic")
    shared = BevRenderer(scene, BevGrid(48, 1.0), "analytic")
    a, b = invert_se2(se2(-15.0, 2.0, 0.4)), invert_se2(se2(10.0, -5.0, -1.2))
    pose = (-15.0, 2.0, 0.4)
    first = shared.static_map(a, pose)
    other = shared.static_map(b, pose)
    again = shared.static_map(a, pose)
    np.testing.assert_array_equal(first, again)
    np.testing.assert_array_equal(first, fresh.static_map(a, pose))
    assert not np.array_equal(first, other)  # a new frame is not served from the cache
