from __future__ import annotations

from pathlib import Path

import pytest

from drogon.data.sources import (
    SOURCES,
    UnknownSourceError,
    load_source,
    parse_source,
    register_source,
    source_loader,
)


def test_source_registry(tmp_path: Path) -> None:
    d = tmp_path / "scene" / "test"
    d.mkdir(parents=True)
    rows = [f"{10 * f} {p} {0.1 * f + p} 0" for f in range(20) for p in (1, 2)]
    (d / "f.txt").write_text("\n".join(rows) + "\n")
    ds = load_source(f"ethucy:{tmp_path}", scene="scene", split="test")
    assert len(ds) == 1 and ds[0].num_agents == 2
    assert parse_source("HID:/a/b") == ("hid", "/a/b")
    assert parse_source("interaction:C:/x.csv") == ("interaction", "C:/x.csv")
    with pytest.raises(UnknownSourceError, match=r"unknown data source 'nus'.*known: \['ethucy'"):
        parse_source("nus:/x")
    with pytest.raises(UnknownSourceError, match="no source prefix"):
        parse_source("/just/a/path")
    with pytest.raises(UnknownSourceError, match="no source prefix"):
        parse_source("C:\\data\\eth")  # a drive letter is not a kind
    with pytest.raises(UnknownSourceError, match="no path"):
        parse_source("ethucy:")


def test_every_registered_loader_imports_and_register_source() -> None:
    for kind in SOURCES:
        assert callable(source_loader(kind)), kind
    register_source("fake", lambda path, **kw: [path])
    try:
        assert load_source("fake:/p") == ["/p"]
    finally:
        SOURCES.pop("fake")
    with pytest.raises(ValueError, match="without ':'"):
        register_source("a:b", lambda p: [])
