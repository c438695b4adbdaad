"""Intersection zones as HID defines them (G = 5 for a four-way junction).

* Zone 0 is the intersection middle: the junction polygon of the net, buffered
  by :data:`MIDDLE_BUFFER_M`.
* Zones 1..n are the arms, numbered **clockwise** (seen from above, +y up).
  Zone 1 is the scenario's first arm (``ScenarioSpec.arms[0]``; for imported
  nets, the arm whose bearing is nearest north, i.e. math 90 deg, going
  clockwise from there). Each arm's zone is the angular sector around the
  junction centre bounded by the bisectors between its bearing and its two
  neighbours' bearings, out to the arm's radius (arm length + margin).
* Everything else is -1.

Zones relative to an ego: zone 1 is the ego's own approach arm, then clockwise;
0 stays 0 and -1 stays -1 (:meth:`Zones.relabel`).

``zones.json`` (schema 1)::

    {"schema_version": 1, "junction_id": "C", "centre_xy_m": [x, y],
     "middle_polygon_xy_m": [[x, y], ...],
     "arms": [{"zone": 1, "bearing_deg": 270.0, "radius_m": 110.0,
               "sector_lo_deg": ..., "sector_hi_deg": ...,
               "sector_polygon_xy_m": [[x, y], ...],
               "incoming_edges": [...], "outgoing_edges": [...]}, ...]}

Bearings are math degrees CCW from +x in ``[0, 360)``; a sector runs CCW from
``sector_lo_deg`` to ``sector_hi_deg``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

SCHEMA_VERSION = 1
MIDDLE_BUFFER_M = 1.0
"""The middle zone is the junction polygon grown by this much."""
RADIUS_MARGIN_M = 10.0
"""Arm sectors reach this far beyond the arm's length."""
_CHUNK = 1 << 15


@dataclass(frozen=True)
class ArmZone:
    """One arm's zone.

    Attributes:
        zone: zone id (1..n, clockwise).
        bearing_deg: arm direction from the centre, math degrees CCW from +x.
        radius_m: the sector's outer radius.
        sector_lo_deg, sector_hi_deg: the sector runs CCW from lo to hi (degrees).
        incoming_edges: edge ids driving towards the junction on this arm.
        outgoing_edges: edge ids driving away from the junction on this arm.
    """

    zone: int
    bearing_deg: float
    radius_m: float
    sector_lo_deg: float
    sector_hi_deg: float
    incoming_edges: tuple[str, ...]
    outgoing_edges: tuple[str, ...]


def clockwise_order(bearings_deg: list[float], first: int) -> list[int]:
    """Indices of ``bearings_deg`` in clockwise order starting at index ``first``."""
    b0 = bearings_deg[first]
    return sorted(range(len(bearings_deg)), key=lambda i: ((b0 - bearings_deg[i]) % 360.0, i))


