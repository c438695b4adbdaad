"""The one atomic-write helper."""

from __future__ import annotations

import os
import stat

import pytest

from scenarios.atomic import (
    TMP_SUFFIX,
    atomic_open,
    atomic_path,
    atomic_write_bytes,
    atomic_write_text,
    leftover_tmp_files,
)


def test_write_replaces_whole_file_with_normal_permissions(tmp_path):
    p = tmp_path / "a.json"
    p.write_text("old")
    atomic_write_text(p, "new ünïcode")
    assert p.read_text(encoding="utf-8") == "new ünïcode"
    umask = os.umask(0)
    os.umask(umask)
    assert stat.S_IMODE(p.stat().st_mode) == 0o666 & ~umask
    atomic_write_bytes(p, b"\x00\x01")
    assert p.read_bytes() == b"\x00\x01"
    assert sorted(x.name for x in tmp_path.iterdir()) == ["a.json"]


def test_an_error_leaves_the_old_file_and_no_temporary(tmp_path):
    p = tmp_path / "shard.h5"
    p.write_bytes(b"old")
    with pytest.raises(RuntimeError, match="half-way"):
        with atomic_path(p) as tmp:
            assert tmp.parent == tmp_path and tmp.name.startswith("shard.h5.")
            assert tmp.name.endswith(TMP_SUFFIX)
            tmp.write_bytes(b"partial")
            raise RuntimeError("disk full half-way")
    assert p.read_bytes() == b"old"
    assert sorted(x.name for x in tmp_path.iterdir()) == ["shard.h5"]


def test_fsync_failure_keeps_the_old_file(tmp_path, monkeypatch):
    p = tmp_path / "x.txt"
    p.write_text("keep")

    def enospc(*_a, **_k):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "fsync", enospc)
    with pytest.raises(OSError, match="No space"):
        atomic_write_text(p, "lost")
    assert p.read_text() == "keep"
    assert [x.name for x in tmp_path.iterdir()] == ["x.txt"]


def test_atomic_open_writes_through_a_file_object(tmp_path):
    p = tmp_path / "s.npz"
    with atomic_open(p) as f:
        f.write(b"PK")
        assert not p.exists()
    assert p.read_bytes() == b"PK"
    with atomic_open(tmp_path / "r.json", "w") as f:
        f.write("ü")
    assert (tmp_path / "r.json").read_text(encoding="utf-8") == "ü"
    with pytest.raises(ValueError, match="mode"):
        with atomic_open(p, "ab"):
            pass
    assert sorted(x.name for x in tmp_path.iterdir()) == ["r.json", "s.npz"]


def test_leftover_tmp_files_finds_only_the_destinations_temporaries(tmp_path):
    p = tmp_path / "ep_[1].h5"  # glob characters in the name are taken literally
    mine = tmp_path / f"ep_[1].h5.abc123{TMP_SUFFIX}"
    other = tmp_path / f"ep_[2].h5.abc123{TMP_SUFFIX}"
    for x in (p, mine, other, tmp_path / "ep_[1].h5.json"):
        x.write_bytes(b"")
    assert leftover_tmp_files(p) == [mine]
