from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from drogon.data.errors import DataFormatError, DataNotFoundError
from drogon.data.h3d import (
    FrameLabels,
    find_scenarios,
    parse_gps_text,
    parse_labels_text,
    parse_odom_text,
    read_scenario,
    scan_scenario,
)
from drogon.data.h3d_export import labels_from_tracks, write_scenario
from drogon.data.h3d_samples import H3DConfig, h3d_report, load_h3d, points_in_labelled_boxes
from drogon.data.junction import derive_zones
from drogon.data.sources import load_source
from sim.bev import bev_window, points_in_boxes, pose4
from sim.conventions import AgentClass, BevGrid, se2
from sim.ply import PlyError
from sim.tracks import Tracks
from sim.windows import WindowConfig

T = 60
SMALL = WindowConfig(tau=4, delta=8, stride=8, grid=BevGrid(80, 0.5))


# -- a small synthetic drive -----------------------------------------------------------------


def make_tracks() -> Tracks:
    """Ego east-bound through a crossing at the origin, three cars, a truck, a pedestrian."""
    t = np.arange(T) * 0.1
    ids = ("ego", "carA", "carB", "truckC", "ped1")
    cls = [AgentClass.CAR, AgentClass.CAR, AgentClass.CAR, AgentClass.TRUCK, AgentClass.PEDESTRIAN]
    xy = np.zeros((5, T, 2))
    yaw = np.zeros((5, T))
    xy[0] = np.column_stack([-25 + 6 * t, np.full(T, -1.75)])
    xy[1] = np.column_stack([np.full(T, 1.75), -30 + 7 * t])
    yaw[1] = np.pi / 2
    xy[2] = np.column_stack([28 - 6 * t, np.full(T, 1.75)])
    yaw[2] = -np.pi
    xy[3] = np.column_stack([np.full(T, -1.75), 25 - 5 * t])
    yaw[3] = -np.pi / 2
    xy[4] = np.column_stack([np.full(T, -8.0), 10 - 1.2 * t])
    yaw[4] = -np.pi / 2
    valid = np.ones((5, T), bool)
    valid[3, :15] = False  # truck appears late
    valid[4, 20:23] = False  # pedestrian occluded for 3 frames
    xyz = np.concatenate([xy, np.zeros((5, T, 1))], axis=-1).astype(np.float32)
    speed = np.array([6, 7, 6, 5, 1.2], np.float32)[:, None] * np.ones((5, T), np.float32)
    return Tracks(
        agent_ids=ids,
        agent_class=np.array(cls, np.int8),
        t_s=t,
        xyz_m=np.where(valid[..., None], xyz, 0).astype(np.float32),
        yaw_rad=np.where(valid, yaw, 0).astype(np.float32),
        size_m=np.array(
            [[4.5, 1.8, 1.5], [4.4, 1.8, 1.4], [4.0, 1.7, 1.5], [8, 2.5, 3.2], [0.6, 0.6, 1.7]],
            np.float32,
        ),
        speed_mps=np.where(valid, speed, 0).astype(np.float32),
        zone=np.full((5, T), -1, np.int8),
        dest_zone=np.full(5, -1, np.int8),
        valid=valid,
        is_ego=np.array([True, False, False, False, False]),
    )


def world_cloud(tracks: Tracks, t: int, rng: np.random.Generator) -> np.ndarray:
    g = rng.uniform(-40, 40, size=(4000, 2))
    ground = np.column_stack([g, np.zeros(len(g)), np.full(len(g), 0.1)])
    zz = np.arange(0, 3.0, 0.1)
    pole = np.column_stack(
        [np.full_like(zz, -12.2), np.full_like(zz, 6.2), zz, np.full_like(zz, 0.45)]
    )
    wall_x = np.linspace(-21.9, -12.1, 40)
    wall = np.column_stack(
        [wall_x, np.full_like(wall_x, 12.1), np.full_like(wall_x, 2.0), np.full_like(wall_x, 0.36)]
    )
    parts = [ground, pole, wall]
    for a in range(1, tracks.num_agents):
        if not tracks.valid[a, t]:
            continue
        length, width, height = tracks.size_m[a]
        u, v = np.meshgrid(
            np.linspace(-0.45, 0.45, 6) * length, np.linspace(-0.45, 0.45, 4) * width
        )
        c, s = np.cos(tracks.yaw_rad[a, t]), np.sin(tracks.yaw_rad[a, t])
        x = tracks.xyz_m[a, t, 0] + c * u - s * v
        y = tracks.xyz_m[a, t, 1] + s * u + c * v
        top = np.column_stack(
            [x.ravel(), y.ravel(), np.full(x.size, height), np.full(x.size, 0.28)]
        )
        parts.append(top)
    return np.concatenate(parts).astype(np.float32)


