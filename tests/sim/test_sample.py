"""SceneSample field lists and agent selection."""

from __future__ import annotations

import dataclasses

import numpy as np

from sim.sample import ARRAY_FIELDS, PER_AGENT_FIELDS, SceneSample


def _sample(n: int = 3, tau: int = 4, delta: int = 6) -> SceneSample:
    rng = np.random.default_rng(0)
    return SceneSample(
        bev=rng.random((tau, 3, 8, 8), dtype=np.float32),
        static_map=np.zeros((1, 8, 8), np.float32),
        nondrivable=np.ones((1, 8, 8), np.float32),
        past_xy_m=rng.random((n, tau, 2), dtype=np.float32),
        past_valid=np.ones((n, tau), bool),
        future_xy_m=rng.random((n, delta, 2), dtype=np.float32),
        future_valid=np.ones((n, delta), bool),
        zone=np.arange(n),
        dest_zone=np.arange(n) + 10,
        agent_class=np.arange(n) + 20,
        world_from_local=np.eye(3),
        meta={"scenario": "x"},
    )


def test_field_lists_match_the_dataclass():
    names = [f.name for f in dataclasses.fields(SceneSample)]
    assert list(ARRAY_FIELDS) == [n for n in names if n != "meta"]
    assert set(PER_AGENT_FIELDS) < set(ARRAY_FIELDS)


def test_select_agents_keeps_the_scene_and_picks_rows():
    s = _sample()
    one = s.select_agents(slice(1, 2))
    assert one.num_agents == 1 and one.zone.tolist() == [1] and one.agent_class.tolist() == [21]
    np.testing.assert_array_equal(one.future_xy_m[0], s.future_xy_m[1])
    assert one.bev is s.bev and one.meta == s.meta  # scene-level fields are shared, not copied
    two = s.select_agents(np.array([True, False, True]))
    assert two.dest_zone.tolist() == [10, 12] and two.past_xy_m.shape == (2, 4, 2)
