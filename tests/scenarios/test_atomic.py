"""The one atomic-write helper."""

from __future__ import annotations

import os
import stat

import pytest

from scenarios.atomic import TMP_SUFFIX, atomic_path, atomic_write_bytes, atomic_write_text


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
