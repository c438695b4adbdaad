from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from drogon.data.errors import DataFormatError, DataNotFoundError
from drogon.data.interaction import (
    InteractionConfig,
    find_map,
    load_interaction,
    read_tracks_csv,
    tracks_from_rows,
)
from drogon.data.lanelet import latlon_to_local, read_lanelet_map, transverse_mercator
from drogon.data.sources import load_source
from sim.conventions import AgentClass, BevGrid
from sim.windows import WindowConfig

SMALL = WindowConfig(tau=5, delta=10, stride=10, grid=BevGrid(100, 0.5))
HALF_LANE = 1.75
ARMS = {"E": 0.0, "N": 90.0, "W": 180.0, "S": 270.0}


# -- fixtures: a four-way crossing map and a few tracks ----------------------------------------


def _unit(deg: float) -> np.ndarray:
    return np.array([np.cos(np.radians(deg)), np.sin(np.radians(deg))])


def crossing_lanelets() -> list[tuple[np.ndarray, np.ndarray, str]]:
    """(left bound, right bound, subtype) of a 4-way crossing: in/out lanes on each arm,
    plus straight lanes through the middle."""
    out = []
    for b in ARMS.values():
        u = _unit(b)
        n = np.array([-u[1], u[0]])  # left of the outward direction
        # outgoing lane (driving outward, on the right of the outward direction)
        c0, c1 = u * 10 - n * HALF_LANE, u * 50 - n * HALF_LANE
        out.append(
            (
                np.stack([c0 + n * HALF_LANE, c1 + n * HALF_LANE]),
                np.stack([c0 - n * HALF_LANE, c1 - n * HALF_LANE]),
                "road",
            )
        )
        # incoming lane (driving inward)
        c0, c1 = u * 50 + n * HALF_LANE, u * 10 + n * HALF_LANE
        out.append(
            (
                np.stack([c0 - n * HALF_LANE, c1 - n * HALF_LANE]),
                np.stack([c0 + n * HALF_LANE, c1 + n * HALF_LANE]),
                "road",
            )
        )
    for b in (0.0, 90.0, 180.0, 270.0):  # straight through the middle, arriving from b
        u = _unit(b)
        n = np.array([-u[1], u[0]])
        c0, c1 = u * 10 + n * HALF_LANE, -u * 10 + n * HALF_LANE
        out.append(
            (
                np.stack([c0 - n * HALF_LANE, c1 - n * HALF_LANE]),
                np.stack([c0 + n * HALF_LANE, c1 + n * HALF_LANE]),
                "road",
            )
        )
    out.append((np.array([[12.0, -8], [12, 8]]), np.array([[14.0, -8], [14, 8]]), "crosswalk"))
    return out


def write_osm(path: Path, flip_first_right: bool = True, extra: str = "") -> Path:
    nodes, ways, rels = [], [], []
    nid, wid = [1], [1000]

    def way(pts: np.ndarray, wtype: str) -> int:
        refs = []
        for p in pts:
            nodes.append(
                f'<node id="{nid[0]}" lat="0" lon="0"><tag k="local_x" v="{p[0]:.4f}"/><tag k="local_y" v="{p[1]:.4f}"/></node>'
            )
            refs.append(nid[0])
            nid[0] += 1
        wid[0] += 1
        nds = "".join(f'<nd ref="{r}"/>' for r in refs)
        ways.append(
            f'<way id="{wid[0]}">{nds}<tag k="type" v="{wtype}"/><tag k="subtype" v="solid"/></way>'
        )
        return wid[0]

    for i, (left, right, sub) in enumerate(crossing_lanelets()):
        lw = way(left, "line_thin")
        rw = way(
            right[::-1] if (flip_first_right and i == 0) else right,
            "curbstone" if i == 1 else "line_thin",
        )
        rels.append(
            f'<relation id="{5000 + i}"><member type="way" role="left" ref="{lw}"/>'
            f'<member type="way" role="right" ref="{rw}"/><tag k="type" v="lanelet"/>'
            f'<tag k="subtype" v="{sub}"/></relation>'
        )
    path.write_text(
        "<?xml version='1.0'?>\n<osm version='0.6'>\n"
        + "\n".join(nodes + ways + rels)
        + extra
        + "\n</osm>\n"
    )
    return path


VEH_HEADER = "track_id,frame_id,timestamp_ms,agent_type,x,y,vx,vy,psi_rad,length,width"
PED_HEADER = "track_id,frame_id,timestamp_ms,agent_type,x,y,vx,vy"


