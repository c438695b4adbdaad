from __future__ import annotations

from collections import Counter

import pytest

from drogon.splits import split_indices, split_of


def test_split_is_a_pure_function_of_name_and_seed():
    names = [f"town-{i}" for i in range(2000)]
    first = [split_of(n, 0) for n in names]
    assert first == [split_of(n, 0) for n in names]
    share = Counter(first)
    assert 0.77 < share["train"] / 2000 < 0.83 and 0.07 < share["test"] / 2000 < 0.13
    assert first != [split_of(n, 1) for n in names]
    assert split_of("x", 0, (0.0, 0.0, 1.0)) == "test"
    with pytest.raises(ValueError, match="fractions"):
        split_of("x", 0, (0.5, 0.5, 0.5))


def test_samples_of_one_scenario_share_a_split(scenes):
    class Data(list):
        pass

    data = Data(scenes * 3)
    parts = split_indices(data, seed=0, fractions=(0.5, 0.25, 0.25))
    where = {}
    for split, idx in parts.items():
        for i in idx:
            name = data[i].meta["scenario"]
            assert where.setdefault(name, split) == split
    assert sorted(i for idx in parts.values() for i in idx) == list(range(len(data)))
