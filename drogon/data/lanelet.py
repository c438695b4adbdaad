"""Lanelet2 maps (``.osm``) read from the OSM XML directly (no lanelet2 package).

* **Nodes** give metric map coordinates from their ``local_x``/``local_y`` tags
  (or ``x``/``y``) when present, else from ``lat``/``lon`` projected with UTM
  relative to an origin, as the INTERACTION devkit does
  (``LL2XYProjector(lat_origin=0, lon_origin=0)``: the UTM zone of the origin's
  longitude, coordinates minus the origin's own projection). The transverse
  Mercator series is Snyder's (USGS PP 1395, eqs. 8-9/8-10; mm-accurate within
  a few degrees of the central meridian).
* **Ways** are node polylines with tags (``type`` = ``line_thin``,
  ``line_thick``, ``curbstone``, ``virtual``, ...).
* **Lanelets** are relations with ``type=lanelet`` and ``left``/``right``
  way members. The drivable polygon of a lanelet is its left bound followed
  by its right bound reversed; a right bound stored in the opposite
  direction (its start nearer the left bound's end) is flipped first.
  Lanelets whose ``subtype`` is a walking area (``crosswalk``, ``walkway``,
  ``stairs``) are not drivable; a missing subtype counts as ``road``.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from drogon.data.errors import DataFormatError, DataNotFoundError

WGS84_A_M = 6378137.0
WGS84_F = 1.0 / 298.257223563
UTM_K0 = 0.9996
NOT_DRIVABLE_SUBTYPES = frozenset({"crosswalk", "walkway", "stairs"})
PAINT_TYPES = frozenset({"line_thin", "line_thick"})
CURB_TYPES = frozenset({"curbstone"})


def utm_zone(lon_deg: float) -> int:
    """UTM zone number (1..60) of a longitude."""
    return int(math.floor((lon_deg + 180.0) / 6.0)) % 60 + 1


def transverse_mercator(
    lat_deg: np.ndarray, lon_deg: np.ndarray, lon0_deg: float, k0: float = UTM_K0
) -> tuple[np.ndarray, np.ndarray]:
    """Ellipsoidal (WGS84) transverse Mercator, metres (no false easting/northing)."""
    a, f = WGS84_A_M, WGS84_F
    e2 = f * (2.0 - f)
    ep2 = e2 / (1.0 - e2)
    phi = np.radians(np.asarray(lat_deg, np.float64))
    lam = np.radians(np.asarray(lon_deg, np.float64) - lon0_deg)
    s, c = np.sin(phi), np.cos(phi)
    n = a / np.sqrt(1.0 - e2 * s * s)
    t = np.tan(phi) ** 2
    cc = ep2 * c * c
    aa = lam * c
    e4, e6 = e2 * e2, e2 * e2 * e2
    m = a * (
        (1 - e2 / 4 - 3 * e4 / 64 - 5 * e6 / 256) * phi
        - (3 * e2 / 8 + 3 * e4 / 32 + 45 * e6 / 1024) * np.sin(2 * phi)
        + (15 * e4 / 256 + 45 * e6 / 1024) * np.sin(4 * phi)
        - (35 * e6 / 3072) * np.sin(6 * phi)
    )
    x = (
        k0
        * n
        * (aa + (1 - t + cc) * aa**3 / 6 + (5 - 18 * t + t * t + 72 * cc - 58 * ep2) * aa**5 / 120)
    )
    y = k0 * (
        m
        + n
        * np.tan(phi)
        * (
            aa**2 / 2
            + (5 - t + 9 * cc + 4 * cc * cc) * aa**4 / 24
            + (61 - 58 * t + t * t + 600 * cc - 330 * ep2) * aa**6 / 720
        )
    )
    return x, y


def latlon_to_local(
    lat_deg: np.ndarray, lon_deg: np.ndarray, lat0_deg: float = 0.0, lon0_deg: float = 0.0
) -> np.ndarray:
    """UTM coordinates relative to an origin's, in the origin's zone: ``(N, 2)`` metres."""
    cm = (utm_zone(lon0_deg) - 1) * 6.0 - 180.0 + 3.0
    x, y = transverse_mercator(lat_deg, lon_deg, cm)
    x0, y0 = transverse_mercator(np.array([lat0_deg]), np.array([lon0_deg]), cm)
    return np.stack([x - x0[0], y - y0[0]], axis=-1)


@dataclass(frozen=True)
class Way:
    """A polyline of the map: ``xy_m (P, 2)`` and its tags."""

    way_id: int
    xy_m: np.ndarray
    tags: dict[str, str]


@dataclass(frozen=True)
class Lanelet:
    """One lanelet: bounds oriented along the lanelet, map frame, metres.

    Attributes:
        lanelet_id: relation id.
        left_m: ``(P, 2)`` left bound.
        right_m: ``(Q, 2)`` right bound, flipped if stored against the left bound.
        subtype: ``road``, ``crosswalk``, ...
        tags: all relation tags.
    """

    lanelet_id: int
    left_m: np.ndarray
    right_m: np.ndarray
    subtype: str
    tags: dict[str, str]

    @property
    def drivable(self) -> bool:
        return self.subtype not in NOT_DRIVABLE_SUBTYPES

    @property
    def polygon_m(self) -> np.ndarray:
        """``(P + Q, 2)`` outline: left bound, then the right bound reversed."""
        return np.concatenate([self.left_m, self.right_m[::-1]])

    def centreline_m(self, num: int = 20) -> np.ndarray:
        """``(num, 2)`` mean of the two bounds resampled by arc length."""
        return 0.5 * (_resample(self.left_m, num) + _resample(self.right_m, num))


@dataclass(frozen=True)
class LaneletMap:
    """The parsed map: ways and lanelets, metric map frame."""

    path: str
    ways: dict[int, Way]
    lanelets: tuple[Lanelet, ...]

    def drivable_polygons(self) -> list[np.ndarray]:
        """Outlines of the drivable lanelets (see module docstring)."""
        return [ll.polygon_m for ll in self.lanelets if ll.drivable]

    def centrelines(self) -> list[np.ndarray]:
        """Centrelines of the drivable lanelets (for zone derivation)."""
        return [ll.centreline_m() for ll in self.lanelets if ll.drivable]

    def lines_of_type(self, types: frozenset[str]) -> list[np.ndarray]:
        """Polylines of the ways whose ``type`` tag is in ``types``."""
        return [w.xy_m for w in self.ways.values() if w.tags.get("type") in types]

    def bounds_xy_m(self) -> np.ndarray:
        """``(2, 2)`` [[xmin, ymin], [xmax, ymax]] over all ways."""
        pts = (
            np.concatenate([w.xy_m for w in self.ways.values()]) if self.ways else np.zeros((1, 2))
        )
        return np.stack([pts.min(axis=0), pts.max(axis=0)])


def _resample(p: np.ndarray, num: int) -> np.ndarray:
    p = np.asarray(p, np.float64)
    if len(p) == 1:
        return np.repeat(p, num, axis=0)
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(p, axis=0).T))])
    if s[-1] <= 0:
        return np.repeat(p[:1], num, axis=0)
    u = np.linspace(0.0, s[-1], num)
    return np.stack([np.interp(u, s, p[:, 0]), np.interp(u, s, p[:, 1])], axis=-1)


def _tags(el: ET.Element) -> dict[str, str]:
    return {t.get("k", ""): t.get("v", "") for t in el.findall("tag")}


def _int(value: str | None, what: str, path: Path) -> int:
    try:
        return int(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise DataFormatError(path, f"{what} must be an integer, got {value!r}") from None


def read_lanelet_map(path: str | Path, lat0_deg: float = 0.0, lon0_deg: float = 0.0) -> LaneletMap:
    """Parse a Lanelet2 ``.osm`` file.

    Args:
        path: the map.
        lat0_deg, lon0_deg: projection origin for nodes without local x/y tags
            (INTERACTION: 0, 0).

    Raises:
        DataNotFoundError: no such file.
        DataFormatError: invalid XML (with line), a node without coordinates,
            a way or lanelet referencing a missing element, a lanelet without
            a left or right bound.
    """
    path = Path(path)
    if not path.is_file():
        raise DataNotFoundError(f"Lanelet2 map not found: {path}")
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as e:
        raise DataFormatError(path, f"invalid OSM XML: {e}", e.position[0]) from None
    if root.tag != "osm":
        raise DataFormatError(path, f"root element is <{root.tag}>, expected <osm>")
    ids, local, latlon, has_local = [], [], [], []
    for n in root.iter("node"):
        nid = _int(n.get("id"), "node id", path)
        tags = _tags(n)
        lx = tags.get("local_x", tags.get("x"))
        ly = tags.get("local_y", tags.get("y"))
        try:
            if lx is not None and ly is not None:
                local.append((float(lx), float(ly)))
                latlon.append((0.0, 0.0))
                has_local.append(True)
            else:
                latlon.append((float(n.get("lat")), float(n.get("lon"))))  # type: ignore[arg-type]
                local.append((0.0, 0.0))
                has_local.append(False)
        except (TypeError, ValueError):
            raise DataFormatError(
                path, f"node {nid} has no numeric local_x/local_y or lat/lon"
            ) from None
        (a, b) = local[-1] if has_local[-1] else latlon[-1]
        if not (math.isfinite(a) and math.isfinite(b)) or (
            not has_local[-1] and not (abs(a) <= 90.0 and abs(b) <= 180.0)
        ):
            raise DataFormatError(
                path,
                f"node {nid} has coordinates {a!r}, {b!r}: expected finite local_x/local_y, "
                "or lat in [-90, 90] and lon in [-180, 180]",
            )
        ids.append(nid)
    if not ids:
        raise DataFormatError(path, "no <node> elements")
    xy = np.asarray(local, np.float64)
    ll = np.asarray(latlon, np.float64)
    proj = ~np.asarray(has_local)
    if proj.any():
        xy[proj] = latlon_to_local(ll[proj, 0], ll[proj, 1], lat0_deg, lon0_deg)
    node_xy = dict(zip(ids, xy, strict=True))
    ways: dict[int, Way] = {}
    for w in root.iter("way"):
        wid = _int(w.get("id"), "way id", path)
        refs = [_int(nd.get("ref"), f"way {wid} node ref", path) for nd in w.findall("nd")]
        missing = [r for r in refs if r not in node_xy]
        if missing:
            raise DataFormatError(path, f"way {wid} references missing node(s) {missing[:5]}")
        if not refs:
            raise DataFormatError(path, f"way {wid} has no nodes")
        ways[wid] = Way(wid, np.stack([node_xy[r] for r in refs]), _tags(w))
    lanelets = []
    for r in root.iter("relation"):
        tags = _tags(r)
        if tags.get("type") != "lanelet":
            continue
        rid = _int(r.get("id"), "relation id", path)
        bounds: dict[str, int] = {}
        for m in r.findall("member"):
            if m.get("type") == "way" and m.get("role") in ("left", "right"):
                bounds[m.get("role")] = _int(m.get("ref"), f"lanelet {rid} member ref", path)  # type: ignore[index]
        for role in ("left", "right"):
            if role not in bounds:
                raise DataFormatError(path, f"lanelet {rid} has no {role} bound way")
            if bounds[role] not in ways:
                raise DataFormatError(
                    path, f"lanelet {rid} references missing {role} way {bounds[role]}"
                )
        left = ways[bounds["left"]].xy_m
        right = ways[bounds["right"]].xy_m
        same = np.hypot(*(left[0] - right[0])) + np.hypot(*(left[-1] - right[-1]))
        flip = np.hypot(*(left[0] - right[-1])) + np.hypot(*(left[-1] - right[0]))
        if flip < same:
            right = right[::-1]
        lanelets.append(Lanelet(rid, left, right, tags.get("subtype", "road"), tags))
    return LaneletMap(str(path), ways, tuple(lanelets))