def vehicle_rows(case: str | None = None, frames: int = 60) -> list[str]:
    rows = []
    specs = [  # id, start xy, velocity
        ("1", (-35.0, -HALF_LANE), (8.0, 0.0)),  # W -> E through
        ("2", (HALF_LANE, -45.0), (0.0, 7.0)),  # S -> N through
        ("3", (40.0, HALF_LANE), (-8.0, 0.0)),  # E -> W
    ]
    for tid, (x0, y0), (vx, vy) in specs:
        for f in range(1, frames + 1):
            t = (f - 1) * 0.1
            row = [tid, str(f), str(f * 100), "car", f"{x0 + vx * t:.3f}", f"{y0 + vy * t:.3f}", str(vx), str(vy),
                   f"{np.arctan2(vy, vx):.6f}", "4.5", "1.8"]  # fmt: skip
            rows.append(",".join(([case] if case is not None else []) + row))
    return rows


def ped_rows(frames: int = 60) -> list[str]:
    return [
        f"1,{f},{f * 100},pedestrian/bicycle,12.5,{-6 + 0.1 * 1.2 * (f - 1):.3f},0.0,1.2"
        for f in range(1, frames + 1)
    ]


@pytest.fixture()
def recording(tmp_path: Path) -> Path:
    """INTERACTION layout: maps/X.osm and recorded_trackfiles/X/{vehicle,pedestrian}_tracks_000.csv."""
    write_osm((tmp_path / "maps").mkdir() or tmp_path / "maps" / "DR_TEST.osm")
    d = tmp_path / "recorded_trackfiles" / "DR_TEST"
    d.mkdir(parents=True)
    (d / "vehicle_tracks_000.csv").write_text(VEH_HEADER + "\n" + "\n".join(vehicle_rows()) + "\n")
    (d / "pedestrian_tracks_000.csv").write_text(PED_HEADER + "\n" + "\n".join(ped_rows()) + "\n")
    return d


# -- map ---------------------------------------------------------------------------------------


def test_utm_projection_reference_values() -> None:
    x, y = transverse_mercator(np.array([0.0]), np.array([0.0]), 3.0)
    assert x[0] + 500000 == pytest.approx(166021.443, abs=1e-3) and y[0] == pytest.approx(0.0)
    # 0.001 deg of longitude at the equator, 3 deg off the central meridian: 111.319 m x scale
    # k = 0.9996 (1 + (333979 / 6378137)^2 / 2) = 1.000970
    xy = latlon_to_local(np.array([0.0]), np.array([0.001]))
    assert xy[0, 0] == pytest.approx(111.3195 * 1.000970, abs=0.01) and xy[0, 1] == pytest.approx(
        0.0, abs=1e-6
    )


def test_lanelet_map_bounds_polygons_and_flip(tmp_path: Path) -> None:
    lmap = read_lanelet_map(write_osm(tmp_path / "m.osm"))
    assert len(lmap.lanelets) == 13
    assert sum(ll.drivable for ll in lmap.lanelets) == 12  # the crosswalk is not
    first = lmap.lanelets[0]
    # The first right bound was stored backwards: flipped, the outline is a clean 40 x 3.5 m box.
    p = first.polygon_m
    area = 0.5 * abs(np.dot(p[:, 0], np.roll(p[:, 1], -1)) - np.dot(p[:, 1], np.roll(p[:, 0], -1)))
    assert area == pytest.approx(40 * 3.5, rel=1e-6)
    np.testing.assert_allclose(
        first.centreline_m(3), [[10, -1.75], [30, -1.75], [50, -1.75]], atol=1e-6
    )
    assert len(lmap.lines_of_type(frozenset({"curbstone"}))) == 1


@pytest.mark.parametrize(
    ("extra", "needle"),
    [
        (
            '<relation id="9"><member type="way" role="left" ref="1001"/><tag k="type" v="lanelet"/></relation>',
            "lanelet 9 has no right bound",
        ),
        ('<way id="77"><nd ref="999999"/></way>', "way 77 references missing node"),
        (
            '<relation id="9"><member type="way" role="left" ref="1001"/><member type="way" role="right" ref="4242"/><tag k="type" v="lanelet"/></relation>',
            "missing right way 4242",
        ),
        ("<node id='x1' lat='a' lon='0'/>", "node id must be an integer"),
    ],
)
def test_malformed_maps(tmp_path: Path, extra: str, needle: str) -> None:
    with pytest.raises(DataFormatError, match=needle):
        read_lanelet_map(write_osm(tmp_path / "m.osm", extra=extra))


def test_broken_xml_names_the_line(tmp_path: Path) -> None:
    p = tmp_path / "bad.osm"
    p.write_text("<osm>\n<node id='1' lat='0' lon='0'>\n</osm>\n")
    with pytest.raises(DataFormatError, match=r"bad.osm:3: invalid OSM XML"):
        read_lanelet_map(p)
    with pytest.raises(DataNotFoundError):
        read_lanelet_map(tmp_path / "none.osm")


