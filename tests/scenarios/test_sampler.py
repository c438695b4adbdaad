"""The seeded spec sampler."""

from __future__ import annotations

import pytest

from scenarios.build import build
from scenarios.sampler import sample_specs, sample_specs_with_rejects
from scenarios.spec import CONTROL_KINDS, ScenarioSpec


def test_deterministic_per_seed():
    a = sample_specs(12, seed=5)
    b = sample_specs(12, seed=5)
    assert a == b
    assert [s.to_dict() for s in a] == [s.to_dict() for s in b]
    assert sample_specs(12, seed=6) != a
    # A prefix of a longer list is the shorter list.
    assert sample_specs(20, seed=5)[:12] == a
    assert [s.name for s in a[:3]] == ["random-0000", "random-0001", "random-0002"]


def test_covers_the_space():
    specs = sample_specs(150, seed=0)
    assert {s.control.kind for s in specs} == set(CONTROL_KINDS)
    assert {len(s.arms) for s in specs} == {3, 4}
    assert any(any(a.left_turn_lanes for a in s.arms) for s in specs)
    assert any(s.demand.pedestrians_per_h > 0 for s in specs)
    assert len({s.seed for s in specs}) == 150
    for s in specs[:20]:
        assert ScenarioSpec.from_dict(s.to_dict()) == s


def test_rejects_are_named():
    specs, rejected = sample_specs_with_rejects(300, seed=1)
    assert len(specs) == 300
    assert len(rejected) == 6  # strongly skewed draws whose arms come too close
    assert sum(s is None for s in specs) == len(rejected)
    for r in rejected:
        assert specs[r.index] is None and "deg apart" in r.reason


@pytest.mark.sumo
def test_sampled_specs_build(tmp_path):
    for s in sample_specs(3, seed=11):
        files = build(s, tmp_path / s.name)
        assert files.name == s.name
