"""Import a foreign SUMO ``.net.xml`` (e.g. one converted from a city map).

Steps: read the net (clear errors for missing, non-XML, truncated or non-SUMO
files), find junctions with 3 or more road arms, derive zones for the chosen
one, generate demand through it, make the static scene from the net's shapes,
and write the same :class:`ScenarioFiles` folder as ``scenarios.build``.

Arms: every normal edge that allows passenger cars and starts or ends at the
junction is a *leg*; its bearing is the direction of its first (outgoing) or
last (incoming, reversed) :data:`BEARING_DIST_M` metres, so lateral offsets of
split carriageways do not matter. Legs whose bearings lie within
:data:`ARM_TOLERANCE_DEG` of a neighbour are grouped into one arm (one-way
pairs, dual carriageways). Zone 1 is the first arm clockwise from north
(math 90 deg), inclusive; the others follow clockwise.

``junction="auto"`` takes the best candidate: arm count nearest 4, then the
most connected OD pairs (origin arm -> destination arm through the junction),
then traffic-light control, then the most incoming lanes, then the nearest to
the net's bounding-box centre, then the smallest id.

Routes: for every connected (origin arm, destination arm) pair, the incoming
edge with the most lanes, extended upstream and the outgoing edge extended
downstream along the straightest connected edges up to :data:`APPROACH_M`
(never through the junction again).
"""

from __future__ import annotations

import logging
import math
import shutil
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from scenarios.build import BuildError, commit_out_dir, prepare_out_dir
from scenarios.demand import RouteFlow, WalkFlow, od_matrix, write_routes, write_sumocfg
from scenarios.files import ScenarioFiles
from scenarios.netgeom import NetError, NetGeometry, net_bytes, read_net
from scenarios.scenery import make_scene
from scenarios.spec import DemandSpec, DriverBehaviourSpec
from scenarios.zones import RADIUS_MARGIN_M, Zones, clockwise_order, middle_polygon

log = logging.getLogger(__name__)

BEARING_DIST_M = 12.0
ARM_TOLERANCE_DEG = 30.0
APPROACH_M = 100.0
MIN_RADIUS_M = 30.0


class NetImportError(ValueError):
    """The net or junction cannot be used; the message says why."""


@dataclass(frozen=True)
class ImportedArm:
    """One arm of an imported junction.

    Attributes:
        bearing_deg: mean outward bearing, math degrees CCW from +x.
        incoming: normal edges ending at the junction on this arm.
        outgoing: normal edges starting at the junction on this arm.
    """

    bearing_deg: float
    incoming: tuple[str, ...]
    outgoing: tuple[str, ...]


@dataclass(frozen=True)
class JunctionCandidate:
    """A junction with 3 or more arms.

    Attributes:
        id: junction id.
        type: SUMO junction type.
        xy_m: ``(2,)`` position.
        arms: its arms in zone order (zone 1 first, then clockwise).
        od_pairs: connected (origin zone, destination zone) pairs.
        lanes_in: total incoming vehicle lanes.
    """

    id: str
    type: str
    xy_m: np.ndarray
    arms: tuple[ImportedArm, ...]
    od_pairs: tuple[tuple[int, int], ...]
    lanes_in: int

    def describe(self) -> str:
        b = ", ".join(f"{a.bearing_deg:.0f}" for a in self.arms)
        return (
            f"{self.id}: {self.type}, {len(self.arms)} arms (bearings {b} deg), "
            f"{len(self.od_pairs)} OD pairs, {self.lanes_in} lanes in"
        )