def points_in_polygon(xy: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """Even-odd point-in-polygon test, vectorised.

    Args:
        xy: ``(N, 2)`` float points.
        polygon: ``(P, 2)`` float outline (closed or not).

    Returns:
        ``(N,)`` bool.
    """
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    poly = np.asarray(polygon, dtype=np.float64).reshape(-1, 2)
    out = np.zeros(len(xy), dtype=bool)
    if len(poly) < 3 or len(xy) == 0:
        return out
    lo, hi = poly.min(axis=0), poly.max(axis=0)
    cand = np.flatnonzero(np.all((xy >= lo) & (xy <= hi), axis=1))
    x0, y0 = poly[:, 0], poly[:, 1]
    x1, y1 = np.roll(x0, -1), np.roll(y0, -1)
    dy = y1 - y0
    dy = np.where(dy == 0.0, 1e-300, dy)
    for s in range(0, len(cand), _CHUNK):
        idx = cand[s : s + _CHUNK]
        px, py = xy[idx, 0:1], xy[idx, 1:2]  # (n, 1)
        crosses = (y0 > py) != (y1 > py)  # (n, P)
        x_at = x0 + (py - y0) * (x1 - x0) / dy  # (n, P)
        out[idx] = (np.count_nonzero(crosses & (px < x_at), axis=1) % 2) == 1
    return out


def _sector_polygon(centre, lo_deg, hi_deg, radius_m, step_deg=5.0) -> np.ndarray:
    span = (hi_deg - lo_deg) % 360.0
    k = max(2, int(np.ceil(span / step_deg)) + 1)
    a = np.radians(lo_deg + np.linspace(0.0, span, k))
    arc = centre + radius_m * np.stack([np.cos(a), np.sin(a)], axis=1)
    return np.concatenate([centre[None], arc], axis=0)


class Zones:
    """Point -> zone lookup for one junction.

    Attributes:
        junction_id: the junction's id in the net.
        centre_xy_m: ``(2,)`` junction centre.
        middle_polygon_xy_m: ``(P, 2)`` zone-0 outline.
        arms: the arm zones, in zone order (zone 1 first).
    """

    def __init__(
        self,
        junction_id: str,
        centre_xy_m: np.ndarray,
        middle_polygon_xy_m: np.ndarray,
        arms: tuple[ArmZone, ...],
    ) -> None:
        if len(arms) < 2:
            raise ValueError(f"zones need at least 2 arms, got {len(arms)}")
        if [a.zone for a in arms] != list(range(1, len(arms) + 1)):
            raise ValueError(f"arm zones must be 1..n in order, got {[a.zone for a in arms]}")
        self.junction_id = junction_id
        self.centre_xy_m = np.asarray(centre_xy_m, dtype=np.float64).reshape(2)
        self.middle_polygon_xy_m = np.asarray(middle_polygon_xy_m, dtype=np.float64).reshape(-1, 2)
        self.arms = tuple(arms)
        # Sector lookup table: arms sorted by the CCW position of their sector start.
        lo = np.array([a.sector_lo_deg for a in arms]) % 360.0
        order = np.argsort(lo, kind="stable")
        self._base_deg = float(lo[order[0]])
        span = np.array([(a.sector_hi_deg - a.sector_lo_deg) % 360.0 for a in arms])[order]
        self._upper = np.cumsum(span)
        self._upper[-1] = 360.0 + 1e-9
        self._zone_by_slot = np.array([arms[i].zone for i in order], dtype=np.int8)
        self._radius_by_slot = np.array([arms[i].radius_m for i in order])
        self._edge_arm: dict[str, int] = {}
        for a in arms:
            for e in a.incoming_edges + a.outgoing_edges:
                self._edge_arm[e] = a.zone

    @property
    def num_arms(self) -> int:
        return len(self.arms)

    @property
    def num_zones(self) -> int:
        """G: the middle plus one zone per arm."""
        return len(self.arms) + 1

    @staticmethod
    def from_bearings(
        junction_id: str,
        centre_xy_m: np.ndarray,
        middle_polygon_xy_m: np.ndarray,
        bearings_deg: list[float],
        radii_m: list[float],
        incoming_edges: list[tuple[str, ...]],
        outgoing_edges: list[tuple[str, ...]],
    ) -> Zones:
        """Zones from arm bearings given **in zone order** (clockwise from zone 1).

        Sector bounds are the bisectors between neighbouring bearings.
        """
        n = len(bearings_deg)
        b = [float(x) % 360.0 for x in bearings_deg]
        arms = []
        for k in range(n):
            cw_next = b[(k + 1) % n]  # clockwise neighbour (smaller CCW angle)
            ccw_next = b[(k - 1) % n]  # counter-clockwise neighbour
            gap_cw = (b[k] - cw_next) % 360.0 or 360.0
            gap_ccw = (ccw_next - b[k]) % 360.0 or 360.0
            lo = (b[k] - gap_cw / 2.0) % 360.0
            hi = (b[k] + gap_ccw / 2.0) % 360.0
            arms.append(
                ArmZone(
                    zone=k + 1,
                    bearing_deg=b[k],
                    radius_m=float(radii_m[k]),
                    sector_lo_deg=round(lo, 6),
                    sector_hi_deg=round(hi, 6),
                    incoming_edges=tuple(incoming_edges[k]),
                    outgoing_edges=tuple(outgoing_edges[k]),
                )
            )
        return Zones(junction_id, centre_xy_m, middle_polygon_xy_m, tuple(arms))

    def zone_of(self, xy: np.ndarray) -> np.ndarray:
        """Absolute zone of world points.

        Args:
            xy: ``(..., 2)`` float world positions, metres.

        Returns:
            ``(...)`` int8: 0 middle, 1..n arm, -1 outside every zone.
        """
        xy = np.asarray(xy, dtype=np.float64)
        if xy.shape[-1] != 2:
            raise ValueError(f"zone_of expects (..., 2) points, got shape {xy.shape}")
        batch = xy.shape[:-1]
        p = xy.reshape(-1, 2)
        d = p - self.centre_xy_m
        r = np.hypot(d[:, 0], d[:, 1])
        ang = (np.degrees(np.arctan2(d[:, 1], d[:, 0])) - self._base_deg) % 360.0
        slot = np.minimum(np.searchsorted(self._upper, ang, side="right"), self.num_arms - 1)
        z = np.where(r <= self._radius_by_slot[slot], self._zone_by_slot[slot], -1).astype(np.int8)
        z[points_in_polygon(p, self.middle_polygon_xy_m)] = 0
        return z.reshape(batch)

    def arm_of_edge(self, edge_id: str) -> int:
        """Zone of the arm an edge belongs to.

        Returns:
            1..n for an arm edge, 0 for an internal edge of this junction
            (``:<junction_id>_...``), -1 for any other edge.
        """
        z = self._edge_arm.get(edge_id)
        if z is not None:
            return z
        if edge_id.startswith(f":{self.junction_id}_"):
            return 0
        return -1

    def relabel(self, zone: np.ndarray | int, ego_arm: np.ndarray | int) -> np.ndarray:
        """Absolute zones -> zones relative to an ego's approach arm.

        Relative zone 1 is ``ego_arm``, then clockwise; 0 and -1 are kept.

        Args:
            zone: ``(...)`` int absolute zones (-1..n).
            ego_arm: int or array broadcastable to ``zone``: the ego's absolute
                approach arm, 1..n.

        Returns:
            ``(...)`` int8 relative zones.

        Raises:
            ValueError: an ``ego_arm`` outside 1..n, or a zone outside -1..n.
        """
        z = np.asarray(zone, dtype=np.int64)
        e = np.asarray(ego_arm, dtype=np.int64)
        n = self.num_arms
        if np.any((e < 1) | (e > n)):
            raise ValueError(f"ego_arm must be in 1..{n}, got {np.unique(e).tolist()}")
        if np.any((z < -1) | (z > n)):
            raise ValueError(f"zones must be in -1..{n}, got {np.unique(z).tolist()}")
        rel = (z - e) % n + 1
        return np.where(z >= 1, rel, z).astype(np.int8)

    def sector_polygon(self, zone: int) -> np.ndarray:
        """``(P, 2)`` outline of an arm's sector (for display)."""
        a = self.arms[zone - 1]
        return _sector_polygon(self.centre_xy_m, a.sector_lo_deg, a.sector_hi_deg, a.radius_m)

    def to_json(self) -> dict:
        return {
            "schema_version": SCHEMA_VERSION,
            "junction_id": self.junction_id,
            "centre_xy_m": self.centre_xy_m.round(4).tolist(),
            "middle_polygon_xy_m": self.middle_polygon_xy_m.round(4).tolist(),
            "arms": [
                {
                    "zone": a.zone,
                    "bearing_deg": round(a.bearing_deg, 6),
                    "radius_m": round(a.radius_m, 4),
                    "sector_lo_deg": a.sector_lo_deg,
                    "sector_hi_deg": a.sector_hi_deg,
                    "sector_polygon_xy_m": self.sector_polygon(a.zone).round(4).tolist(),
                    "incoming_edges": list(a.incoming_edges),
                    "outgoing_edges": list(a.outgoing_edges),
                }
                for a in self.arms
            ],
        }

    @staticmethod
    def from_json(d: dict) -> Zones:
        if d.get("schema_version") != SCHEMA_VERSION:
            raise ValueError(
                f"zones schema_version {d.get('schema_version')!r} is not {SCHEMA_VERSION}"
            )
        arms = tuple(
            ArmZone(
                zone=int(a["zone"]),
                bearing_deg=float(a["bearing_deg"]),
                radius_m=float(a["radius_m"]),
                sector_lo_deg=float(a["sector_lo_deg"]),
                sector_hi_deg=float(a["sector_hi_deg"]),
                incoming_edges=tuple(a["incoming_edges"]),
                outgoing_edges=tuple(a["outgoing_edges"]),
            )
            for a in d["arms"]
        )
        return Zones(
            d["junction_id"],
            np.asarray(d["centre_xy_m"]),
            np.asarray(d["middle_polygon_xy_m"]),
            arms,
        )

    def save(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(self.to_json()))

    @staticmethod
    def load(path: str | Path) -> Zones:
        """Read ``zones.json``.

        Raises:
            FileNotFoundError: no such file.
            ValueError: wrong schema version or malformed content.
        """
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"zones file {path} does not exist")
        try:
            return Zones.from_json(json.loads(path.read_text()))
        except (KeyError, TypeError, json.JSONDecodeError) as e:
            raise ValueError(f"{path}: malformed zones file: {e!r}") from None


def middle_polygon(junction_shape_xy_m: np.ndarray, centre_xy_m: np.ndarray) -> np.ndarray:
    """Zone-0 outline: the junction shape grown by :data:`MIDDLE_BUFFER_M` (shapely).

    A degenerate shape (fewer than 3 points) gives a 6 m disc around the centre.
    """
    from shapely.geometry import Point, Polygon

    if len(junction_shape_xy_m) >= 3:
        poly = Polygon(junction_shape_xy_m).buffer(0)
        if poly.is_empty or poly.area < 1.0:
            poly = Point(*centre_xy_m).buffer(6.0)
        elif poly.geom_type != "Polygon":
            poly = max(poly.geoms, key=lambda g: g.area)
    else:
        poly = Point(*centre_xy_m).buffer(6.0)
    grown = poly.buffer(MIDDLE_BUFFER_M, quad_segs=2, join_style="mitre").simplify(0.05)
    return np.asarray(grown.exterior.coords, dtype=np.float64)[:-1]
