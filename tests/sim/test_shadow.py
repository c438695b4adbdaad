"""The shadow simulation: look-aheads from saved states in a child process."""

from __future__ import annotations

import numpy as np
import pytest

from scenarios.build import build
from scenarios.presets import get_preset
from sim.runner import SumoError, SumoSimulation
from sim.shadow import ShadowSimulation

pytestmark = pytest.mark.sumo


@pytest.fixture(scope="module")
def urban(tmp_path_factory):
    return build(get_preset("urban-4way-signal"), tmp_path_factory.mktemp("scen") / "urban")


def _frames(sim: SumoSimulation, steps: int) -> dict:
    out = {}
    for t in range(steps):
        f = sim.step()
        for k, vid in enumerate(f.ids):
            out[(vid, t)] = f.xyz_m[k, :2].copy()
    return out


def test_saving_states_for_the_shadow_changes_nothing(urban, tmp_path):
    """The simulation that saves its state every half second runs on exactly as one that
    does not, while the shadow's look-aheads follow it (SUMO's random streams are not
    restored by loadState, so a look-ahead is one draw: close, not equal)."""
    with SumoSimulation(urban.sumocfg, seed=3) as sim:
        for _ in range(200):
            sim.step()
        truth = _frames(sim, 120)
    shadow = ShadowSimulation(urban.sumocfg, seed=3)
    try:
        with SumoSimulation(urban.sumocfg, seed=3) as sim:
            for _ in range(200):
                sim.step()
            got, errors = {}, []
            for t in range(120):
                if t % 5 == 0 and t <= 80:
                    sim.save_state(tmp_path / "s.xml")
                    ids = list(sim.known_agents())
                    xy, seen = shadow.look_ahead(tmp_path / "s.xml", ids, 40)
                    assert xy.shape == (len(ids), 40, 2) and seen.shape == (len(ids), 40)
                    assert seen[:, 0].mean() > 0.7
                    for i, vid in enumerate(ids):
                        for s in np.flatnonzero(seen[i]):
                            if (vid, t + s) in truth:
                                errors.append(np.linalg.norm(xy[i, s] - truth[(vid, t + s)]))
                f = sim.step()
                for k, vid in enumerate(f.ids):
                    got[(vid, t)] = f.xyz_m[k, :2].copy()
        assert got.keys() == truth.keys()
        assert all(np.array_equal(got[k], truth[k]) for k in truth)
        assert shadow.calls == 17 and len(errors) > 1000
        assert np.median(errors) < 0.5
    finally:
        shadow.close()
    assert not shadow.running


def test_a_missing_state_is_named_and_the_shadow_goes_on(urban, tmp_path):
    shadow = ShadowSimulation(urban.sumocfg, seed=0)
    try:
        with pytest.raises(SumoError, match="look-ahead failed"):
            shadow.look_ahead(tmp_path / "nowhere.xml", ["x"], 3)
        assert shadow.running
        with SumoSimulation(urban.sumocfg, seed=0) as sim:
            for _ in range(50):
                sim.step()
            sim.save_state(tmp_path / "s.xml")
            ids = list(sim.known_agents())
        xy, seen = shadow.look_ahead(tmp_path / "s.xml", ids + ["not-an-agent"], 3)
        assert seen[:-1].any() and not seen[-1].any() and (xy[-1] == 0).all()
    finally:
        shadow.close()


def test_a_shadow_that_died_is_started_again(urban, tmp_path):
    shadow = ShadowSimulation(urban.sumocfg, seed=0)
    try:
        with SumoSimulation(urban.sumocfg, seed=0) as sim:
            for _ in range(50):
                sim.step()
            sim.save_state(tmp_path / "s.xml")
            ids = list(sim.known_agents())
        shadow.look_ahead(tmp_path / "s.xml", ids, 2)
        first = shadow._proc
        first.kill()
        first.wait()
        assert not shadow.running
        _, seen = shadow.look_ahead(tmp_path / "s.xml", ids, 2)  # a new child
        assert seen.any() and shadow._proc is not first and shadow.running
    finally:
        shadow.close()


def test_a_scenario_that_does_not_start_is_named(tmp_path):
    bad = tmp_path / "bad.sumocfg"
    bad.write_text(
        "<configuration><input><net-file value='missing.net.xml'/></input></configuration>"
    )
    shadow = ShadowSimulation(bad)
    with pytest.raises(SumoError, match="did not start"):
        shadow.look_ahead(tmp_path / "s.xml", [], 1)
    assert not shadow.running


def test_a_restart_makes_look_aheads_independent_of_the_past(urban, tmp_path):
    """``loadState`` leaves SUMO's random streams where the last look-ahead left them; a
    look-ahead after ``restart_seed`` is the same whatever the child did before."""
    with SumoSimulation(urban.sumocfg, seed=1) as sim:
        for _ in range(150):
            sim.step()
        sim.save_state(tmp_path / "a.xml")
        ids = list(sim.known_agents())
        for _ in range(30):
            sim.step()
        sim.save_state(tmp_path / "b.xml")
    shadow = ShadowSimulation(urban.sumocfg, seed=1)
    try:
        first = shadow.look_ahead(tmp_path / "a.xml", ids, 40, restart_seed=7)
        again = shadow.look_ahead(tmp_path / "a.xml", ids, 40)  # streams moved on
        for _ in range(3):
            shadow.look_ahead(tmp_path / "b.xml", ids, 40)
        fresh = shadow.look_ahead(tmp_path / "a.xml", ids, 40, restart_seed=7)
        np.testing.assert_array_equal(first[1], fresh[1])
        np.testing.assert_array_equal(first[0], fresh[0])
        assert first[1].any() and not np.array_equal(first[0], again[0])
    finally:
        shadow.close()
