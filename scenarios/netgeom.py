"""Geometry read from a SUMO ``.net.xml``: lanes, edges, junctions, connections.

A light, fast reader (ElementTree, no sumolib) used by the builder, the
importer, the static-scene maker and the preview. World frame, metres. Gzipped
nets (``.net.xml.gz``, as SUMO reads them natively) are read the same way: the
gzip magic bytes decide, not the file name.
"""

from __future__ import annotations

import gzip
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np


class NetError(ValueError):
    """A ``.net.xml`` file is unreadable, truncated, or not a SUMO network."""


@dataclass(frozen=True)
class Lane:
    """One lane.

    Attributes:
        id: lane id (``<edge>_<index>``).
        index: 0 = rightmost.
        width_m: lane width.
        shape_xy_m: ``(P, 2)`` float64 centre line in driving direction.
        allow: allowed vClasses (empty = all not disallowed).
        disallow: disallowed vClasses.
    """

    id: str
    index: int
    width_m: float
    shape_xy_m: np.ndarray
    allow: frozenset[str]
    disallow: frozenset[str]

    @property
    def pedestrian_only(self) -> bool:
        return self.allow == frozenset({"pedestrian"})

    def allows(self, vclass: str) -> bool:
        if self.allow and "all" not in self.allow:
            return vclass in self.allow
        return vclass not in self.disallow and "all" not in self.disallow


@dataclass(frozen=True)
class Edge:
    """One edge.

    Attributes:
        id: edge id.
        function: "" for normal edges, else "internal", "crossing", "walkingarea".
        from_node, to_node: junction ids ("" for internal edges).
        lanes: lanes, rightmost first.
        crossing_edges: for crossings, the edges the crossing spans.
    """

    id: str
    function: str
    from_node: str
    to_node: str
    lanes: tuple[Lane, ...]
    crossing_edges: tuple[str, ...] = ()

    @property
    def is_normal(self) -> bool:
        return self.function == ""

    def vehicle_lanes(self) -> tuple[Lane, ...]:
        return tuple(ln for ln in self.lanes if not ln.pedestrian_only)

    def allows_cars(self) -> bool:
        return any(ln.allows("passenger") for ln in self.lanes)

    def length_m(self) -> float:
        s = self.lanes[0].shape_xy_m
        return float(np.linalg.norm(np.diff(s, axis=0), axis=1).sum())


@dataclass(frozen=True)
class Junction:
    """One junction (node).

    Attributes:
        id: junction id.
        type: SUMO junction type ("traffic_light", "priority", "dead_end", ...).
        xy_m: ``(2,)`` position.
        shape_xy_m: ``(P, 2)`` outline (may be empty for degenerate junctions).
    """

    id: str
    type: str
    xy_m: np.ndarray
    shape_xy_m: np.ndarray

    @property
    def is_internal(self) -> bool:
        return self.type == "internal"


@dataclass(frozen=True)
class NetGeometry:
    """The parts of a SUMO net the scenario tools need.

    Attributes:
        edges: edge id -> :class:`Edge` (normal, crossing and walkingarea edges;
            internal vehicle edges are kept too, with function "internal").
        junctions: junction id -> :class:`Junction` (internal junctions dropped).
        connections: ``(from_edge, to_edge)`` pairs between normal edges.
        tls_ids: ids of traffic-light programs.
    """

    edges: dict[str, Edge]
    junctions: dict[str, Junction]
    connections: frozenset[tuple[str, str]]
    tls_ids: frozenset[str] = field(default_factory=frozenset)

    def normal_edges(self) -> list[Edge]:
        return [e for e in self.edges.values() if e.is_normal]

    def successors(self, edge_id: str) -> list[str]:
        return sorted(t for f, t in self.connections if f == edge_id)

    def bounds_xy_m(self) -> np.ndarray:
        """``(2, 2)`` [[xmin, ymin], [xmax, ymax]] of all lane shapes and junctions."""
        pts = [ln.shape_xy_m for e in self.edges.values() for ln in e.lanes]
        pts += [j.shape_xy_m for j in self.junctions.values() if len(j.shape_xy_m)]
        allp = np.concatenate(pts, axis=0)
        return np.stack([allp.min(axis=0), allp.max(axis=0)])


def parse_shape(s: str | None) -> np.ndarray:
    """Parse a SUMO shape string ``"x1,y1 x2,y2 ..."`` (z ignored) -> ``(P, 2)`` float64."""
    if not s:
        return np.zeros((0, 2))
    try:
        pts = [tuple(float(c) for c in p.split(",")[:2]) for p in s.split()]
    except ValueError:
        raise NetError(f"bad shape string {s[:60]!r}") from None
    return np.asarray(pts, dtype=np.float64).reshape(-1, 2)