def sensor_clouds(tracks: Tracks, height_m: float = 1.8) -> tuple[list[np.ndarray], np.ndarray]:
    rng = np.random.default_rng(0)
    clouds, poses = [], []
    for t in range(T):
        pose = pose4(
            se2(*tracks.xyz_m[0, t, :2].astype(np.float64), float(tracks.yaw_rad[0, t])), height_m
        )
        w = world_cloud(tracks, t, rng)
        inv = np.linalg.inv(pose)
        s = w.copy()
        s[:, :3] = (w[:, :3].astype(np.float64) @ inv[:3, :3].T + inv[:3, 3]).astype(np.float32)
        clouds.append(s)
        poses.append(pose)
    return clouds, np.stack(poses)


@pytest.fixture(scope="module")
def drive() -> tuple[Tracks, list[np.ndarray], np.ndarray]:
    tracks = make_tracks()
    clouds, poses = sensor_clouds(tracks)
    return tracks, clouds, poses


def export(drive, root: Path, layout: str = "flat", **kw) -> Path:
    tracks, clouds, _ = drive
    labels, odom, ok = labels_from_tracks(tracks, 0, 1.8)
    return write_scenario(root / "scenario_000", clouds, labels, odom, ok, layout=layout, **kw)


# -- parsing -----------------------------------------------------------------------------------


def test_labels_case_insensitive_header_zone_and_duplicates() -> None:
    text = (
        "Class, track_id, state, cx, cy, cz, length, width, height, yaw_rad, zone\n"
        "CAR, 7, Dynamic, 1, 2, -1, 4.5, 1.8, 1.5, 0.1, 2\n"
        "other vehicle, 8, static, 3, 4, -1, 6, 2, 2, 0, 0\n"
        "car, 7, dynamic, 9, 9, -1, 4.5, 1.8, 1.5, 0.1, 2\n"
        "\n"
        "Animals, x9, static, 0, 0, 0, 1, 1, 1, 0, -1\n"
    )
    lab = parse_labels_text(text, "l.txt")
    assert lab.header_skipped and lab.duplicates == 1 and lab.has_zone
    assert lab.track_ids == ("7", "8", "x9")
    np.testing.assert_array_equal(
        lab.agent_class, [AgentClass.CAR, AgentClass.OTHER_VEHICLE, AgentClass.ANIMAL]
    )
    np.testing.assert_array_equal(lab.dynamic, [True, False, False])
    np.testing.assert_array_equal(
        lab.box[0], [1, 2, -1, 4.5, 1.8, 1.5, 0.1]
    )  # first of the duplicates
    np.testing.assert_array_equal(lab.zone, [2, 0, -1])


@pytest.mark.parametrize(
    ("text", "line", "needle"),
    [
        ("Car, 1, dynamic, 1, 2, 3, 4, 5, 6\n", 1, "expected 10"),
        (
            "Car, 1, dynamic, 1, 2, 3, 4, 5, 6, 0\nSpaceship, 2, dynamic, 1, 2, 3, 4, 5, 6, 0\n",
            2,
            "unknown HID class",
        ),
        ("Car, 1, moving, 1, 2, 3, 4, 5, 6, 0\n", 1, "state must be"),
        (
            "Car, 1, dynamic, 1, 2, 3, 4, 5, 6, 0\nclass, id, state, cx, cy, cz, l, w, h, yaw\n",
            2,
            "non-numeric",
        ),
        ("Car, 1, dynamic, 1, 2, 3, 0, 5, 6, 0\n", 1, "box size must be > 0"),
        ("Car, 1, dynamic, 1, 2, nan, 4, 5, 6, 0\n", 1, "non-finite"),
        ("Car, 1, dynamic, 1, 2, 3, 4, 5, 6, 0, 7\n", 1, "zone must be in -1..4"),
        (
            "Car, 1, dynamic, 1, 2, 3, 4, 5, 6, 0, 1\nCar, 2, dynamic, 1, 2, 3, 4, 5, 6, 0\n",
            2,
            "zone column",
        ),
    ],
)
def test_malformed_labels_name_file_and_line(text: str, line: int, needle: str) -> None:
    with pytest.raises(DataFormatError) as err:
        parse_labels_text(text, "labels_3d1_004.txt")
    assert f"labels_3d1_004.txt:{line}:" in str(err.value) and needle in str(err.value)