def _edge_bearing(net: NetGeometry, eid: str, outgoing: bool) -> float:
    e = net.edges[eid]
    lanes = e.vehicle_lanes() or e.lanes
    s = lanes[len(lanes) // 2].shape_xy_m
    if not outgoing:
        s = s[::-1]
    seg = np.linalg.norm(np.diff(s, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    d = min(BEARING_DIST_M, cum[-1])
    p = np.array([np.interp(d, cum, s[:, 0]), np.interp(d, cum, s[:, 1])])
    v = p - s[0]
    return float(math.degrees(math.atan2(v[1], v[0])) % 360.0)


def _circ_mean(deg: list[float]) -> float:
    a = np.radians(deg)
    return float(math.degrees(math.atan2(np.sin(a).mean(), np.cos(a).mean())) % 360.0)


def junction_arms(net: NetGeometry, junction_id: str) -> list[ImportedArm]:
    """Arms of a junction, grouped by bearing, in zone order (see the module docstring)."""
    legs = []
    for e in net.normal_edges():
        if e.from_node == e.to_node or not e.allows_cars():
            continue
        if e.to_node == junction_id:
            legs.append((_edge_bearing(net, e.id, False), e.id, False))
        if e.from_node == junction_id:
            legs.append((_edge_bearing(net, e.id, True), e.id, True))
    if not legs:
        return []
    legs.sort()
    groups: list[list[tuple[float, str, bool]]] = [[legs[0]]]
    for leg in legs[1:]:
        if leg[0] - groups[-1][-1][0] <= ARM_TOLERANCE_DEG:
            groups[-1].append(leg)
        else:
            groups.append([leg])
    if len(groups) > 1 and (groups[0][0][0] + 360.0 - groups[-1][-1][0]) <= ARM_TOLERANCE_DEG:
        groups[0] = groups.pop() + groups[0]
    arms = [
        ImportedArm(
            bearing_deg=round(_circ_mean([b for b, _, _ in g]), 4),
            incoming=tuple(sorted(eid for _, eid, out in g if not out)),
            outgoing=tuple(sorted(eid for _, eid, out in g if out)),
        )
        for g in groups
    ]
    bearings = [a.bearing_deg for a in arms]
    first = min(range(len(arms)), key=lambda i: ((90.0 - bearings[i]) % 360.0, i))
    return [arms[i] for i in clockwise_order(bearings, first)]


def _od_pairs(net: NetGeometry, arms: list[ImportedArm]) -> list[tuple[int, int]]:
    pairs = []
    for i, a in enumerate(arms, 1):
        for j, b in enumerate(arms, 1):
            if i != j and any((e, f) in net.connections for e in a.incoming for f in b.outgoing):
                pairs.append((i, j))
    return pairs


def list_junctions(net: NetGeometry) -> list[JunctionCandidate]:
    """All junctions with 3 or more arms, best first (the ``auto`` order)."""
    out = []
    for j in net.junctions.values():
        if j.type in ("dead_end", "internal", "district"):
            continue
        arms = junction_arms(net, j.id)
        if len(arms) < 3:
            continue
        lanes = sum(len(net.edges[e].vehicle_lanes()) for a in arms for e in a.incoming)
        out.append(
            JunctionCandidate(j.id, j.type, j.xy_m, tuple(arms), tuple(_od_pairs(net, arms)), lanes)
        )
    lo, hi = net.bounds_xy_m()
    mid = (lo + hi) / 2.0

    def key(c: JunctionCandidate):
        return (
            abs(len(c.arms) - 4),
            -len(c.od_pairs),
            0 if c.type.startswith("traffic_light") else 1,
            -c.lanes_in,
            round(float(np.linalg.norm(c.xy_m - mid)), 3),
            c.id,
        )

    return sorted(out, key=key)


def choose_junction(net: NetGeometry, junction: str = "auto") -> JunctionCandidate:
    """The candidate for ``junction`` (an id or "auto").

    Raises:
        NetImportError: no usable junction, an unknown id (a few valid ones are
            listed), or a junction with fewer than 3 arms or no connected OD pair.
    """
    cands = list_junctions(net)
    usable = [c for c in cands if len(c.od_pairs) >= 2]
    if junction == "auto":
        if not usable:
            why = (
                "no junction has 3 or more road arms"
                if not cands
                else f"{len(cands)} junction(s) have 3+ arms but fewer than 2 connected "
                "origin->destination arm pairs"
            )
            raise NetImportError(f"no usable junction in the net: {why}")
        return usable[0]
    if junction not in net.junctions:
        some = [c.id for c in usable[:8]] or sorted(net.junctions)[:8]
        raise NetImportError(
            f"junction {junction!r} does not exist in the net; valid ones include {some}"
        )
    for c in cands:
        if c.id == junction:
            if len(c.od_pairs) < 2:
                raise NetImportError(
                    f"junction {junction!r} has {len(c.arms)} arms but only {len(c.od_pairs)} "
                    "connected origin->destination arm pair(s)"
                )
            return c
    n = len(junction_arms(net, junction))
    some = [c.id for c in usable[:8]]
    raise NetImportError(
        f"junction {junction!r} has {n} road arm(s); 3 or more are needed (try one of {some})"
    )


def _extend(
    net: NetGeometry, start: str, junction_id: str, upstream: bool, used: set[str]
) -> list[str]:
    """Edges from ``start`` walking away from the junction up to APPROACH_M (start excluded)."""
    chain: list[str] = []
    cur, dist = start, net.edges[start].length_m()
    seen = {start}
    while dist < APPROACH_M:
        cands = (
            sorted(f for f, t in net.connections if t == cur)
            if upstream
            else sorted(t for f, t in net.connections if f == cur)
        )
        cands = [
            c
            for c in cands
            if c not in seen
            and c not in used
            and net.edges[c].allows_cars()
            and junction_id not in (net.edges[c].from_node, net.edges[c].to_node)
        ]
        if not cands:
            break
        if upstream:  # travel direction where cur starts vs. where a predecessor ends
            ref = _edge_bearing(net, cur, True)
            dirs = {c: (_edge_bearing(net, c, False) + 180.0) % 360.0 for c in cands}
        else:  # travel direction where cur ends vs. where a successor starts
            ref = (_edge_bearing(net, cur, False) + 180.0) % 360.0
            dirs = {c: _edge_bearing(net, c, True) for c in cands}

        nxt = min(cands, key=lambda c, d=dirs, r=ref: (abs((d[c] - r + 180.0) % 360.0 - 180.0), c))
        chain.append(nxt)
        seen.add(nxt)
        dist += net.edges[nxt].length_m()
        cur = nxt
    return chain[::-1] if upstream else chain


def import_net(
    net_path: str | Path,
    out_dir: str | Path,
    junction: str = "auto",
    demand: DemandSpec | None = None,
    behaviour: DriverBehaviourSpec | None = None,
    seed: int = 0,
    duration_s: float = 600.0,
    overwrite: bool = False,
) -> ScenarioFiles:
    """Import ``net_path`` into a scenario folder around one junction.

    Args:
        net_path: a SUMO ``.net.xml`` or gzipped ``.net.xml.gz``; the scenario
            folder gets it uncompressed, so every reader of the folder sees plain XML.
        out_dir: folder to create (absent or empty unless ``overwrite``).
        junction: junction id or "auto".
        demand: demand (default: ``DemandSpec()`` split by turn ratios; ``od_vph``
            or ``inflow_vph`` must match the junction's arm count).
        behaviour: driver behaviour (default ``DriverBehaviourSpec()``).
        seed: SUMO seed.
        duration_s: simulated time.
        overwrite: replace an existing non-empty ``out_dir``.

    Raises:
        FileNotFoundError: no such net file.
        NetError: not XML, truncated, or not a SUMO net.
        NetImportError: no usable junction / unknown junction id, with reasons.
        FileExistsError: ``out_dir`` is not empty.
    """
    net_path = Path(net_path)
    net = read_net(net_path)
    cand = choose_junction(net, junction)
    demand = demand or DemandSpec()
    behaviour = behaviour or DriverBehaviourSpec()
    arms = list(cand.arms)
    n = len(arms)
    for what, v in (("od_vph", demand.od_vph), ("inflow_vph", demand.inflow_vph)):
        if v is not None and len(v) != n:
            raise NetImportError(
                f"demand.{what} has {len(v)} entries but junction {cand.id!r} has {n} arms"
            )
    out_dir = Path(out_dir).resolve()
    tmp = prepare_out_dir(out_dir, overwrite)
    try:
        od = od_matrix(demand, [a.bearing_deg for a in arms])
        pairs = set(cand.od_pairs)
        for i in range(n):  # give unconnected destinations' share to connected ones
            row = [j for j in range(n) if (i + 1, j + 1) in pairs]
            tot, kept = od[i].sum(), od[i, row].sum()
            scaled = (
                od[i, row] * (tot / kept) if kept > 0 else np.full(len(row), tot / max(len(row), 1))
            )
            od[i] = 0.0
            od[i, row] = scaled
        used: set[str] = {e for a in arms for e in a.incoming + a.outgoing}
        arm_in = [set(a.incoming) for a in arms]
        arm_out = [set(a.outgoing) for a in arms]
        far = [MIN_RADIUS_M] * n
        flows = []
        for i, a in enumerate(arms, 1):
            for j, b in enumerate(arms, 1):
                if (i, j) not in pairs:
                    continue
                links = [
                    (e, f) for e in a.incoming for f in b.outgoing if (e, f) in net.connections
                ]
                e, f = max(
                    links, key=lambda p: (len(net.edges[p[0]].lanes), len(net.edges[p[1]].lanes), p)
                )
                up = _extend(net, e, cand.id, True, used - arm_in[i - 1])
                down = _extend(net, f, cand.id, False, used - arm_out[j - 1])
                arm_in[i - 1].update(up)
                arm_out[j - 1].update(down)
                used.update(up + down)
                route = (*up, e, f, *down)
                flows.append(RouteFlow(i, j, route, float(od[i - 1, j - 1])))
                for eid, k in ((route[0], i - 1), (route[-1], j - 1)):
                    shape = net.edges[eid].lanes[0].shape_xy_m
                    far[k] = max(far[k], float(np.linalg.norm(shape - cand.xy_m, axis=1).max()))
        vclasses = _allowed_vclasses(net, flows)
        kept = tuple(v for v in demand.vehicle_types if v.vclass in vclasses and v.share > 0)
        if not kept:
            raise NetImportError(
                f"no vehicle class of the mix may drive all routes through {cand.id!r}"
            )
        dropped = [v.name for v in demand.vehicle_types if v not in kept]
        if dropped:
            log.warning("vehicle types %s are not allowed on every route; dropped", dropped)
        demand = replace(demand, vehicle_types=kept)
        walks = _walks(net, arms, demand)
        net_dst = tmp / "net.net.xml"
        net_dst.write_bytes(net_bytes(net_path))
        routes = tmp / "routes.rou.xml"
        write_routes(routes, flows, walks, demand, behaviour, duration_s)
        cfg = tmp / "scenario.sumocfg"
        write_sumocfg(cfg, net_dst, routes, seed, duration_s)
        j = net.junctions[cand.id]
        zones = Zones.from_bearings(
            cand.id,
            j.xy_m,
            middle_polygon(j.shape_xy_m, j.xy_m),
            [a.bearing_deg for a in arms],
            [r + RADIUS_MARGIN_M for r in far],
            [tuple(sorted(s)) for s in arm_in],
            [tuple(sorted(s)) for s in arm_out],
        )
        zones.save(tmp / "zones.json")
        crop = (j.xy_m, max(far) + RADIUS_MARGIN_M + 5.0)
        make_scene(net, cand.id, crop_xy_m=crop).save(tmp / "static_scene.json")
        files = ScenarioFiles(
            root=tmp,
            name=_safe_name(net_path),
            net=net_dst,
            routes=routes,
            sumocfg=cfg,
            zones=tmp / "zones.json",
            static_scene=tmp / "static_scene.json",
            spec=None,
            junction_id=cand.id,
        )
        files.write_manifest()
        commit_out_dir(tmp, out_dir)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return ScenarioFiles.load(out_dir)


def _safe_name(p: Path) -> str:
    stem = p.name.split(".")[0]
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in stem) or "imported"


def _allowed_vclasses(net: NetGeometry, flows: list[RouteFlow]) -> set[str]:
    classes = {"passenger", "truck", "bus", "motorcycle", "bicycle", "delivery"}
    for f in flows:
        for eid in f.edges:
            lanes = net.edges[eid].lanes
            classes = {c for c in classes if any(ln.allows(c) for ln in lanes)}
    return classes


def _walks(net: NetGeometry, arms: list[ImportedArm], demand: DemandSpec) -> list[WalkFlow]:
    if demand.pedestrians_per_h <= 0.0:
        return []

    def ped_edge(edges: tuple[str, ...]) -> str | None:
        for e in edges:
            if any(ln.allows("pedestrian") for ln in net.edges[e].lanes):
                return e
        return None

    ends = [(i, ped_edge(a.incoming), ped_edge(a.outgoing)) for i, a in enumerate(arms, 1)]
    ends = [(i, a, b) for i, a, b in ends if a and b]
    pairs = [(x, y) for x in ends for y in ends if x[0] != y[0]]
    if not pairs:
        log.warning("no sidewalks on the junction's arms: no pedestrians")
        return []
    per = demand.pedestrians_per_h / len(pairs)
    return [WalkFlow(x[0], y[0], x[1], y[2], per) for x, y in pairs]


__all__ = [
    "BuildError",
    "NetImportError",
    "ImportedArm",
    "JunctionCandidate",
    "NetError",
    "choose_junction",
    "import_net",
    "junction_arms",
    "list_junctions",
]
