from __future__ import annotations

import numpy as np
import pytest

from drogon.samples import CachedSamples, NpzSceneDataset, load_samples, write_npz_dataset


def test_npz_round_trip_and_dispatch(tmp_path, scenes):
    root = write_npz_dataset(tmp_path / "d", scenes[:3])
    data = load_samples(root)
    assert isinstance(data, NpzSceneDataset) and len(data) == 3
    np.testing.assert_array_equal(data[1].bev, scenes[1].bev)
    np.testing.assert_array_equal(data[1].zone, scenes[1].zone)
    assert data[2].meta == scenes[2].meta
    assert data.scenario_of(0) == scenes[0].meta["scenario"]
    with pytest.raises(FileNotFoundError, match="does not exist"):
        load_samples(tmp_path / "nope")
    (tmp_path / "empty").mkdir()
    with pytest.raises(FileNotFoundError, match="holds no samples"):
        load_samples(tmp_path / "empty")
    with pytest.raises(ValueError, match="unknown data source"):
        load_samples("bogus:somewhere")


def test_cache_reads_once_and_keeps_values_to_1_255(scenes):
    class Counting(list):
        reads = 0

        def __getitem__(self, i):
            Counting.reads += 1
            return list.__getitem__(self, i)

    base = Counting(scenes[:2])
    cache = CachedSamples(base)
    a, b = cache[1], cache[1]
    assert Counting.reads == 1
    np.testing.assert_allclose(a.bev, scenes[1].bev, atol=0.5 / 255 + 1e-7)
    np.testing.assert_array_equal(a.bev, b.bev)
    np.testing.assert_array_equal(a.future_xy_m, scenes[1].future_xy_m)
    np.testing.assert_array_equal(a.nondrivable, scenes[1].nondrivable)  # {0, 1} is exact