def test_odom_and_gps_parsing() -> None:
    np.testing.assert_array_equal(parse_odom_text("1 2 3 0 0 0.5\n"), [1, 2, 3, 0, 0, 0.5])
    np.testing.assert_array_equal(
        parse_odom_text("x y z roll pitch yaw\n1,2,3,0,0,0.5"), [1, 2, 3, 0, 0, 0.5]
    )
    for bad, needle in [
        ("1 2 3 0 0\n", "expected 6"),
        ("", "no odometry"),
        ("1 2 3 0 0 0\n1 2 3 0 0 0\n", "more than one"),
    ]:
        with pytest.raises(DataFormatError, match=needle):
            parse_odom_text(bad, "odom_001.txt")
    gps = parse_gps_text("timestamp,a\n" + ",".join(["1"] * 21) + "\n")
    assert gps.shape == (1, 21)
    with pytest.raises(DataFormatError, match="missing header"):
        parse_gps_text(",".join(["1"] * 21) + "\n", "gps_000.csv")
    with pytest.raises(DataFormatError, match="gps_000.csv:2: expected 21"):
        parse_gps_text("h\n1,2,3\n", "gps_000.csv")


# -- layouts and round trip --------------------------------------------------------------------


@pytest.mark.parametrize("layout", ["flat", "subfolder"])
def test_export_read_round_trip(drive, tmp_path: Path, layout: str) -> None:
    tracks = drive[0]
    root = export(drive, tmp_path, layout)
    files = scan_scenario(root)
    assert files.layout == layout
    assert {k: len(v) for k, v in files.files.items()} == {
        "pointcloud": T,
        "labels": T,
        "odom": T,
        "gps": T,
    }
    assert find_scenarios(tmp_path) == [root]
    scn = read_scenario(root)
    back = scn.tracks
    # Rows in order of first appearance: the truck (from frame 15) comes last.
    assert back.agent_ids == ("ego", "carA", "carB", "ped1", "truckC")
    order = [back.agent_ids.index(a) for a in tracks.agent_ids]
    back = Tracks(
        **{k: (v[order] if k not in ("t_s",) else v) for k, v in back.arrays().items()},
        agent_ids=tuple(back.agent_ids[i] for i in order),
    )
    np.testing.assert_array_equal(back.agent_class, tracks.agent_class)
    np.testing.assert_array_equal(back.valid, tracks.valid)
    v = tracks.valid
    np.testing.assert_allclose(
        back.xyz_m[1:, :, :2][v[1:]], tracks.xyz_m[1:, :, :2][v[1:]], atol=1e-4
    )
    np.testing.assert_allclose(
        back.xyz_m[1:, :, 2][v[1:]], 0.0, atol=1e-4
    )  # box bottoms on the ground
    np.testing.assert_allclose(back.xyz_m[0, :, :2], tracks.xyz_m[0, :, :2], atol=1e-5)
    dyaw = (back.yaw_rad - tracks.yaw_rad + np.pi) % (2 * np.pi) - np.pi
    np.testing.assert_allclose(dyaw[v], 0.0, atol=1e-5)
    np.testing.assert_allclose(back.size_m[1:], tracks.size_m[1:], atol=1e-5)
    np.testing.assert_allclose(back.speed_mps[1, 5], 7.0, rtol=1e-4)
    np.testing.assert_allclose(back.t_s, tracks.t_s)
    assert scn.report.tracks_by_class == {"car": 2, "truck": 1, "pedestrian": 1}
    assert not any(scn.report.missing.values())