# -- tracks ------------------------------------------------------------------------------------


def test_csv_tracks_types_prefix_and_defaults(recording: Path) -> None:
    veh = read_tracks_csv(recording / "vehicle_tracks_000.csv")
    ped = read_tracks_csv(recording / "pedestrian_tracks_000.csv", "P")
    assert len(veh) == 1 and veh[0].case_id is None
    tr = tracks_from_rows(veh + ped)
    assert tr.agent_ids == ("1", "2", "3", "P1")
    np.testing.assert_array_equal(tr.agent_class, [AgentClass.CAR] * 3 + [AgentClass.PEDESTRIAN])
    np.testing.assert_allclose(tr.size_m[0], [4.5, 1.8, 1.5])
    np.testing.assert_allclose(tr.size_m[3], [0.6, 0.6, 1.7])
    np.testing.assert_allclose(tr.yaw_rad[3], np.pi / 2, atol=1e-6)  # from the velocity
    np.testing.assert_allclose(np.abs(tr.yaw_rad[2]), np.pi, atol=1e-6)
    np.testing.assert_allclose(tr.xyz_m[1, 10, :2], [1.75, -38.0], atol=1e-4)
    np.testing.assert_allclose(tr.speed_mps[0], 8.0)
    assert tr.valid.all() and tr.t_s[1] == pytest.approx(0.1)


def test_interpret_cases_become_scenes(tmp_path: Path) -> None:
    write_osm((tmp_path / "maps").mkdir() or tmp_path / "maps" / "DR_TEST.osm")
    (tmp_path / "train").mkdir()
    csv = tmp_path / "train" / "DR_TEST_train.csv"
    rows = vehicle_rows("1.0") + vehicle_rows("2.0", frames=30)
    csv.write_text("case_id," + VEH_HEADER + "\n" + "\n".join(rows) + "\n")
    assert find_map(csv) == tmp_path / "maps" / "DR_TEST.osm"
    ds = load_interaction(csv, windows=SMALL)
    assert [s.name for s in ds.scenes] == ["DR_TEST_train#case1", "DR_TEST_train#case2"]
    assert ds.scenes[1].tracks.num_frames == 30


@pytest.mark.parametrize(
    ("body", "line", "needle"),
    [
        (
            "1,1,100,car,0,0,0,0,0,4,2\n1,1,100,car,1,0,0,0,0,4,2\n",
            3,
            "track 1 given twice in frame 1 (first at line 2)",
        ),
        ("1,1,100,car,0,0,0,0,0,4\n", 2, "expected 11 fields, got 10"),
        ("1,1,100,car,zero,0,0,0,0,4,2\n", 2, "x is not a number"),
        ("1,1,100,spaceship,0,0,0,0,0,4,2\n", 2, "unknown agent_type 'spaceship'"),
        ("1,1.5,100,car,0,0,0,0,0,4,2\n", 2, "frame_id must be an integer"),
        ("1,1,100,car,nan,0,0,0,0,4,2\n", 2, "x is not finite"),
    ],
)
def test_malformed_csv(tmp_path: Path, body: str, line: int, needle: str) -> None:
    p = tmp_path / "vehicle_tracks_001.csv"
    p.write_text(VEH_HEADER + "\n" + body)
    with pytest.raises(DataFormatError) as err:
        read_tracks_csv(p)
    assert f"vehicle_tracks_001.csv:{line}:" in str(err.value) and needle in str(err.value)


def test_header_problems(tmp_path: Path) -> None:
    p = tmp_path / "t.csv"
    p.write_text("1,1,100,car,0,0,0,0,0,4,2\n")  # data where the header should be
    with pytest.raises(
        DataFormatError,
        match=r"t.csv:1: header lacks column\(s\) \['track_id', 'frame_id', 'x', 'y'\]",
    ):
        read_tracks_csv(p)
    p.write_text("")
    with pytest.raises(DataFormatError, match="empty file"):
        read_tracks_csv(p)


# -- samples -----------------------------------------------------------------------------------


