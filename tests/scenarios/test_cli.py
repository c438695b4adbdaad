"""``drogon-sim scenario`` commands."""

from __future__ import annotations

import json

import pytest
from click.testing import CliRunner

from app.cli import main
from scenarios.presets import preset_names


def run(*args: str):
    return CliRunner().invoke(main, ["scenario", *args])


def test_list():
    r = run("list")
    assert r.exit_code == 0, r.output
    for n in preset_names():
        assert n in r.output


def test_unknown_preset_is_a_clean_error(tmp_path):
    r = run("build", "nope", "--out", str(tmp_path / "x"))
    assert r.exit_code == 1
    assert "unknown scenario preset 'nope'" in r.output and "urban-4way-signal" in r.output
    assert "Traceback" not in r.output
    assert not (tmp_path / "x").exists()


def test_bad_spec_file_is_a_clean_error(tmp_path):
    p = tmp_path / "spec.json"
    p.write_text(json.dumps({"name": "a", "arms": [{"angle_deg": 0}]}))
    r = run("build", str(p), "--spec", "--out", str(tmp_path / "x"))
    assert r.exit_code == 1 and "1 arm(s) given" in r.output
    assert not (tmp_path / "x").exists()


@pytest.mark.sumo
def test_build_preview_and_refuse_overwrite(tmp_path):
    out = tmp_path / "t"
    r = run("build", "t-junction", "--out", str(out), "--seed", "9")
    assert r.exit_code == 0, r.output
    assert json.loads((out / "spec.json").read_text())["seed"] == 9
    r = run("build", "t-junction", "--out", str(out))
    assert r.exit_code == 1 and "not empty" in r.output
    r = run("build", "t-junction", "--out", str(out), "--overwrite")
    assert r.exit_code == 0, r.output
    png = tmp_path / "t.png"
    r = run("preview", str(out), "--png", str(png))
    assert r.exit_code == 0, r.output
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    r = run("preview", str(tmp_path / "nothing"), "--png", str(png))
    assert r.exit_code == 1 and "no scenario.json" in r.output


@pytest.mark.sumo
def test_random(tmp_path):
    r = run("random", "--count", "3", "--out", str(tmp_path), "--seed", "4")
    assert r.exit_code == 0, r.output
    assert "3 built, 0 rejected" in r.output
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "random-0000",
        "random-0001",
        "random-0002",
    ]


@pytest.mark.sumo
def test_import_list_and_errors(tmp_path):
    out = tmp_path / "u"
    assert run("build", "urban-4way-signal", "--out", str(out)).exit_code == 0
    r = run("import", str(out / "net.net.xml"), "--list")
    assert r.exit_code == 0 and r.output.startswith("C: traffic_light, 4 arms")
    r = run("import", str(out / "net.net.xml"), "--out", str(tmp_path / "i"), "--junction", "Q")
    assert r.exit_code == 1 and "junction 'Q' does not exist" in r.output
    r = run("import", str(out / "routes.rou.xml"), "--out", str(tmp_path / "i"))
    assert r.exit_code == 1 and "not a SUMO network" in r.output
    r = run("import", str(out / "net.net.xml"))
    assert r.exit_code == 2 and "--out is required" in r.output
    assert not (tmp_path / "i").exists()
    r = run("import", str(out / "net.net.xml"), "--out", str(tmp_path / "i"))
    assert r.exit_code == 0, r.output
    assert (tmp_path / "i" / "scenario.json").is_file()
