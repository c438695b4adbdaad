"""Runner + recorder on a real SUMO run: plausibility, determinism, the libsumo guard."""

from __future__ import annotations

import numpy as np
import pytest

from scenarios.build import build
from scenarios.presets import get_preset
from sim.conventions import DT_S, MAX_SPEED_MPS, AgentClass, wrap_angle
from sim.recorder import RecordConfig, record_episode
from sim.runner import SimulationAlreadyRunning, SumoSimulation

pytestmark = pytest.mark.sumo


@pytest.fixture(scope="module")
def urban(tmp_path_factory):
    return build(get_preset("urban-4way-signal"), tmp_path_factory.mktemp("scen") / "urban")


@pytest.fixture(scope="module")
def episode(urban):
    return record_episode(urban, seed=3, config=RecordConfig(warmup_s=20.0, duration_s=40.0))


def test_tracks_are_physically_plausible(episode):
    tracks, _ = episode
    assert tracks.num_frames == 400
    np.testing.assert_allclose(np.diff(tracks.t_s), DT_S, atol=1e-9)
    both = tracks.valid[:, 1:] & tracks.valid[:, :-1]
    step = np.linalg.norm(np.diff(tracks.xyz_m[..., :2], axis=1), axis=-1)  # (A, T-1)
    vmax = np.array([MAX_SPEED_MPS[AgentClass(c)] for c in tracks.agent_class])
    assert both.sum() > 1000
    assert (step[both] <= (vmax[:, None] * DT_S * 1.01).repeat(both.shape[1], 1)[both]).all()
    # Heading consistent with motion for vehicles moving > 3 m/s.
    vehicles = tracks.agent_class != int(AgentClass.PEDESTRIAN)
    moving = both & vehicles[:, None] & (tracks.speed_mps[:, 1:] > 3.0) & (step > 0.3)
    d = np.diff(tracks.xyz_m[..., :2], axis=1)
    motion_yaw = np.arctan2(d[..., 1], d[..., 0])
    err = np.abs(wrap_angle(motion_yaw - tracks.yaw_rad[:, 1:]))[moving]
    assert moving.sum() > 500
    assert np.percentile(err, 99) < np.deg2rad(15)
    # Speed agrees with displacement.
    np.testing.assert_allclose(
        step[moving] / DT_S, tracks.speed_mps[:, 1:][moving], rtol=0.25, atol=0.5
    )


def test_labels_and_egos(episode):
    tracks, _ = episode
    assert tracks.is_ego.sum() == 4
    vehicles = tracks.agent_class != int(AgentClass.PEDESTRIAN)
    assert (tracks.dest_zone[vehicles] >= 1).all()
    zones = np.unique(tracks.zone[tracks.valid])
    assert set(zones.tolist()) >= {0, 1, 2, 3, 4}
    # Invalid entries are zero, never NaN.
    assert np.isfinite(tracks.xyz_m).all() and (tracks.xyz_m[~tracks.valid] == 0).all()


def test_same_seed_same_tracks(urban, episode):
    again, _ = record_episode(urban, seed=3, config=RecordConfig(warmup_s=20.0, duration_s=40.0))
    tracks, _ = episode
    assert again.agent_ids == tracks.agent_ids
    np.testing.assert_array_equal(again.xyz_m, tracks.xyz_m)
    other, _ = record_episode(urban, seed=4, config=RecordConfig(warmup_s=20.0, duration_s=40.0))
    assert other.agent_ids != tracks.agent_ids or not np.array_equal(other.xyz_m, tracks.xyz_m)


def test_second_libsumo_simulation_is_refused(urban):
    with SumoSimulation(urban.sumocfg, seed=0) as sim:
        sim.step()
        with pytest.raises(SimulationAlreadyRunning, match="one simulation per process"):
            SumoSimulation(urban.sumocfg, seed=1).start()
    # After closing, a new one may start; close twice is fine.
    s = SumoSimulation(urban.sumocfg, seed=1).start()
    s.close()
    s.close()


def test_missing_config_is_a_clear_error(tmp_path):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        SumoSimulation(tmp_path / "nope.sumocfg").start()
