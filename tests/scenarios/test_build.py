"""Building presets into scenario folders."""

from __future__ import annotations

import json

import numpy as np
import pytest

from scenarios import build as build_mod
from scenarios.build import BuildError, _lane_plan, build
from scenarios.files import ScenarioFiles
from scenarios.netgeom import read_net
from scenarios.presets import get_preset, preset_names
from scenarios.scene import Material, StaticScene
from scenarios.spec import ArmSpec, ScenarioSpec
from scenarios.zones import Zones


def test_lane_plan_with_pockets_and_shared_lanes():
    kinds = {2: "left", 3: "straight", 4: "right"}
    # 1 right pocket, 2 through, 1 left pocket.
    assert _lane_plan(4, 1, 1, kinds) == [{4}, {3}, {3}, {2}]
    # No pockets: the outer through lanes are shared.
    assert _lane_plan(2, 0, 0, kinds) == [{3, 4}, {2, 3}]
    assert _lane_plan(1, 0, 0, kinds) == [{2, 3, 4}]
    # T stem: no straight movement; two lanes split right / left.
    assert _lane_plan(2, 0, 0, {2: "right", 3: "left"}) == [{2}, {3}]
    # A left pocket where no left turn exists turns back into a through lane.
    assert _lane_plan(2, 0, 1, {2: "right", 3: "straight"}) == [{2, 3}, {3}]


@pytest.mark.sumo
@pytest.mark.parametrize("name", preset_names())
def test_every_preset_builds(name, tmp_path):
    spec = get_preset(name)
    files = build(spec, tmp_path / name)
    again = ScenarioFiles.load(tmp_path / name)
    assert again == files and files.junction_id == "C" and files.name == name
    for p in (files.net, files.routes, files.sumocfg, files.zones, files.static_scene, files.spec):
        assert p.is_file() and p.stat().st_size > 0
    assert ScenarioSpec.from_dict(json.loads(files.spec.read_text())) == spec

    zones = Zones.load(files.zones)
    net = read_net(files.net)
    assert zones.num_arms == len(spec.arms)
    # Every arm edge's lanes lie in that arm's zone (away from the junction).
    for arm in zones.arms:
        for eid in arm.incoming_edges + arm.outgoing_edges:
            assert zones.arm_of_edge(eid) == arm.zone
            for ln in net.edges[eid].vehicle_lanes():
                s = ln.shape_xy_m
                mid = s[0] + 0.5 * (s[-1] - s[0])
                assert zones.zone_of(mid) == arm.zone, (eid, mid)
    assert zones.zone_of(np.zeros(2)) == 0

    scene = StaticScene.load(files.static_scene)
    assert 20 < len(scene.ground) <= 400
    assert len(scene.objects) > 0
    mats = {g.material for g in scene.ground}
    assert {Material.ASPHALT, Material.LANE_PAINT, Material.GRASS} <= mats
    n_asphalt = sum(g.material == Material.ASPHALT for g in scene.ground)
    n_vlanes = sum(len(e.vehicle_lanes()) for e in net.normal_edges())
    assert n_asphalt >= n_vlanes + 1  # every lane + the junction(s)
    if any(a.sidewalk for a in spec.arms):
        assert Material.SIDEWALK in mats
    # No object stands on the drivable area.
    from shapely.geometry import Polygon
    from shapely.ops import unary_union

    road = unary_union(
        [Polygon(g.polygon_xy_m) for g in scene.ground if g.material == Material.ASPHALT]
    )
    for o in scene.objects:
        assert not road.intersects(Polygon(o.polygon_xy_m)), o.kind
    routes = files.routes.read_text()
    n = len(spec.arms)
    assert routes.count("<flow ") == n * (n - 1)
    assert 'id="vehicles"' in routes and "_reckless" in routes
    cfg = files.sumocfg.read_text()
    assert (
        '<step-length value="0.1"/>' in cfg and '<collision.check-junctions value="true"/>' in cfg
    )


@pytest.mark.sumo
def test_traffic_light_phase_plan(tmp_path):
    files = build(get_preset("urban-4way-signal"), tmp_path / "u")
    text = files.net.read_text()
    assert '<tlLogic id="C" type="static"' in text
    assert 'duration="3"' in text  # yellow
    assert "generated on" not in text


@pytest.mark.sumo
def test_build_is_deterministic(tmp_path):
    spec = get_preset("arterial-4way")
    a = build(spec, tmp_path / "a")
    b = build(spec, tmp_path / "b")
    names = sorted(p.name for p in a.root.iterdir())
    assert names == sorted(p.name for p in b.root.iterdir())
    for n in names:
        assert (a.root / n).read_bytes() == (b.root / n).read_bytes(), n
    c = build(spec.replace(seed=99), tmp_path / "c")
    assert c.static_scene.read_bytes() != a.static_scene.read_bytes()


@pytest.mark.sumo
def test_refuses_non_empty_out_dir_unless_overwrite(tmp_path):
    out = tmp_path / "x"
    out.mkdir()
    (out / "keep.txt").write_text("precious")
    with pytest.raises(FileExistsError, match="exists and is not empty"):
        build(get_preset("t-junction"), out)
    assert (out / "keep.txt").read_text() == "precious"
    build(get_preset("t-junction"), out, overwrite=True)
    assert not (out / "keep.txt").exists() and (out / "scenario.json").is_file()
    assert [p.name for p in tmp_path.iterdir()] == ["x"]  # no temp folders left behind
    empty = tmp_path / "empty"
    empty.mkdir()
    build(get_preset("t-junction"), empty)  # an empty folder is fine


def test_failure_leaves_no_half_written_dir(tmp_path, monkeypatch):
    def boom(*args, **kwargs):
        raise BuildError("netconvert failed (exit 1): Error: simulated")

    monkeypatch.setattr(build_mod, "run_sumo_tool", boom)
    with pytest.raises(BuildError, match="simulated"):
        build(get_preset("priority-4way"), tmp_path / "out")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.sumo
def test_netconvert_error_is_surfaced(tmp_path, monkeypatch):
    real = build_mod.netconvert_args

    def bad_args(*a, **k):
        return [*real(*a, **k), "--no-such-option", "1"]

    monkeypatch.setattr(build_mod, "netconvert_args", bad_args)
    with pytest.raises(BuildError, match=r"netconvert failed \(exit \d+\):.*no-such-option"):
        build(get_preset("priority-4way"), tmp_path / "out")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.sumo
def test_three_arm_any_angles_builds(tmp_path):
    arms = (ArmSpec(angle_deg=10.0, lanes_in=2), ArmSpec(angle_deg=100.0), ArmSpec(angle_deg=215.0))
    files = build(ScenarioSpec(name="y", arms=arms), tmp_path / "y")
    z = Zones.load(files.zones)
    # Zone 1 is arms[0]; clockwise from 10 deg comes 215 deg, then 100 deg.
    assert [a.bearing_deg for a in z.arms] == [10.0, 215.0, 100.0]