def _split(s: str | None) -> frozenset[str]:
    return frozenset(s.split()) if s else frozenset()


GZIP_MAGIC = b"\x1f\x8b"


def net_bytes(path: str | Path) -> bytes:
    """The XML text of a net file, plain or gzipped.

    Raises:
        FileNotFoundError: no such file.
        NetError: a gzip stream that is truncated or corrupt.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"net file {path} does not exist")
    data = path.read_bytes()
    if data[:2] != GZIP_MAGIC:
        return data
    try:
        return gzip.decompress(data)
    except (OSError, EOFError) as e:
        raise NetError(
            f"{path} is a gzip file but cannot be decompressed (truncated?): {e}"
        ) from None


def read_net(path: str | Path) -> NetGeometry:
    """Read a SUMO ``.net.xml`` (or a gzipped ``.net.xml.gz``).

    Raises:
        FileNotFoundError: no such file.
        NetError: not XML, truncated XML or gzip, or a root element other than ``<net>``.
    """
    path = Path(path)
    try:
        root = ET.fromstring(net_bytes(path))
    except ET.ParseError as e:
        raise NetError(f"{path} is not well-formed XML (truncated or corrupt?): {e}") from None
    if root.tag != "net":
        raise NetError(
            f"{path} is XML but not a SUMO network: root element <{root.tag}>, expected <net>"
        )
    edges: dict[str, Edge] = {}
    for e in root.iter("edge"):
        lanes = []
        for ln in e.iter("lane"):
            try:
                lanes.append(
                    Lane(
                        id=ln.attrib["id"],
                        index=int(ln.attrib.get("index", len(lanes))),
                        width_m=float(ln.attrib.get("width", 3.2)),
                        shape_xy_m=parse_shape(ln.attrib.get("shape")),
                        allow=_split(ln.attrib.get("allow")),
                        disallow=_split(ln.attrib.get("disallow")),
                    )
                )
            except (KeyError, ValueError) as err:
                raise NetError(
                    f"{path}: bad <lane> in edge {e.attrib.get('id')!r}: {err}"
                ) from None
        lanes = [ln for ln in lanes if len(ln.shape_xy_m) >= 2]
        if not lanes or "id" not in e.attrib:
            continue
        edges[e.attrib["id"]] = Edge(
            id=e.attrib["id"],
            function=e.attrib.get("function", ""),
            from_node=e.attrib.get("from", ""),
            to_node=e.attrib.get("to", ""),
            lanes=tuple(sorted(lanes, key=lambda ln: ln.index)),
            crossing_edges=tuple(e.attrib.get("crossingEdges", "").split()),
        )
    junctions: dict[str, Junction] = {}
    for j in root.iter("junction"):
        if j.attrib.get("type") == "internal" or "id" not in j.attrib:
            continue
        try:
            xy = np.array([float(j.attrib["x"]), float(j.attrib["y"])])
        except (KeyError, ValueError) as err:
            raise NetError(f"{path}: bad <junction> {j.attrib.get('id')!r}: {err}") from None
        junctions[j.attrib["id"]] = Junction(
            j.attrib["id"], j.attrib.get("type", ""), xy, parse_shape(j.attrib.get("shape"))
        )
    conns = set()
    for c in root.iter("connection"):
        f, t = c.attrib.get("from", ""), c.attrib.get("to", "")
        if f in edges and t in edges and edges[f].is_normal and edges[t].is_normal:
            conns.add((f, t))
    tls = frozenset(t.attrib["id"] for t in root.iter("tlLogic") if "id" in t.attrib)
    if not edges:
        raise NetError(f"{path}: the network has no edges")
    return NetGeometry(edges, junctions, frozenset(conns), tls)


def polyline_bearing_deg(shape_xy_m: np.ndarray, origin_xy_m: np.ndarray, dist_m: float) -> float:
    """Bearing (math degrees CCW from +x, in ``[0, 360)``) from ``origin`` to the point
    at ``dist_m`` along the polyline's end nearest ``origin`` (the polyline is walked
    away from the origin)."""
    s = shape_xy_m
    if np.linalg.norm(s[-1] - origin_xy_m) < np.linalg.norm(s[0] - origin_xy_m):
        s = s[::-1]
    seg = np.linalg.norm(np.diff(s, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    d = min(dist_m, cum[-1])
    i = int(np.clip(np.searchsorted(cum, d) - 1, 0, len(seg) - 1))
    t = 0.0 if seg[i] == 0 else (d - cum[i]) / seg[i]
    p = s[i] + t * (s[i + 1] - s[i])
    v = p - origin_xy_m
    if np.hypot(*v) < 1e-6:
        v = s[-1] - s[0]
    return float(np.degrees(np.arctan2(v[1], v[0])) % 360.0)
