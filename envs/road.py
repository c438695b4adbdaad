"""The road as the closed loop sees it: ego routes, their centre-line paths, the drivable area.

Built once per scenario folder from the net (``.net.xml``), the zones and the
demand's routes (``.rou.xml``); pure numpy + ElementTree, no SUMO.

* :class:`LanePath` is a polyline with arc length: the centre line the ego follows
  along its route (lane shapes joined through the junction's internal lanes).
* :class:`EgoRoute` is a route from one arm to another (edge ids, zones) plus the
  arc lengths where its path enters and leaves the junction.
* :class:`DrivableArea` is a raster of the vehicle lanes and junction shapes with
  the distance (m) from every non-drivable cell to the nearest drivable one.

World frame, metres.
"""

from __future__ import annotations

import functools
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from envs import fastgeom
from scenarios.files import ScenarioFiles
from scenarios.netgeom import NetGeometry, read_net
from scenarios.zones import Zones

DRIVABLE_RES_M = 0.2
"""Cell size of the drivable-area raster (m)."""
DRIVABLE_MARGIN_M = 20.0
"""The raster reaches this far beyond the net's bounds (m)."""


class RoadError(ValueError):
    """The scenario's net or routes do not give a usable ego route."""


# ---------------------------------------------------------------------- paths
@dataclass(frozen=True)
class LanePath:
    """A centre-line polyline with arc length.

    Attributes:
        xy_m: ``(P, 2)`` float64 points, world frame, metres (consecutive points distinct).
        s_m: ``(P,)`` float64 arc length at each point, ``s_m[0] = 0``.
        lane_ids: lanes the path runs along, in order.
    """

    xy_m: np.ndarray
    s_m: np.ndarray
    lane_ids: tuple[str, ...] = ()

    @staticmethod
    def from_points(xy_m: np.ndarray, lane_ids: tuple[str, ...] = ()) -> LanePath:
        p = np.asarray(xy_m, dtype=np.float64).reshape(-1, 2)
        if len(p) < 2:
            raise RoadError(f"a path needs at least 2 points, got {len(p)}")
        keep = np.concatenate([[True], np.linalg.norm(np.diff(p, axis=0), axis=1) > 1e-6])
        p = p[keep]
        if len(p) < 2:
            raise RoadError("a path needs at least 2 distinct points")
        s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])
        return LanePath(p, s, tuple(lane_ids))

    @property
    def length_m(self) -> float:
        return float(self.s_m[-1])

    def point_at(self, s_m: np.ndarray | float) -> np.ndarray:
        """Points at arc lengths ``s_m`` (``(...)`` -> ``(..., 2)``); beyond the ends the
        first/last segment is extended in a straight line."""
        s = np.asarray(s_m, dtype=np.float64)
        i = np.clip(np.searchsorted(self.s_m, s, side="right") - 1, 0, len(self.s_m) - 2)
        seg = self.s_m[i + 1] - self.s_m[i]
        t = (s - self.s_m[i]) / seg
        return self.xy_m[i] + t[..., None] * (self.xy_m[i + 1] - self.xy_m[i])

    def heading_at(self, s_m: np.ndarray | float) -> np.ndarray:
        """Tangent direction (rad, CCW from +x) at arc lengths ``s_m``."""
        s = np.asarray(s_m, dtype=np.float64)
        i = np.clip(np.searchsorted(self.s_m, s, side="right") - 1, 0, len(self.s_m) - 2)
        d = self.xy_m[i + 1] - self.xy_m[i]
        return np.arctan2(d[..., 1], d[..., 0])

    def project_near(self, xy_m: np.ndarray, s_lo_m: float, s_hi_m: float) -> tuple[float, float]:
        """:meth:`project` of one point restricted to the part ``[s_lo_m, s_hi_m]``:
        (arc length, signed lateral distance); compiled
        (:func:`envs.fastgeom.project_near`, = :meth:`project_near_reference`)."""
        return fastgeom.project_near(self.xy_m, self.s_m, xy_m, s_lo_m, s_hi_m)

    def project_near_reference(
        self, xy_m: np.ndarray, s_lo_m: float, s_hi_m: float
    ) -> tuple[float, float]:
        """Plain-Python reference of :meth:`project_near` (over the few segments there)."""
        sm = self.s_m
        i0 = max(int(np.searchsorted(sm, s_lo_m, side="right")) - 1, 0)
        i1 = min(int(np.searchsorted(sm, s_hi_m, side="left")) + 1, len(sm))
        i1 = max(i1, i0 + 2)
        if i1 > len(sm):
            i0, i1 = len(sm) - 2, len(sm)
        pts = self.xy_m[i0:i1].tolist()
        qx, qy = float(xy_m[0]), float(xy_m[1])
        best = (math.inf, 0.0, 0.0)
        for j in range(len(pts) - 1):
            ax, ay = pts[j]
            dx, dy = pts[j + 1][0] - ax, pts[j + 1][1] - ay
            ll = dx * dx + dy * dy
            rx, ry = qx - ax, qy - ay
            t = min(max((rx * dx + ry * dy) / ll, 0.0), 1.0)
            ex, ey = rx - t * dx, ry - t * dy
            d2 = ex * ex + ey * ey
            if d2 < best[0]:
                s = float(sm[i0 + j]) + t * math.sqrt(ll)
                best = (d2, s, math.copysign(math.sqrt(d2), dx * ry - dy * rx))
        return best[1], best[2]

    def project(self, xy_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Nearest point on the path.

        Args:
            xy_m: ``(..., 2)`` world points.

        Returns:
            ``s_m`` ``(...)`` arc length of the nearest path point, and ``lateral_m``
            ``(...)`` signed distance (positive = left of the path).
        """
        q = np.asarray(xy_m, dtype=np.float64)
        a = self.xy_m[:-1]  # (S, 2)
        d = self.xy_m[1:] - a  # (S, 2)
        ll = np.einsum("sk,sk->s", d, d)
        rel = q[..., None, :] - a  # (..., S, 2)
        t = np.clip(np.einsum("...sk,sk->...s", rel, d) / ll, 0.0, 1.0)  # (..., S)
        foot = a + t[..., None] * d
        dist2 = np.sum((q[..., None, :] - foot) ** 2, axis=-1)
        k = np.argmin(dist2, axis=-1)  # (...)
        tk = np.take_along_axis(t, k[..., None], -1)[..., 0]
        s = self.s_m[k] + tk * np.sqrt(ll[k])
        dk = d[k]
        rk = np.take_along_axis(rel, k[..., None, None], -2)[..., 0, :]
        cross = dk[..., 0] * rk[..., 1] - dk[..., 1] * rk[..., 0]
        lat = np.sign(cross) * np.sqrt(np.take_along_axis(dist2, k[..., None], -1)[..., 0])
        return s, lat


def keep_to_lane(
    path: LanePath, width_m: float, samples_xy_m: np.ndarray, now_xy_m: np.ndarray
) -> np.ndarray:
    """Predicted samples of an agent on the lane ``path`` with their drift within the lane
    removed: a map prior (vehicles hold the centre of their lane unless they change it).

    A sample that leaves the lane sideways (``|lateral| >= width_m / 2`` before the lane's
    end: a lane change) is kept as it is. Every other sample is moved, at each step while
    it is on the lane, to its arc length on the centre line at the agent's lateral
    offset now; past the lane's end (into the junction) it keeps the last step's shift,
    so its path stays continuous and its progress along the lane is the model's.

    Args:
        path: the lane's centre line; width_m: its width.
        samples_xy_m: ``(K, T, 2)`` world-frame samples.
        now_xy_m: ``(2,)`` the agent's centre now.

    Returns:
        ``(K, T, 2)`` float64 samples.
    """
    xy = np.asarray(samples_xy_m, np.float64)
    k, t = xy.shape[:2]
    s, lat = path.project(xy)  # (K, T)
    _, lat0 = path.project(np.asarray(now_xy_m, np.float64))
    on = s < path.length_m - 1e-6  # before the lane's end (a point past it projects onto it)
    sideways = on & (np.abs(lat) >= 0.5 * width_m)
    out_of_lane = ~on | sideways
    first_out = np.where(out_of_lane.any(axis=1), out_of_lane.argmax(axis=1), t)  # (K,)
    keep = ~sideways.any(axis=1) & (first_out > 0)
    if not keep.any():
        return xy
    h = path.heading_at(s)
    normal = np.stack([-np.sin(h), np.cos(h)], axis=-1)  # left of the lane
    moved = path.point_at(s) + float(lat0) * normal  # (K, T, 2)
    steps = np.arange(t)[None, :]
    in_lane = steps < first_out[:, None]  # (K, T)
    last = np.clip(first_out - 1, 0, t - 1)
    shift_last = (moved - xy)[np.arange(k), last]  # (K, 2)
    shift = np.where(in_lane[..., None], moved - xy, shift_last[:, None])
    out = xy.copy()
    out[keep] += shift[keep]
    return out


EXIT_MIN_POINTS = 3
""":func:`sample_exits` judges a sample by at least this many of its points past its lane's end."""


def sample_connections(
    path: LanePath,
    width_m: float,
    connections: tuple[Connection, ...],
    samples_xy_m: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """The connection by which each predicted sample of an agent on the lane ``path``
    crosses the junction: the one (of any lane of its edge) whose path its points past the
    lane's end keep nearest to on average.

    A sample that leaves the lane sideways before its end (a lane change, as
    :func:`keep_to_lane` tells it), or has fewer than :data:`EXIT_MIN_POINTS` points past
    the end, is not judged.

    Args:
        path, width_m: the agent's lane; connections: every connection from the lanes
            of its edge (:meth:`RoadMap.connections_from_edge`).
        samples_xy_m: ``(K, T, 2)`` world-frame samples.

    Returns:
        ``(K,)`` int indices into ``connections`` (-1 where not judged) and ``(K,)`` the
        mean distance (m) of the judged samples' points past the lane's end from that
        connection's path (inf where not judged).
    """
    xy = np.asarray(samples_xy_m, np.float64)
    idx = np.full(xy.shape[0], -1, np.int64)
    mean_m = np.full(xy.shape[0], np.inf)
    if not connections:
        return idx, mean_m
    s, lat = path.project(xy)  # (K, T)
    on = s < path.length_m - 1e-6
    sideways = (on & (np.abs(lat) >= 0.5 * width_m)).any(axis=1)
    past = ~on  # (K, T)
    judged = ~sideways & (past.sum(axis=1) >= EXIT_MIN_POINTS)
    if not judged.any():
        return idx, mean_m
    dist = np.stack([np.abs(c.path.project(xy)[1]) for c in connections])  # (C, K, T)
    mean = (dist * past[None]).sum(axis=2) / np.maximum(past.sum(axis=1), 1)[None]  # (C, K)
    best = np.argmin(mean, axis=0)
    idx[judged] = best[judged]
    mean_m[judged] = mean[best, np.arange(xy.shape[0])][judged]
    return idx, mean_m


def sample_exits(
    path: LanePath,
    width_m: float,
    connections: tuple[Connection, ...],
    samples_xy_m: np.ndarray,
) -> np.ndarray:
    """The arm by which each predicted sample of an agent on the lane ``path`` leaves the
    junction: the exit of its connection (:func:`sample_connections`).

    Returns:
        ``(K,)`` int exit arm zones; -1 where not judged.
    """
    idx, _ = sample_connections(path, width_m, connections, samples_xy_m)
    if not connections:
        return idx
    arms = np.array([c.exit_arm for c in connections])
    return np.where(idx >= 0, arms[np.maximum(idx, 0)], -1)


def _follow_path(
    path: LanePath, xy_m: np.ndarray, lat0_m: float, eligible: np.ndarray
) -> np.ndarray:
    """Samples ``xy_m`` ``(K, T, 2)`` with their ``eligible`` points ``(K, T)`` moved onto
    ``path`` at their arc length, ``lat0_m`` to its left, while they project before its end;
    an eligible point past the end keeps the shift of the last point moved before it (so
    the sample stays continuous), and one with no moved point before it is unchanged."""
    k, t = xy_m.shape[:2]
    s, _ = path.project(xy_m)  # (K, T)
    h = path.heading_at(s)
    moved = path.point_at(s) + lat0_m * np.stack([-np.sin(h), np.cos(h)], axis=-1)
    inside = eligible & (s < path.length_m - 1e-6)
    steps = np.broadcast_to(np.arange(t), (k, t))
    last = np.maximum.accumulate(np.where(inside, steps, -1), axis=1)  # (K, T)
    shift = (moved - xy_m)[np.arange(k)[:, None], np.maximum(last, 0)]  # (K, T, 2)
    move = eligible & (last >= 0)
    out = xy_m.copy()
    out[move] += shift[move]
    return out


def keep_through_junction(
    path: LanePath,
    width_m: float,
    connections: tuple[Connection, ...],
    samples_xy_m: np.ndarray,
    now_xy_m: np.ndarray,
) -> np.ndarray:
    """:func:`keep_to_lane`, then on through the junction: each sample that keeps to the
    lane up to its end and then follows one of the lane's own connections (the one
    :func:`sample_connections` assigns it, its points past the end on average within
    ``width_m`` of its path) is moved, past the lane's end, onto that connection's path
    at its arc length, at the agent's lateral offset now; past the connection's path
    (:data:`CONNECTION_TAIL_M` onto the outgoing lane) it keeps the last step's shift.
    A sample assigned to a connection of another lane of the edge (a turn the lane does
    not lead to) keeps :func:`keep_to_lane`'s shift through the junction.

    Args:
        path, width_m: the agent's lane; connections: every connection from the lanes
            of its edge (:meth:`RoadMap.connections_from_edge`).
        samples_xy_m: ``(K, T, 2)`` world-frame samples; now_xy_m: ``(2,)`` the agent now.

    Returns:
        ``(K, T, 2)`` float64 samples.
    """
    xy = np.asarray(samples_xy_m, np.float64)
    out = keep_to_lane(path, width_m, xy, now_xy_m)
    idx, mean_m = sample_connections(path, width_m, connections, xy)
    lane = path.lane_ids[0] if path.lane_ids else None
    s, _ = path.project(xy)
    past = s >= path.length_m - 1e-6  # (K, T)
    _, lat0 = path.project(np.asarray(now_xy_m, np.float64))
    for c_i, c in enumerate(connections):
        sel = (idx == c_i) & (mean_m <= width_m)
        if (lane is not None and c.from_lane != lane) or not sel.any():
            continue
        # from the lane's end: the model's points shifted as keep_to_lane leaves them there
        moved = _follow_path(c.path, xy[sel], float(lat0), past[sel])
        out[sel] = np.where(past[sel][..., None], moved, out[sel])
    return out


def keep_in_junction(
    connection: Connection, width_m: float, samples_xy_m: np.ndarray, now_xy_m: np.ndarray
) -> np.ndarray:
    """Predicted samples of a vehicle inside the junction on ``connection``, each that stays
    on average within ``width_m`` of its path moved onto the path at its arc length, at the
    vehicle's lateral offset now; past the path's end (:data:`CONNECTION_TAIL_M` onto the
    outgoing lane) it keeps the last step's shift. Other samples are kept as drawn.

    Returns:
        ``(K, T, 2)`` float64 samples.
    """
    xy = np.asarray(samples_xy_m, np.float64)
    _, lat = connection.path.project(xy)  # (K, T)
    near = np.abs(lat).mean(axis=1) <= width_m
    if not near.any():
        return xy
    _, lat0 = connection.path.project(np.asarray(now_xy_m, np.float64))
    out = xy.copy()
    out[near] = _follow_path(
        connection.path, xy[near], float(lat0), np.ones(xy[near].shape[:2], bool)
    )
    return out


CONNECTION_TAIL_M = 20.0
"""How far onto its outgoing lane the path of a :class:`Connection` runs (m)."""


@dataclass(frozen=True)
class Connection:
    """One way through the junction from a lane.

    Attributes:
        from_lane, to_lane: the normal lanes it joins.
        exit_arm: the arm zone of ``to_lane``'s edge (-1 for an edge of no arm).
        path: along its internal lanes and the first :data:`CONNECTION_TAIL_M` of
            ``to_lane``.
        via_lanes: its internal lanes, in order.
    """

    from_lane: str
    to_lane: str
    exit_arm: int
    path: LanePath
    via_lanes: tuple[str, ...] = ()


# ---------------------------------------------------------------------- net topology
def _lane_index(lane_id: str) -> int:
    return int(lane_id.rsplit("_", 1)[1])


@dataclass(frozen=True)
class _Conn:
    to_lane: str
    via_lane: str  # "" when the connection has no internal lane


def _read_lane_connections(net_path: Path) -> dict[str, list[_Conn]]:
    """``from_lane_id -> [(to_lane_id, via_lane_id)]`` for every connection (internal too)."""
    out: dict[str, list[_Conn]] = {}
    for c in ET.parse(net_path).getroot().iter("connection"):
        a = c.attrib
        if "fromLane" not in a or "toLane" not in a:
            continue
        src = f"{a['from']}_{a['fromLane']}"
        out.setdefault(src, []).append(_Conn(f"{a['to']}_{a['toLane']}", a.get("via", "")))
    return out


def _read_routes(routes_path: Path) -> list[tuple[str, ...]]:
    """Edge lists of the ``<route>`` elements of a routes file (in file order)."""
    out = []
    for r in ET.parse(routes_path).getroot().iter("route"):
        edges = tuple(r.attrib.get("edges", "").split())
        if edges:
            out.append(edges)
    return out


@dataclass(frozen=True)
class EgoRoute:
    """A route for the ego through the junction.

    Attributes:
        origin_arm: absolute zone of the arm it comes from (1..n).
        dest_arm: absolute zone of the arm it leaves by.
        edges: SUMO edge ids, first to last.
    """

    origin_arm: int
    dest_arm: int
    edges: tuple[str, ...]


class RoadMap:
    """Routes, lane paths and the drivable area of one built scenario.

    Attributes:
        files: the scenario folder.
        net: the parsed net.
        zones: the junction's zones.
        routes: ego routes, sorted by (origin arm, dest arm).
        drivable: the drivable area.
    """

    def __init__(self, files: ScenarioFiles) -> None:
        self.files = files
        self.net: NetGeometry = read_net(files.net)
        self.zones = Zones.load(files.zones)
        self._conns = _read_lane_connections(Path(files.net))
        self._lane_shape: dict[str, np.ndarray] = {}
        self._lane_width: dict[str, float] = {}
        self._lane_paths: dict[str, LanePath] = {}
        self._edge_conns: dict[str, tuple[Connection, ...]] = {}
        self._via_conns: dict[str, tuple[Connection, ...]] | None = None
        for e in self.net.edges.values():
            for ln in e.lanes:
                self._lane_shape[ln.id] = ln.shape_xy_m
                self._lane_width[ln.id] = ln.width_m
        self.routes = self._ego_routes()
        if not self.routes:
            raise RoadError(
                f"scenario {files.name!r}: no car route runs from one arm to another "
                f"through junction {files.junction_id!r}"
            )
        self.drivable = DrivableArea.from_net(self.net)

    # ------------------------------------------------------------------ routes
    def _ego_routes(self) -> list[EgoRoute]:
        z = self.zones
        found: dict[tuple[int, int], EgoRoute] = {}
        for edges in _read_routes(Path(self.files.routes)):
            if not all(e in self.net.edges and self.net.edges[e].allows_cars() for e in edges):
                continue
            o, d = z.arm_of_edge(edges[0]), z.arm_of_edge(edges[-1])
            if o >= 1 and d >= 1 and o != d and edges[0] in z.arms[o - 1].incoming_edges:
                found.setdefault((o, d), EgoRoute(o, d, edges))
        if not found:  # imported nets without suitable routes: search the connections
            for arm_o in z.arms:
                for arm_d in z.arms:
                    if arm_o.zone == arm_d.zone:
                        continue
                    edges = self._search(arm_o.incoming_edges, set(arm_d.outgoing_edges))
                    if edges:
                        found[(arm_o.zone, arm_d.zone)] = EgoRoute(arm_o.zone, arm_d.zone, edges)
        return [found[k] for k in sorted(found)]

    def _search(self, starts: tuple[str, ...], goals: set[str]) -> tuple[str, ...] | None:
        for s in starts:
            frontier = [(s,)]
            seen = {s}
            while frontier:
                nxt = []
                for path in frontier:
                    if path[-1] in goals:
                        return path
                    for t in self.net.successors(path[-1]):
                        if t not in seen and self.net.edges[t].allows_cars():
                            seen.add(t)
                            nxt.append(path + (t,))
                frontier = nxt
        return None

    def routes_from(self, origin_arm: int) -> list[EgoRoute]:
        return [r for r in self.routes if r.origin_arm == origin_arm]

    @property
    def origin_arms(self) -> list[int]:
        return sorted({r.origin_arm for r in self.routes})

    def edge_length_m(self, edge_id: str) -> float:
        return self.net.edges[edge_id].length_m()

    # ------------------------------------------------------------------ paths
    def lane_sequence(self, edges: tuple[str, ...], first_lane: str | None = None) -> list[str]:
        """Lanes (incl. internal ones) along ``edges``, starting on ``first_lane`` if given.

        Lanes are planned backwards: on each edge only lanes with a chain of
        connections to the last edge are used. If ``first_lane`` (where the ego is)
        has no such chain, the sequence continues from the nearest lane of the same
        edge that has one (a lane change the ego must make).
        """
        good: list[set[str]] = [set() for _ in edges]
        good[-1] = {ln.id for ln in self.net.edges[edges[-1]].vehicle_lanes()}
        for k in range(len(edges) - 2, -1, -1):
            for ln in self.net.edges[edges[k]].vehicle_lanes():
                if any(c.to_lane in good[k + 1] for c in self._conns.get(ln.id, [])):
                    good[k].add(ln.id)
            if not good[k]:
                raise RoadError(f"no lane of edge {edges[k]!r} leads on to {edges[k + 1]!r}")
        seq: list[str] = []
        first = sorted(good[0], key=_lane_index)
        if first_lane is not None and first_lane.rsplit("_", 1)[0] == edges[0]:
            if first_lane in good[0]:
                cur = first_lane
            else:
                seq.append(first_lane)
                cur = min(first, key=lambda x: abs(_lane_index(x) - _lane_index(first_lane)))
        else:
            cur = first[0]
        seq.append(cur)
        for k in range(1, len(edges)):
            conns = [c for c in self._conns.get(cur, []) if c.to_lane in good[k]]
            assert conns, (cur, edges[k])
            via = conns[0].via_lane
            hops = 0
            while via and hops < 8:  # internal lanes, chained through internal junctions
                seq.append(via)
                nxt = self._conns.get(via, [])
                via = nxt[0].via_lane if nxt else ""
                hops += 1
            cur = conns[0].to_lane
            seq.append(cur)
        return seq

    def path(self, edges: tuple[str, ...], first_lane: str | None = None) -> LanePath:
        """The centre-line path along ``edges`` (see :meth:`lane_sequence`)."""
        seq = self.lane_sequence(edges, first_lane)
        pts = [self._lane_shape[ln] for ln in seq if ln in self._lane_shape]
        return LanePath.from_points(np.concatenate(pts, axis=0), tuple(seq))

    def junction_span(self, path: LanePath) -> tuple[float, float]:
        """Arc lengths (m) where ``path`` enters and leaves the junction of interest."""
        prefix = f":{self.zones.junction_id}_"
        s0, s1 = None, None
        acc = 0.0
        for ln in path.lane_ids:
            shape = self._lane_shape.get(ln)
            if shape is None:
                continue
            seg = float(np.linalg.norm(np.diff(shape, axis=0), axis=1).sum())
            if ln.startswith(prefix):
                s0 = acc if s0 is None else s0
                s1 = acc + seg
            acc += seg
        if s0 is None:  # no internal lane recorded: use the middle zone
            inside = self.zones.zone_of(path.xy_m) == 0
            if not inside.any():
                raise RoadError("the ego path never enters the junction")
            s0, s1 = (
                float(path.s_m[inside.argmax()]),
                float(path.s_m[len(inside) - 1 - inside[::-1].argmax()]),
            )
        return float(s0), float(s1)

    def lane_path(self, lane_id: str) -> LanePath | None:
        """The centre line of lane ``lane_id`` (None for a lane the net does not list)."""
        shape = self._lane_shape.get(lane_id)
        if shape is None or len(shape) < 2:
            return None
        if lane_id not in self._lane_paths:
            self._lane_paths[lane_id] = LanePath.from_points(shape, (lane_id,))
        return self._lane_paths[lane_id]

    def lane_width_m(self, lane_id: str) -> float:
        return self._lane_width.get(lane_id, 3.2)

    def connections_from_edge(self, edge_id: str) -> tuple[Connection, ...]:
        """Every :class:`Connection` from a lane of ``edge_id`` that a vehicle can drive
        (along internal lanes onto a normal lane), cached; ``()`` for an unknown edge."""
        if edge_id in self._edge_conns:
            return self._edge_conns[edge_id]
        edge = self.net.edges.get(edge_id)
        out: list[Connection] = []
        for ln in edge.lanes if edge is not None else ():
            for c in self._conns.get(ln.id, ()):
                via, pts, seen = (
                    c.via_lane,
                    [self._lane_shape.get(ln.id, np.zeros((0, 2)))[-1:]],
                    [],
                )
                to_lane = c.to_lane
                while via and via not in seen and via in self._lane_shape:  # the internal lanes
                    seen.append(via)
                    pts.append(self._lane_shape[via])
                    nxt = self._conns.get(via, ())
                    via, to_lane = (nxt[0].via_lane, nxt[0].to_lane) if nxt else ("", to_lane)
                if to_lane.startswith(":") or to_lane not in self._lane_shape:
                    continue
                tail = self.lane_path(to_lane)
                if tail is None:
                    continue
                end = min(tail.length_m, CONNECTION_TAIL_M)
                pts.append(tail.point_at(np.append(tail.s_m[tail.s_m < end], end)))
                to_edge = to_lane.rsplit("_", 1)[0]
                if not (to_edge in self.net.edges and self.net.edges[to_edge].allows_cars()):
                    continue
                try:
                    path = LanePath.from_points(np.concatenate(pts, axis=0), (ln.id, to_lane))
                except RoadError:
                    continue
                out.append(
                    Connection(ln.id, to_lane, self.zones.arm_of_edge(to_edge), path, tuple(seen))
                )
        self._edge_conns[edge_id] = tuple(out)
        return self._edge_conns[edge_id]

    def connections_via(self, internal_edge_id: str) -> tuple[Connection, ...]:
        """The :class:`Connection` objects (of :meth:`connections_from_edge`, from every
        normal edge) that run along a lane of the internal edge ``internal_edge_id``;
        ``()`` for an edge no connection runs along."""
        if self._via_conns is None:
            via: dict[str, list[Connection]] = {}
            for e in self.net.edges.values():
                if e.function != "":
                    continue
                for c in self.connections_from_edge(e.id):
                    for edge in dict.fromkeys(lane.rsplit("_", 1)[0] for lane in c.via_lanes):
                        via.setdefault(edge, []).append(c)
            self._via_conns = {k: tuple(v) for k, v in via.items()}
        return self._via_conns.get(internal_edge_id, ())

    def lane_heading_rad(self, lane_id: str, xy_m: np.ndarray) -> float | None:
        """Direction (rad, CCW from +x) of lane ``lane_id`` at the point nearest to
        ``xy_m``; None for a lane the net does not list."""
        shape = self._lane_shape.get(lane_id)
        if shape is None or len(shape) < 2:
            return None
        d = np.diff(shape, axis=0)  # (S, 2)
        rel = np.asarray(xy_m, np.float64)[:2] - shape[:-1]  # (S, 2)
        ll = np.maximum(np.einsum("sk,sk->s", d, d), 1e-12)
        t = np.clip(np.einsum("sk,sk->s", rel, d) / ll, 0.0, 1.0)
        k = int(np.argmin(np.sum((rel - t[:, None] * d) ** 2, axis=1)))
        return float(math.atan2(d[k, 1], d[k, 0]))


# ---------------------------------------------------------------------- drivable area
@dataclass(frozen=True)
class DrivableArea:
    """Raster of the area vehicles may drive on (vehicle lanes and junction shapes).

    Attributes:
        origin_xy_m: ``(2,)`` world coordinates of the raster's lower-left corner.
        res_m: cell size (m).
        outside_m: ``(H, W)`` float32 distance (m) from each cell to the nearest
            drivable cell (0 inside); row = ``(y - origin_y) / res``.
    """

    origin_xy_m: np.ndarray
    res_m: float
    outside_m: np.ndarray

    @staticmethod
    def from_polygons(
        polygons: list[np.ndarray], bounds_xy_m: np.ndarray, res_m: float = DRIVABLE_RES_M
    ) -> DrivableArea:
        origin = np.asarray(bounds_xy_m[0], dtype=np.float64) - DRIVABLE_MARGIN_M
        size = np.ceil((bounds_xy_m[1] - bounds_xy_m[0] + 2 * DRIVABLE_MARGIN_M) / res_m).astype(
            int
        )
        mask = np.zeros((int(size[1]), int(size[0])), np.uint8)
        shift = 4
        pix = [
            np.round(((np.asarray(p) - origin) / res_m - 0.5) * (1 << shift))
            .astype(np.int32)
            .reshape(-1, 1, 2)
            for p in polygons
            if len(p) >= 3
        ]
        for q in pix:  # one call per polygon: a multi-polygon call fills overlaps even-odd
            cv2.fillPoly(mask, [q], 1, lineType=cv2.LINE_8, shift=shift)
        dist = cv2.distanceTransform((mask == 0).astype(np.uint8), cv2.DIST_L2, 5)
        return DrivableArea(origin, float(res_m), (dist * res_m).astype(np.float32))

    @staticmethod
    def from_net(net: NetGeometry, res_m: float = DRIVABLE_RES_M) -> DrivableArea:
        polys = []
        for e in net.edges.values():
            if e.function not in ("", "internal"):
                continue
            for ln in e.vehicle_lanes():
                if ln.allow and not (
                    ln.allows("passenger") or ln.allows("bus") or ln.allows("truck")
                ):
                    continue
                polys.append(lane_polygon(ln.shape_xy_m, ln.width_m))
        polys += [j.shape_xy_m for j in net.junctions.values() if len(j.shape_xy_m) >= 3]
        return DrivableArea.from_polygons(polys, net.bounds_xy_m(), res_m)

    def distance_outside_m(self, xy_m: np.ndarray) -> np.ndarray:
        """``(..., 2)`` world points -> ``(...)`` distance (m) outside the drivable area
        (0 on the road; points off the raster count as far outside)."""
        xy = np.asarray(xy_m, dtype=np.float64)
        cr = np.floor((xy - self.origin_xy_m) / self.res_m).astype(np.int64)
        h, w = self.outside_m.shape
        inside = (cr[..., 0] >= 0) & (cr[..., 0] < w) & (cr[..., 1] >= 0) & (cr[..., 1] < h)
        c = np.minimum(np.maximum(cr[..., 0], 0), w - 1)
        r = np.minimum(np.maximum(cr[..., 1], 0), h - 1)
        return np.where(inside, self.outside_m[r, c], np.float32(1e3))


def lane_polygon(shape_xy_m: np.ndarray, width_m: float) -> np.ndarray:
    """``(2P, 2)`` outline of a lane: its centre line offset by half its width each side."""
    p = np.asarray(shape_xy_m, dtype=np.float64)
    d = np.gradient(p, axis=0) if len(p) > 2 else np.repeat(np.diff(p, axis=0), 2, axis=0)
    n = np.stack([-d[:, 1], d[:, 0]], axis=1)
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-9)
    half = 0.5 * width_m
    return np.concatenate([p + half * n, (p - half * n)[::-1]], axis=0)


@functools.lru_cache(maxsize=8)
def road_map(root: str) -> RoadMap:
    """The :class:`RoadMap` of a scenario folder (cached per process)."""
    return RoadMap(ScenarioFiles.load(root))