def test_missing_frames_duplicates_headers_and_report(drive, tmp_path: Path) -> None:
    root = export(drive, tmp_path, "subfolder")
    (root / "labels" / "labels_3d1_005.txt").unlink()
    (root / "odom" / "odom_007.txt").unlink()
    (root / "pointcloud" / "pointcloud1_026.ply").unlink()
    lab9 = root / "labels" / "labels_3d1_009.txt"
    lines = lab9.read_text().splitlines()
    lab9.write_text(
        "class,track_id,state,cx,cy,cz,length,width,height,yaw_rad\n"
        + "\n".join(lines + [lines[0].replace("Car", "car")])
        + "\n"
    )
    (root / "odom" / "odom_010.txt").write_text(
        "x y z roll pitch yaw\n" + (root / "odom" / "odom_010.txt").read_text()
    )
    scn = read_scenario(root)
    rep = scn.report
    assert rep.missing == {"pointcloud": [26], "labels": [5], "odom": [7], "gps": []}
    assert rep.label_headers == 1 and rep.duplicate_ids == 1 and rep.labels_without_odom == 1
    assert not scn.tracks.valid[1:, 5].any() and not scn.tracks.valid[:, 7].any()
    assert scn.tracks.valid[1, 9] and scn.tracks.valid[0, 10]
    text = "\n".join(rep.lines())
    assert "  labels        59 files  1 missing: 5\n" in text
    assert "1 duplicate track ids in a frame (first kept)" in text
    # The windowed samples skip windows whose past frames lack a cloud, and say so.
    ds = load_h3d(tmp_path, windows=SMALL)
    assert any("skipped: a past frame has no point cloud" in n for n in ds.reports[0].notes)
    for i in range(len(ds)):
        s = ds[i]
        assert not (s.meta["start_frame"] <= 26 < s.meta["start_frame"] + SMALL.tau)
    assert "pointcloud" in h3d_report(tmp_path, H3DConfig(windows=SMALL))


def test_truncated_ply_is_a_clear_error(drive, tmp_path: Path) -> None:
    root = export(drive, tmp_path)
    p = root / "pointcloud1_002.ply"
    p.write_bytes(p.read_bytes()[:-100])
    ds = load_h3d(tmp_path, H3DConfig(windows=SMALL, sensor_height_m=1.8, intensity_max=1.0))
    with pytest.raises(PlyError, match="pointcloud1_002.ply: truncated"):
        ds[0]


def test_missing_everything_and_mixed_errors(tmp_path: Path) -> None:
    with pytest.raises(DataNotFoundError, match="no H3D scenario folders"):
        find_scenarios(tmp_path)
    d = tmp_path / "scenario_001"
    d.mkdir()
    (d / "labels_3d1_000.txt").write_text("Car, 1, dynamic, 1, 2, 3, 4, 5, 6, 0\n")
    with pytest.raises(DataNotFoundError, match="no odometry"):
        read_scenario(d)
    (d / "labels_3d1_0000.txt").write_text("")
    with pytest.raises(DataFormatError, match="frame 0 given twice"):
        scan_scenario(d)


# -- samples -----------------------------------------------------------------------------------


def test_samples_use_the_synthetic_projection_and_local_frame(drive, tmp_path: Path) -> None:
    tracks, clouds, poses = drive
    export(drive, tmp_path)
    ds = load_source(f"h3d:{tmp_path}", windows=SMALL)
    assert len(ds) == (T - SMALL.length) // SMALL.stride + 1
    s = ds[1]
    start = s.meta["start"]
    assert start == 8 and s.meta["tau"] == 4 and s.meta["dt_s"] == 0.1
    np.testing.assert_allclose(s.world_from_local, se2(-25 + 6 * 0.8, -1.75, 0.0), atol=1e-5)
    # Same BEV as projecting the original sensor clouds with sim.bev directly.
    local_from_world = np.linalg.inv(pose4(se2(-25 + 6 * 0.8, -1.75, 0.0), 0.0))
    ref = bev_window(
        clouds[start : start + 4],
        poses[start : start + 4],
        SMALL.grid,
        local_from_world=local_from_world,
    )
    assert s.bev.shape == ref.shape == (4, 3, 80, 80)
    assert np.mean(np.abs(s.bev - ref) > 1e-4) < 1e-3
    # Ground height 0.2 ((0 + 1) / 5), pole top (2.9 m) at (-12.2, 6.2) world.
    assert ds.prepared[0].sensor_height_m == pytest.approx(1.8, abs=1e-4)
    px = SMALL.grid.raster_from_local @ np.array([-12.2 - (-25 + 6 * 0.8), 6.2 + 1.75, 1.0])
    h = s.bev[0, 0][s.bev[0, 2] > 0]  # heights of the occupied cells: mostly ground
    assert np.median(h) == pytest.approx(0.2, abs=1e-5)
    assert s.bev[0, 0, int(px[1]), int(px[0])] == pytest.approx((2.9 + 1) / 5, abs=1e-5)
    # Targets are the vehicles (ego first), in the local frame.
    assert s.meta["agent_ids"][0] == "ego"
    np.testing.assert_allclose(s.past_xy_m[0, 0], [0.0, 0.0], atol=1e-4)
    assert s.past_xy_m.shape[1:] == (4, 2) and s.future_xy_m.shape[1:] == (8, 2)
    assert "ped1" not in s.meta["agent_ids"]


