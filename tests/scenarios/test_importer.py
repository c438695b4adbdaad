"""Importing foreign SUMO nets."""

from __future__ import annotations

import numpy as np
import pytest

from scenarios.build import build, run_sumo_tool
from scenarios.files import ScenarioFiles
from scenarios.importer import NetImportError, choose_junction, import_net, list_junctions
from scenarios.netgeom import NetError, read_net
from scenarios.presets import get_preset
from scenarios.scene import StaticScene
from scenarios.zones import Zones

pytestmark = pytest.mark.sumo


def grid(tmp_path, n: int, name: str = "grid.net.xml") -> str:
    run_sumo_tool(
        "netgenerate",
        ["--grid", "--grid.number", str(n), "--grid.length", "100", "--default.lanenumber", "2",
         "--tls.guess", "true", "--output-file", name],
        tmp_path,
    )  # fmt: skip
    return str(tmp_path / name)


@pytest.fixture(scope="module")
def grid3(tmp_path_factory):
    return grid(tmp_path_factory.mktemp("net"), 3)


def test_list_and_auto_pick_the_four_arm_junction(grid3):
    net = read_net(grid3)
    cands = list_junctions(net)
    assert [c.id for c in cands][0] == "B1"
    assert sorted(c.id for c in cands) == ["A1", "B0", "B1", "B2", "C1"]
    b1 = cands[0]
    assert len(b1.arms) == 4 and len(b1.od_pairs) == 12
    # Zone 1 is north, then clockwise: east, south, west.
    assert [round(a.bearing_deg) for a in b1.arms] == [90, 0, 270, 180]
    assert b1.arms[0].incoming == ("B2B1",) and b1.arms[0].outgoing == ("B1B2",)
    assert all(len(c.arms) == 3 for c in cands[1:])


def test_import_grid(grid3, tmp_path):
    files = import_net(grid3, tmp_path / "imp")
    assert files.junction_id == "B1" and files.spec is None
    assert ScenarioFiles.load(tmp_path / "imp") == files
    z = Zones.load(files.zones)
    assert z.num_arms == 4
    assert z.zone_of(np.array([100.0, 100.0])) == 0
    assert z.zone_of(
        np.array([[100.0, 160.0], [160.0, 100.0], [100.0, 40.0], [40.0, 100.0]])
    ).tolist() == [1, 2, 3, 4]
    assert z.arm_of_edge("B2B1") == 1 and z.arm_of_edge("B1C1") == 2
    routes = files.routes.read_text()
    assert routes.count("<flow ") == 12
    # Routes are extended beyond the first edge on each side and pass through B1.
    assert 'edges="A2B2 B2B1 B1C1 C1C0"' in routes
    scene = StaticScene.load(files.static_scene)
    assert 20 < len(scene.ground) < 400


def test_import_choose_junction_by_id(grid3, tmp_path):
    files = import_net(grid3, tmp_path / "a1", junction="A1")
    assert files.junction_id == "A1"
    assert Zones.load(files.zones).num_arms == 3


def test_import_a_built_preset_net(tmp_path):
    built = build(get_preset("arterial-4way"), tmp_path / "art")
    net = read_net(built.net)
    assert choose_junction(net).id == "C"
    files = import_net(built.net, tmp_path / "imp")
    z = Zones.load(files.zones)
    assert z.num_arms == 4
    # Pocket + approach edges are grouped into one arm each (north first, clockwise).
    assert [round(a.bearing_deg) for a in z.arms] == [90, 0, 270, 180]
    assert {"a3_in", "a3_pocket"} <= set(z.arms[0].incoming_edges)


def test_unknown_junction_lists_valid_ones(grid3, tmp_path):
    with pytest.raises(NetImportError, match=r"junction 'Z9' does not exist.*\['B1', 'A1'"):
        import_net(grid3, tmp_path / "x", junction="Z9")
    with pytest.raises(NetImportError, match=r"junction 'A0' has 2 road arm\(s\)"):
        import_net(grid3, tmp_path / "x", junction="A0")
    assert list(tmp_path.iterdir()) == []


def test_no_usable_junction(tmp_path):
    path = grid(tmp_path, 2, "two.net.xml")  # a 2x2 grid: only corners with 2 arms
    with pytest.raises(NetImportError, match="no junction has 3 or more road arms"):
        import_net(path, tmp_path / "x")
    assert not (tmp_path / "x").exists()


