"""Property-based tests (hypothesis): BEV cells, zone sectors, and the readers on random input.

The readers must give either a parsed result that holds only sensible values or their
documented error (DataFormatError, PlyError), never another exception and never garbage.
(tests/sim/test_properties.py checks the projection against its definition and the zones
of one square junction.)
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from drogon.data.errors import DataFormatError
from scenarios.zones import Zones
from sim.bev import project_points
from sim.conventions import BevGrid, transform_points

FAST = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])


# ---------------------------------------------------------------------- BEV cells
@FAST
@given(
    st.integers(1, 48),
    st.sampled_from([0.1, 0.25, 0.5, 1.0, 2.0]),
    st.lists(st.tuples(st.floats(-0.499, 0.499), st.floats(-0.499, 0.499)), min_size=1),
    st.data(),
)
def test_a_point_lands_in_the_cell_whose_centre_is_nearest(n, res, offsets, data):
    """Points -> cells -> cell centres round trip within half a cell; outside -> nothing."""
    grid = BevGrid(n, res)
    rows = data.draw(st.lists(st.integers(0, n - 1), min_size=len(offsets), max_size=len(offsets)))
    cols = data.draw(st.lists(st.integers(0, n - 1), min_size=len(offsets), max_size=len(offsets)))
    centres = grid.cell_centres_local()[rows, cols]  # (K, 2)
    xy = centres + np.asarray(offsets) * res
    pts = np.concatenate([xy, np.zeros((len(xy), 2))], axis=1).astype(np.float32)
    got = project_points(pts, grid)
    counts = np.zeros((n, n))
    np.add.at(counts, (rows, cols), 1)
    expect = np.minimum(np.log1p(counts) / np.log(64), 1.0)
    np.testing.assert_allclose(got[2], expect, atol=1e-6)
    # The raster transform maps each point into the same cell (col, row) = floor(raster xy).
    rc = np.floor(transform_points(grid.raster_from_local, xy)).astype(int)
    np.testing.assert_array_equal(rc[:, 0], cols)
    np.testing.assert_array_equal(rc[:, 1], rows)
    # The same points pushed beyond the extent leave the raster empty.
    far = pts.copy()
    far[:, 0] += np.where(far[:, 0] >= 0, 1, -1) * (grid.extent_m + res)
    assert not project_points(far, grid).any()


@FAST
@given(st.integers(1, 64), st.floats(0.05, 4.0), st.floats(-1e3, 1e3), st.floats(-1e3, 1e3))
def test_raster_transforms_are_inverse_and_centred(n, res, x, y):
    grid = BevGrid(n, res)
    p = np.array([[x, y]])
    back = transform_points(grid.local_from_raster, transform_points(grid.raster_from_local, p))
    np.testing.assert_allclose(back, p, rtol=1e-9, atol=1e-6)
    # The local origin is the raster centre; +y (left) is up (smaller rows).
    np.testing.assert_allclose(
        transform_points(grid.raster_from_local, np.zeros((1, 2))), [[n / 2] * 2]
    )
    up = transform_points(grid.raster_from_local, np.array([[0.0, res]]))
    np.testing.assert_allclose(up, [[n / 2, n / 2 - 1]], atol=1e-9)


# ---------------------------------------------------------------------- zones
@st.composite
def junctions(draw):
    """Random junctions: 2..6 arms at random (distinct, >= 10 deg apart) bearings."""
    k = draw(st.integers(2, 6))
    bearings = draw(
        st.lists(st.floats(0, 359.9), min_size=k, max_size=k).filter(
            lambda b: (
                min(abs((x - y + 180) % 360 - 180) for i, x in enumerate(b) for y in b[i + 1 :])
                >= 10.0
            )
        )
    )
    first = draw(st.integers(0, k - 1))
    # Zone order is clockwise (decreasing math angle) from the first arm.
    order = sorted(range(k), key=lambda i: ((bearings[first] - bearings[i]) % 360.0, i))
    b = [bearings[i] for i in order]
    radii = draw(st.lists(st.floats(20.0, 150.0), min_size=k, max_size=k))
    centre = np.array(draw(st.tuples(st.floats(-1e4, 1e4), st.floats(-1e4, 1e4))))
    half = draw(st.floats(2.0, 10.0))
    middle = centre + half * np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], float)
    names = [(f"in{i}",) for i in range(k)]
    outs = [(f"out{i}",) for i in range(k)]
    return Zones.from_bearings("J", centre, middle, b, radii, names, outs), b, radii, half


@FAST
@given(junctions(), st.lists(st.tuples(st.floats(0, 360), st.floats(0, 200)), min_size=1))
def test_a_points_zone_is_the_sector_of_its_bearing(junction, polar):
    zones, bearings, radii, half = junction
    ang = np.radians([a for a, _ in polar])
    r = np.array([d for _, d in polar])
    xy = zones.centre_xy_m + np.stack([r * np.cos(ang), r * np.sin(ang)], axis=1)
    z = zones.zone_of(xy)
    assert z.dtype == np.int8 and z.shape == (len(xy),)
    assert set(np.unique(z)) <= set(range(-1, len(bearings) + 1))
    # Nearest arm bearing = the sector bounded by the bisectors with its neighbours.
    deg = np.degrees(np.arctan2(np.sin(ang), np.cos(ang))) % 360
    diff = np.abs((deg[:, None] - np.asarray(bearings)[None] + 180) % 360 - 180)
    nearest = np.argmin(diff, axis=1)
    part = np.sort(diff, axis=1)
    clear = part[:, 1] - part[:, 0] > 1e-6  # not on a bisector
    rad = np.asarray(radii)[nearest]
    in_middle = (np.abs(xy - zones.centre_xy_m) < half - 1e-6).all(axis=1)
    out_middle = (np.abs(xy - zones.centre_xy_m) > half + 1e-6).any(axis=1)
    inside = clear & out_middle & (r < rad - 1e-6)
    outside = clear & out_middle & (r > rad + 1e-6)
    np.testing.assert_array_equal(z[inside], nearest[inside] + 1)
    assert (z[outside] == -1).all()
    assert (z[in_middle] == 0).all()
    # Batch dimensions are kept.
    assert zones.zone_of(xy.reshape(1, -1, 1, 2)).shape == (1, len(xy), 1)


# ---------------------------------------------------------------------- readers
# Tokens that sit near the readers' edge cases, to build near-valid lines.
TOKENS = ["0", "1", "-1", "2", "4", "5", "2.5", "-3.25", "1e3", "1e308", "1e999", "inf", "-inf",
          "nan", "NaN", "x", "", " ", "car", "Car", "pedestrian", "dynamic", "static", "0x10",
          "1_000", "٣", "+7", ".", "-", "1,5"]  # fmt: skip


def lines_of(sep: str, max_cols: int = 12):
    line = st.lists(st.sampled_from(TOKENS), max_size=max_cols).map(sep.join)
    return st.lists(line | st.text(max_size=40), max_size=8).map("\n".join)


text_or_tokens = st.text(max_size=300) | lines_of(" ") | lines_of(",")


def finite(a) -> bool:
    return bool(np.all(np.isfinite(np.asarray(a, np.float64))))


@FAST
@given(text_or_tokens | lines_of(" ", 4) | lines_of("\t", 4))
def test_ethucy_parser_gives_rows_or_a_format_error(text):
    from drogon.data.ethucy import parse_ethucy_text

    try:
        rows = parse_ethucy_text(text, "x.txt")
    except DataFormatError as e:
        assert str(e).startswith("x.txt")
        return
    assert rows.shape[1] == 5 and rows.dtype == np.float64 and finite(rows)
    np.testing.assert_array_equal(rows[:, :2], np.round(rows[:, :2]))
    assert len(rows) <= len(text.splitlines())
    assert len({(f, p) for f, p in rows[:, :2].tolist()}) == len(rows)


num = st.sampled_from(["0", "1", "2.5", "-3", "1e308", "inf", "nan", "-1", "x", ""])
h3d_line = st.tuples(
    st.sampled_from(["Car", "Pedestrian", "Truck", "spaceship"]),
    st.sampled_from(["1", "2", "", "a"]),
    st.sampled_from(["dynamic", "static", "moving"]),
    st.lists(num, min_size=7, max_size=7),
    st.lists(num | st.just("4") | st.just("5"), max_size=1),
).map(lambda t: ", ".join([t[0], t[1], t[2], *t[3], *t[4]]))
h3d_files = st.lists(h3d_line, max_size=5).map("\n".join)


@FAST
@given(text_or_tokens | lines_of(",", 11) | h3d_files)
@example("Car, 1, dynamic, 1, 2, 0, 4, 2, 1.5, 0, inf")  # was an OverflowError
@example("Car, 1, dynamic, 1, 2, 0, 4, 2, 1.5, 0, nan")  # was a bare ValueError
def test_h3d_label_parser_gives_boxes_or_a_format_error(text):
    from drogon.data.h3d_labels import parse_labels_text

    try:
        lab = parse_labels_text(text, "labels_3d1_000.txt")
    except DataFormatError as e:
        assert "labels_3d1_000.txt" in str(e)
        return
    k = len(lab.track_ids)
    assert lab.box.shape == (k, 7) and finite(lab.box) and (lab.box[:, 3:6] > 0).all()
    assert lab.zone.shape == (k,) and ((lab.zone >= -1) & (lab.zone <= 4)).all()
    assert len(set(lab.track_ids)) == k and all(lab.track_ids)


@FAST
@given(text_or_tokens | lines_of(" ", 6) | lines_of(",", 21))
def test_h3d_odometry_and_gps_parsers_give_numbers_or_a_format_error(text):
    from drogon.data.h3d_labels import GPS_COLUMNS, parse_gps_text, parse_odom_text

    try:
        odom = parse_odom_text(text, "odom_000.txt")
        assert odom.shape == (6,) and finite(odom)
    except DataFormatError:
        pass
    try:
        gps = parse_gps_text(text, "gps_000.csv")
        assert gps.ndim == 2 and gps.shape[1] == GPS_COLUMNS
    except DataFormatError:
        pass


@pytest.fixture(scope="module")
def scratch():
    with tempfile.TemporaryDirectory(prefix="hardening_readers_") as d:
        yield Path(d)


HEADER = "track_id,frame_id,timestamp_ms,agent_type,x,y,vx,vy,psi_rad,length,width"


@FAST
@example(b"\x80track_id,frame_id,x,y\n")  # was a UnicodeDecodeError
@given(
    st.binary(max_size=300)
    | text_or_tokens.map(str.encode)
    | lines_of(",", 11).map(lambda t: (HEADER + "\n" + t).encode())
    | lines_of(",", 12).map(lambda t: ("case_id," + HEADER + "\n" + t).encode())
)
def test_interaction_csv_reader_gives_tracks_or_a_format_error(scratch, raw):
    from drogon.data.interaction_tracks import read_tracks_csv

    p = scratch / "tracks.csv"
    p.write_bytes(raw)
    try:
        cases = read_tracks_csv(p)
    except DataFormatError as e:
        assert str(p) in str(e)
        return
    for c in cases:
        n = len(c.track_id)
        assert c.frame.shape == (n,) and c.x.shape == (n,)
        assert finite(c.x) and finite(c.y)


def _node(i: int, x: str, y: str) -> str:
    return f'<node id="{i}"><tag k="local_x" v="{x}"/><tag k="local_y" v="{y}"/></node>'


@st.composite
def osm_maps(draw):
    """Near-valid Lanelet2 maps: random nodes, ways, one lanelet, random attribute values."""
    val = st.sampled_from(TOKENS)
    nodes = [_node(i, draw(val), draw(val)) for i in range(draw(st.integers(0, 4)))]
    refs = "".join(f'<nd ref="{draw(val)}"/>' for _ in range(draw(st.integers(0, 3))))
    ways = [f'<way id="{w}">{refs}<tag k="type" v="line_thin"/></way>' for w in (10, 11)]
    rel = (
        '<relation id="20"><member type="way" role="left" ref="10"/>'
        f'<member type="way" role="{draw(st.sampled_from(["right", "x"]))}" ref="{draw(val)}"/>'
        '<tag k="type" v="lanelet"/></relation>'
    )
    doc = "<?xml version='1.0'?><osm>" + "".join(nodes + ways + [rel]) + "</osm>"
    if draw(st.integers(0, 3)) == 0:  # sometimes truncated
        doc = doc[: draw(st.integers(0, len(doc)))]
    return doc


BAD_NODE = '<osm><node id="1"><tag k="local_x" v="inf"/><tag k="local_y" v="1"/></node>'
BAD_NODE += '<way id="10"><nd ref="1"/></way></osm>'  # was a way at (inf, 1), no error


@FAST
@given(osm_maps() | st.text(max_size=200) | st.binary(max_size=200))
@example(BAD_NODE)
@example('<osm><node id="1" lat="91" lon="5"/></osm>')
def test_lanelet_reader_gives_a_map_or_a_format_error(scratch, doc):
    from drogon.data.lanelet import read_lanelet_map

    p = scratch / "map.osm"
    p.write_bytes(doc if isinstance(doc, bytes) else doc.encode())
    try:
        m = read_lanelet_map(p)
    except DataFormatError as e:
        assert str(p) in str(e)
        return
    for w in m.ways.values():
        assert w.xy_m.ndim == 2 and w.xy_m.shape[1] == 2 and finite(w.xy_m)
    for ll in m.lanelets:
        assert finite(ll.left_m) and finite(ll.right_m)


def _ply_bytes(fmt: str, n: int) -> bytes:
    from sim.ply import write_ply

    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "c.ply"
        rng = np.random.default_rng(n)
        fields = {k: rng.normal(size=n).astype(np.float32) for k in ("x", "y", "z", "intensity")}
        write_ply(p, fields, binary=fmt != "ascii")
        return p.read_bytes()


VALID_PLY = {fmt: _ply_bytes(fmt, 5) for fmt in ("ascii", "binary")}
HEADER_LINES = ["ply", "format ascii 1.0", "format binary_little_endian 1.0",
                "format binary_big_endian 1.0", "element vertex 2", "element vertex 99999999999999",
                "element face 1", "element vertex -1", "property float x", "property float y",
                "property float z", "property list uchar int vertex_indices", "property",
                "property double", "comment x", "end_header", "1 2 3", "nan inf 1"]  # fmt: skip


@st.composite
def ply_files(draw):
    kind = draw(st.sampled_from(["mutated", "header", "bytes"]))
    if kind == "bytes":
        return draw(st.binary(max_size=300))
    if kind == "header":
        lines = draw(st.lists(st.sampled_from(HEADER_LINES), max_size=10))
        body = draw(st.binary(max_size=40))
        return ("\n".join(["ply", *lines]) + "\n").encode() + body
    raw = bytearray(VALID_PLY[draw(st.sampled_from(["ascii", "binary"]))])
    for _ in range(draw(st.integers(0, 4))):
        raw[draw(st.integers(0, len(raw) - 1))] = draw(st.integers(0, 255))
    return bytes(raw[: draw(st.integers(0, len(raw)))])


HUGE = b"ply\nformat binary_little_endian 1.0\nelement vertex 99999999999999\n"
HUGE += b"property float x\nend_header\nabc"  # was a MemoryError (read() of ~400 TB)


@FAST
@given(ply_files())
@example(HUGE)
@example(b"ply\nformat ascii 1.0\nelement vertex 5\nproperty")  # was an IndexError
def test_ply_reader_gives_points_or_a_ply_error(scratch, raw):
    from sim.ply import PlyError, read_ply

    p = scratch / "cloud.ply"
    p.write_bytes(raw)
    try:
        fields = read_ply(p)
    except PlyError as e:
        assert str(p) in str(e)
        return
    lengths = {len(v) for v in fields.values()}
    assert len(lengths) <= 1 and all(v.ndim == 1 for v in fields.values())


def test_valid_inputs_still_parse():
    """The strategies' seeds are valid inputs: the readers accept them unchanged."""
    from drogon.data.ethucy import parse_ethucy_text
    from sim.ply import read_ply

    assert parse_ethucy_text("10 1 2.5 3.0\n20 1 2.6 3.1\n").shape == (2, 5)
    with tempfile.TemporaryDirectory() as d:
        for fmt, raw in VALID_PLY.items():
            p = Path(d) / f"{fmt}.ply"
            p.write_bytes(raw)
            assert len(read_ply(p)["x"]) == 5, fmt