def test_static_map_drops_dynamic_boxes(drive, tmp_path: Path) -> None:
    export(drive, tmp_path)
    ds = load_h3d(tmp_path, windows=SMALL, static_every=1)
    s = ds[1]
    g = SMALL.grid
    ox, oy = -25 + 6 * 0.8, -1.75

    def cell(x: float, y: float) -> tuple[int, int]:
        c, r, _ = g.raster_from_local @ np.array([x - ox, y - oy, 1.0])
        return int(r), int(c)

    assert s.static_map[0][cell(-12.2, 6.2)] == pytest.approx(0.45)  # pole
    assert s.static_map[0][cell(-17.0, 12.1)] == pytest.approx(0.36)  # wall
    # carB drove west along y = 1.75 down to x = -7.4: no vehicle intensity (0.28) left
    # on its path, only ground (0.1); the pedestrian's path (x = -8) likewise.
    path = [s.static_map[0][cell(x, 1.75)] for x in np.arange(-7.0, -0.5, 1.0)]
    path += [s.static_map[0][cell(-8.0, y)] for y in np.arange(3.5, 9.5, 1.0)]
    assert max(path) == pytest.approx(0.1)
    # Without removing dynamic boxes the vehicles would be there (the test can fail).
    assert ds.prepared[0].scenario.labels[50].dynamic.all()


def test_zones_derived_then_from_zones_json(drive, tmp_path: Path) -> None:
    root = export(drive, tmp_path)
    ds = load_h3d(tmp_path, windows=SMALL)
    s = ds[0]
    assert s.meta["zones_derived"] is True and s.meta["num_goals"] == 5
    z = ds.prepared[0].zones
    np.testing.assert_allclose(z.centre_xy_m, [0, 0], atol=1.5)
    # Ego approaches from the west arm -> relative zone 1 at the start; after 1.2 s it
    # is still west of the middle.
    assert ds.prepared[0].tracks.zone[0, 0] == z.zone_of(np.array([-25.0, -1.75]))
    truth = derive_zones(
        [np.array([[-40.0, 0], [40, 0]]), np.array([[0.0, -40], [0, 40]])], junction_id="j"
    )
    (root / "zones.json").write_text(json.dumps(truth.to_json()))
    ds2 = load_h3d(tmp_path, windows=SMALL)
    s2 = ds2[0]
    assert s2.meta["zones_source"] == "zones.json" and s2.meta["zones_derived"] is False
    # Zone 1 is the arm nearest north, then clockwise: 1 N, 2 E, 3 S, 4 W.
    assert [a.bearing_deg for a in truth.arms] == pytest.approx([90.0, 0.0, 270.0, 180.0], abs=0.01)
    tr = ds2.prepared[0].tracks
    assert tr.zone[0, 0] == 4  # the ego starts on the west arm (absolute)
    i_a = tr.agent_ids.index("carA")
    assert tr.zone[i_a, 0] == 3 and tr.zone[i_a, -1] == 1  # carA: south arm -> north arm
    assert tr.dest_zone[i_a] == 1
    # Relative to the west-arm ego: west = 1, north = 2, east = 3, south = 4.
    s3 = ds2[2]  # frames 16..27: carA still south of the middle at t0 + delta
    k = s3.meta["agent_ids"].index("carA")
    assert s3.meta["agent_ids"][0] == "ego" and s3.zone[0] == 1  # ego still west at t0+delta
    assert s3.zone[k] == 4 and s3.dest_zone[k] == 2