def test_gzipped_net_imports_like_the_plain_one(grid3, tmp_path):
    import gzip

    gz = tmp_path / "grid.net.xml.gz"
    gz.write_bytes(gzip.compress(open(grid3, "rb").read()))
    assert [c.id for c in list_junctions(read_net(gz))] == [
        c.id for c in list_junctions(read_net(grid3))
    ]
    files = import_net(gz, tmp_path / "imp", junction="auto")
    plain = import_net(grid3, tmp_path / "plain", junction="auto")
    assert files.name == "grid" and files.junction_id == plain.junction_id == "B1"
    # The scenario folder holds the net uncompressed, so every reader of it sees XML.
    assert files.net.read_bytes() == open(grid3, "rb").read()
    assert files.routes.read_text() == plain.routes.read_text()
    # Through the CLI too (the papercut: "not well-formed XML").
    from click.testing import CliRunner

    from scenarios.cli import scenario

    res = CliRunner().invoke(scenario, ["import", str(gz), "--out", str(tmp_path / "cli")])
    assert res.exit_code == 0, res.output
    assert "around junction B1" in res.output
    trunc = tmp_path / "trunc.net.xml.gz"
    trunc.write_bytes(gz.read_bytes()[:200])
    with pytest.raises(NetError, match="gzip file but cannot be decompressed"):
        read_net(trunc)


def test_bad_files(grid3, tmp_path):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        import_net(tmp_path / "missing.net.xml", tmp_path / "x")
    trunc = tmp_path / "trunc.net.xml"
    trunc.write_text(open(grid3).read()[:4000])
    with pytest.raises(NetError, match="not well-formed XML"):
        import_net(trunc, tmp_path / "x")
    other = tmp_path / "routes.xml"
    other.write_text("<routes><vehicle id='a' depart='0'/></routes>")
    with pytest.raises(NetError, match=r"not a SUMO network: root element <routes>"):
        import_net(other, tmp_path / "x")
    text = tmp_path / "text.net.xml"
    text.write_text("this is not xml at all")
    with pytest.raises(NetError, match="not well-formed XML"):
        import_net(text, tmp_path / "x")
    empty = tmp_path / "empty.net.xml"
    empty.write_text("<net/>")
    with pytest.raises(NetError, match="has no edges"):
        import_net(empty, tmp_path / "x")
    assert not (tmp_path / "x").exists()


def test_split_carriageway_legs_group_into_one_arm(tmp_path):
    # West arm as two one-way carriageways ending at separate nodes 16 m apart.
    (tmp_path / "n.nod.xml").write_text(
        """<nodes>
  <node id="J" x="0" y="0" type="priority"/>
  <node id="Wn" x="-120" y="8"/> <node id="Ws" x="-120" y="-8"/>
  <node id="N" x="0" y="120"/> <node id="E" x="120" y="0"/> <node id="S" x="0" y="-120"/>
</nodes>"""
    )
    (tmp_path / "e.edg.xml").write_text(
        """<edges>
  <edge id="w_in" from="Ws" to="J" numLanes="2"/> <edge id="w_out" from="J" to="Wn" numLanes="2"/>
  <edge id="n_in" from="N" to="J"/> <edge id="n_out" from="J" to="N"/>
  <edge id="e_in" from="E" to="J"/> <edge id="e_out" from="J" to="E"/>
  <edge id="s_in" from="S" to="J"/> <edge id="s_out" from="J" to="S"/>
</edges>"""
    )
    run_sumo_tool(
        "netconvert",
        ["-n", "n.nod.xml", "-e", "e.edg.xml", "-o", "split.net.xml", "--no-turnarounds", "true"],
        tmp_path,
    )
    net = read_net(tmp_path / "split.net.xml")
    (cand,) = list_junctions(net)
    assert cand.id == "J" and len(cand.arms) == 4
    west = cand.arms[3]  # north, east, south, west
    assert (west.incoming, west.outgoing) == (("w_in",), ("w_out",))
    assert abs(west.bearing_deg - 180.0) < 5.0
    files = import_net(tmp_path / "split.net.xml", tmp_path / "imp")
    z = Zones.load(files.zones)
    assert z.arm_of_edge("w_in") == z.arm_of_edge("w_out") == 4
    c = z.centre_xy_m  # netconvert shifted the coordinates
    assert z.zone_of(c + np.array([[-60.0, 4.0], [-60.0, -4.0], [0.0, 60.0]])).tolist() == [4, 4, 1]
