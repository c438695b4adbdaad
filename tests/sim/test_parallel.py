"""Seeds, worker threads and folder payloads shared by generation and the suite."""

from __future__ import annotations

import hashlib
import os

import numpy as np
import pytest

from sim.parallel import (
    THREAD_VARS,
    episode_seed,
    folder_bytes,
    keyed_seed,
    single_threaded_children,
    unpack_folder,
)


def test_seeds_are_the_published_ones():
    # Dataset episodes: SeedSequence([seed, episode]), top bit dropped.
    assert episode_seed(0, 0) == int(np.random.SeedSequence([0, 0]).generate_state(1)[0] >> 1)
    assert episode_seed(2, 1) != episode_seed(2, 2) != episode_seed(3, 1)
    # Suite episodes: sha256 of "seed/scenario/episode", as the suite always seeded them.
    h = hashlib.sha256(b"7/t-junction/3").digest()
    assert keyed_seed(7, "t-junction", 3) == int.from_bytes(h[:4], "little") & 0x7FFFFFFF
    from envs.suite import episode_seed as suite_seed

    assert suite_seed(7, "t-junction", 3) == keyed_seed(7, "t-junction", 3)
    assert 0 <= keyed_seed("x") < 2**31


def test_single_threaded_children_restores_the_environment(monkeypatch):
    monkeypatch.setenv("OMP_NUM_THREADS", "4")
    monkeypatch.delenv("MKL_NUM_THREADS", raising=False)
    with single_threaded_children():
        assert all(os.environ[k] == "1" for k in THREAD_VARS)
    assert os.environ["OMP_NUM_THREADS"] == "4" and "MKL_NUM_THREADS" not in os.environ


def test_folder_payload_round_trip_and_no_escape(tmp_path):
    src = tmp_path / "src"
    (src / "sub").mkdir(parents=True)
    (src / "a.xml").write_bytes(b"<a/>")
    (src / "sub" / "b.json").write_bytes(b"{}")
    blob = folder_bytes(src)
    assert sorted(blob) == ["a.xml", "sub/b.json"]
    dst = unpack_folder(blob, tmp_path / "dst")
    assert folder_bytes(dst) == blob
    with pytest.raises(ValueError, match="outside"):
        unpack_folder({"../evil": b"x"}, tmp_path / "d2")
    assert not (tmp_path / "evil").exists()