def test_samples_map_zones_bev_and_drivable(recording: Path) -> None:
    ds = load_source(f"interaction:{recording}", windows=SMALL)
    sc = ds.scenes[0]
    assert sc.lanelet_map is not None and sc.zones_source == "map junction"
    np.testing.assert_allclose(sc.zones.centre_xy_m, [0, 0], atol=1.0)
    assert sorted(round(a.bearing_deg) % 360 for a in sc.zones.arms) == [0, 90, 180, 270]
    assert sc.zones.arms[0].bearing_deg == pytest.approx(90, abs=2)  # zone 1 nearest north
    # Egos: the three cars all cross the middle; the pedestrian is never an ego.
    assert sc.tracks.is_ego.tolist() == [True, True, True, False]
    assert len(ds) == sum(len(sc.windows) for sc in ds.scenes) and len(ds) > 0
    s = ds[0]
    assert (
        s.meta["ego"] == "1"
        and s.meta["zones_derived"] is True
        and s.meta["nondrivable"] == "lanelets"
    )
    assert s.bev.shape == (5, 3, 100, 100)
    g = SMALL.grid

    def cell(x: float, y: float) -> tuple[int, int]:  # local metres -> (row, col)
        c, r, _ = g.raster_from_local @ np.array([x, y, 1.0])
        return int(r), int(c)

    # The ego's own box at the origin of frame 0: car height (1.5 + 1) / 5, intensity 0.28.
    assert s.bev[0, 0][cell(0.0, 0.0)] == pytest.approx(0.5) and s.bev[0, 1][
        cell(0, 0)
    ] == pytest.approx(0.28)
    # Ground ahead of the ego (10 m, still on its lane, no agent there at frame 0).
    assert s.bev[0, 0][cell(10.0, 0.0)] == pytest.approx(0.2) and s.bev[0, 1][
        cell(10, 0)
    ] == pytest.approx(0.1)
    assert s.static_map[0][cell(10.0, 0.0)] == pytest.approx(0.1)
    # Off the road: nothing in the BEV, nondrivable 1; on the road: 0.
    r_off, c_off = cell(10.0, 15.0)
    assert s.bev[0, :, r_off, c_off].max() == 0.0
    assert s.nondrivable[0][cell(10.0, 15.0)] == 1.0 and s.nondrivable[0][cell(10.0, 0.0)] == 0.0
    # Painted lane lines (world y = -3.5 and 0 = local -1.75 and +1.75) have intensity 0.7,
    # the lane between them is asphalt.
    assert s.bev[0, 1][cell(5.0, -1.75)] == pytest.approx(0.7)
    assert s.bev[0, 1][cell(5.0, 1.75)] == pytest.approx(0.7)
    assert s.bev[0, 1][cell(5.0, 0.75)] == pytest.approx(0.1)
    # Labels relative to the ego's approach arm (west = zone 1); car 1 goes east.
    assert s.zone.dtype == np.int64 and s.zone[0] in (0, 1)
    assert s.dest_zone[0] == 3  # east is 3 clockwise from west (W=1, N=2, E=3, S=4)


def test_without_map_zones_from_tracks(tmp_path: Path) -> None:
    d = tmp_path / "rec"
    d.mkdir()
    (d / "vehicle_tracks_000.csv").write_text(VEH_HEADER + "\n" + "\n".join(vehicle_rows()) + "\n")
    ds = load_interaction(d, InteractionConfig(windows=SMALL))
    sc = ds.scenes[0]
    assert sc.lanelet_map is None and sc.zones_source == "trajectories"
    assert any("no Lanelet2 map" in n for n in sc.notes)
    s = ds[0]
    assert s.meta["nondrivable"] == "none" and not s.nondrivable.any() and not s.static_map.any()
    with pytest.raises(ValueError, match="unknown INTERACTION options \\['windowz'\\]"):
        load_interaction(d, windowz=SMALL)


def test_evaluate_runs_the_shipped_checkpoint_zero_shot(recording: Path, tmp_path: Path) -> None:
    """A synthetic-pretrained checkpoint on INTERACTION files, through the CLI, no training."""
    import json

    import torch
    from click.testing import CliRunner

    from drogon.cli import evaluate_cmd

    torch.set_num_threads(1)
    ckpt = (
        Path(__file__).resolve().parents[3] / "checkpoints" / "drogon-small" / "model.safetensors"
    )
    out = tmp_path / "eval.json"
    r = CliRunner().invoke(
        evaluate_cmd,
        ["--ckpt", str(ckpt), "--data", f"interaction:{recording}", "--split", "all"]
        + ["--agents", "all", "--k", "4", "--json", str(out)],
    )
    assert r.exit_code == 0, r.output
    res = json.loads(out.read_text())
    assert {"Const-Vel", "DROGON", "DROGON-Prob-4"} <= set(res)
    n = res["DROGON"]["num_agents"]["4.0"]
    assert n >= 1 and n == res["Const-Vel"]["num_agents"]["4.0"]
    # the fixture's cars drive straight at constant speed: Const-Vel is exact, DROGON is not
    assert res["Const-Vel"]["fde_m"]["4.0"] < 0.05
    assert 0.0 < res["DROGON"]["fde_m"]["4.0"] < 40.0