def test_zone_column_from_labels(drive, tmp_path: Path) -> None:
    tracks = drive[0]
    z = np.full_like(tracks.zone, 3)
    t2 = Tracks(**{**tracks.__dict__, "zone": z})
    labels, odom, ok = labels_from_tracks(t2, 0, 1.8, with_zone=True)
    write_scenario(tmp_path / "scenario_000", drive[1], labels, odom, ok)
    ds = load_h3d(tmp_path, windows=SMALL)
    p = ds.prepared[0]
    assert p.scenario.report.has_zone_labels
    assert p.zones_source.startswith("labels")
    v = p.tracks.valid[1:]
    assert (p.tracks.zone[1:][v] == 3).all()


def test_drivable_from_polygons_and_from_mask(drive, tmp_path: Path) -> None:
    road = [np.array([[-40, -4.1], [40, -4.1], [40, 4.1], [-40, 4.1]], float)]
    root = export(drive, tmp_path, drivable_polygons=road)
    s = load_h3d(tmp_path, windows=SMALL)[0]
    assert s.meta["nondrivable"] == "polygons"
    g = SMALL.grid
    # Local frame = ego at (-25, -1.75): the road band is y_local in [-2.35, 5.85].
    col = s.nondrivable[0, :, 40]
    ys = g.cell_centres_local()[:, 40, 1]
    np.testing.assert_array_equal(col, np.where((ys > -2.3) & (ys < 5.8), 0.0, 1.0))
    # A mask PNG beside its world_from_pixel wins over the polygon file: 0.25 m pixels,
    # world x in [-40, 40], y in [-40, 40]; rows 143..176 = y in (-4.25, 4.25].
    img = np.zeros((320, 320), np.uint8)
    img[143:177] = 255
    cv2.imwrite(str(root / "drivable_mask.png"), img)
    (root / "drivable_mask.json").write_text(
        json.dumps({"world_from_pixel": [[0.25, 0, -40], [0, -0.25, 40], [0, 0, 1]]})
    )
    s = load_h3d(tmp_path, windows=SMALL)[0]
    assert s.meta["nondrivable"] == "mask"
    np.testing.assert_array_equal(
        s.nondrivable[0, :, 40], np.where((ys > -2.3) & (ys < 5.8), 0.0, 1.0)
    )
    (root / "drivable_mask.json").unlink()
    with pytest.raises(DataFormatError, match="drivable_mask.json is missing"):
        load_h3d(tmp_path, windows=SMALL)


def test_frame_labels_empty_frame_round_trip(tmp_path: Path) -> None:
    lab = FrameLabels.empty()
    d = tmp_path / "scenario_000"
    write_scenario(d, [None, None], [lab, lab], np.zeros((2, 6)))
    scn = read_scenario(d)
    assert scn.tracks.num_agents == 1 and scn.tracks.valid[0].all()
    assert scn.report.missing["pointcloud"] == []
    assert scn.report.present["pointcloud"] == 0


def test_points_in_labelled_boxes_matches_sim_bev() -> None:
    rng = np.random.default_rng(3)
    pts = rng.uniform(-30, 30, (20000, 4)).astype(np.float32)
    pts[:, 2] = rng.uniform(-2.5, 1.0, len(pts))
    box = np.column_stack(
        [
            rng.uniform(-25, 25, (12, 2)),
            np.full(12, -1.0),
            np.tile([4.5, 1.8, 1.6], (12, 1)),
            rng.uniform(-3, 3, 12),
        ]
    )
    box[0, :2] = [0.1, 3.9]  # straddles grid cells
    ref = points_in_boxes(
        pts, np.column_stack([box[:, :2], box[:, 2] - 0.8]), box[:, 6], box[:, 3:6], 0.2
    )
    got = points_in_labelled_boxes(pts, box, 0.2)
    assert ref.sum() > 50
    np.testing.assert_array_equal(got, ref)
