"""The static scene of a built net: ground patches from its shapes, objects beside the arms.

Ground patches (priority, low to high):

* 0 GRASS: the background rectangle.
* 1 SIDEWALK (z 0.15 m): sidewalk lanes and walking areas; parking lay-bys
  (paved, at road level z 0) beyond the sidewalk.
* 2 ASPHALT (z 0): every vehicle lane of a normal edge (its centre line grown
  by half the lane width, flat ends) and every junction shape minus its
  walking areas. These and the paint are exactly the drivable area.
* 3 CURB (z 0.15 m): a 0.2 m strip on the road side of each sidewalk lane.
* 4 LANE_PAINT (z 0): lane separators, centre and edge lines, stop lines,
  crosswalk stripes.

Objects (only for built specs): buildings set back along both sides of each
arm, parked cars on lay-bys, street-light poles and trees (trunk + crown), as
prisms with heights, placed from the spec's seed so that none overlaps the road
or another object.
"""

from __future__ import annotations

import math

import numpy as np
from shapely.geometry import LineString, MultiPolygon, Polygon, box
from shapely.ops import unary_union
from shapely.prepared import prep

from scenarios.netgeom import NetGeometry
from scenarios.scene import GroundPatch, Material, Prism, StaticScene
from scenarios.spec import ScenarioSpec

SIDEWALK_Z_M = 0.15
PAINT_W_M = 0.15
STOP_LINE_W_M = 0.4
CURB_W_M = 0.2
LAYBY_W_M = 2.4
ZEBRA_BAR_W_M = 0.5
ZEBRA_PERIOD_M = 1.0
PARKED_CAR_LWH_M = (4.5, 1.8, 1.5)


def _np(poly: Polygon, tol: float = 0.02) -> np.ndarray:
    return np.asarray(poly.simplify(tol).exterior.coords, dtype=np.float64)[:-1]


def _polys(g) -> list[Polygon]:
    if g.is_empty:
        return []
    if isinstance(g, Polygon):
        return [g]
    if isinstance(g, MultiPolygon):
        return list(g.geoms)
    return [p for p in getattr(g, "geoms", []) if isinstance(p, Polygon)]


def _strip(line: LineString, offset_m: float, width_m: float) -> Polygon | None:
    if line.length < 0.5:
        return None
    c = line.offset_curve(offset_m) if offset_m else line
    if c.is_empty or c.length < 0.5:
        return None
    p = c.buffer(width_m / 2.0, cap_style="flat", join_style="mitre")
    return p if p.area > 0.01 else None


def lane_polygon(shape_xy_m: np.ndarray, width_m: float) -> Polygon:
    """A lane's outline: centre line grown by half its width, flat ends."""
    return LineString(shape_xy_m).buffer(width_m / 2.0, cap_style="flat", join_style="mitre")


def ground_patches(
    net: NetGeometry,
    junction_id: str,
    crop_xy_m: tuple[np.ndarray, float] | None = None,
) -> list[GroundPatch]:
    """Ground patches from the net's shapes (see the module docstring).

    Args:
        net: the parsed net.
        junction_id: the junction of interest (stop lines are drawn there).
        crop_xy_m: optional (centre, radius): keep only what lies within a square
            of half-size radius around centre (for large imported nets).
    """
    crop = None
    if crop_xy_m is not None:
        c, r = crop_xy_m
        crop = box(c[0] - r, c[1] - r, c[0] + r, c[1] + r)
    sidewalk, asphalt, curb, paint = [], [], [], []
    walk_areas = []
    for e in net.edges.values():
        if e.function == "walkingarea":
            for ln in e.lanes:
                if len(ln.shape_xy_m) >= 3:
                    p = Polygon(ln.shape_xy_m).buffer(0)
                    if p.area > 0.5:
                        walk_areas.append(p)
    sidewalk += walk_areas
    drawn_centre: set[tuple[str, str]] = set()
    stop_nodes = {junction_id}
    for e in net.normal_edges():
        if crop is not None and not any(
            crop.intersects(LineString(ln.shape_xy_m)) for ln in e.lanes
        ):
            continue
        veh = e.vehicle_lanes()
        for ln in e.lanes:
            line = LineString(ln.shape_xy_m)
            if ln.pedestrian_only:
                sidewalk.append(lane_polygon(ln.shape_xy_m, ln.width_m))
                s = _strip(line, ln.width_m / 2.0 - CURB_W_M / 2.0, CURB_W_M)
                if s is not None:
                    curb.append(s)
            else:
                asphalt.append(lane_polygon(ln.shape_xy_m, ln.width_m))
        for i, ln in enumerate(veh):
            line = LineString(ln.shape_xy_m)
            if i == 0:
                s = _strip(line, -(ln.width_m / 2.0 - PAINT_W_M), PAINT_W_M)
                if s is not None:
                    paint.append(s)
            if i < len(veh) - 1:
                s = _strip(line, ln.width_m / 2.0, PAINT_W_M)
            else:
                key = tuple(sorted((e.from_node, e.to_node)))
                if key in drawn_centre:
                    s = None
                else:
                    drawn_centre.add(key)
                    s = _strip(line, ln.width_m / 2.0, 2.0 * PAINT_W_M)
            if s is not None:
                paint.append(s)
        if veh and e.to_node in stop_nodes:
            ends = []
            for ln in veh:
                p1, p0 = ln.shape_xy_m[-1], ln.shape_xy_m[-2]
                d = (p1 - p0) / max(np.linalg.norm(p1 - p0), 1e-9)
                c = p1 - d * (STOP_LINE_W_M / 2.0 + 0.3)
                nrm = np.array([-d[1], d[0]]) * (ln.width_m / 2.0)
                ends.append((c + nrm, c - nrm))
            a, b = ends[0][1], ends[-1][0]
            paint.append(LineString([a, b]).buffer(STOP_LINE_W_M / 2.0, cap_style="flat"))
    for e in net.edges.values():
        if e.function != "crossing":
            continue
        for ln in e.lanes:
            paint += _zebra(ln.shape_xy_m, ln.width_m)
    for j in net.junctions.values():
        if len(j.shape_xy_m) < 3:
            continue
        p = Polygon(j.shape_xy_m).buffer(0)
        if p.area < 0.5:
            continue
        if crop is not None and not crop.intersects(p):
            continue
        near = [w for w in walk_areas if w.intersects(p)]
        if near:
            p = p.difference(unary_union(near).buffer(0.01))
        asphalt += _polys(p)

    patches: list[GroundPatch] = []
    for polys, mat, z, prio in (
        (sidewalk, Material.SIDEWALK, SIDEWALK_Z_M, 1),
        (asphalt, Material.ASPHALT, 0.0, 2),
        (curb, Material.CURB, SIDEWALK_Z_M, 3),
        (paint, Material.LANE_PAINT, 0.0, 4),
    ):
        for g in polys:
            if crop is not None:
                g = g.intersection(crop)
            for p in _polys(g):
                if p.area > 0.01:
                    patches.append(GroundPatch(mat, z, _np(p), prio))
    return patches


def _zebra(shape_xy_m: np.ndarray, width_m: float) -> list[Polygon]:
    """Crosswalk bars along a crossing's centre line (bars parallel to the traffic)."""
    line = LineString(shape_xy_m)
    n = int(line.length // ZEBRA_PERIOD_M)
    if n < 1:
        return []
    margin = (line.length - (n - 1) * ZEBRA_PERIOD_M) / 2.0
    bars = []
    for k in range(n):
        s0 = margin + k * ZEBRA_PERIOD_M - ZEBRA_BAR_W_M / 2.0
        seg = _substring(line, max(s0, 0.0), min(s0 + ZEBRA_BAR_W_M, line.length))
        if seg is not None:
            bars.append(seg.buffer(0.4 * width_m, cap_style="flat"))
    return bars


def _substring(line: LineString, a: float, b: float) -> LineString | None:
    from shapely.ops import substring

    g = substring(line, a, b)
    return g if isinstance(g, LineString) and g.length > 0.05 else None


# --- objects -------------------------------------------------------------------------


def _arm_frame(bearing_deg: float) -> tuple[np.ndarray, np.ndarray]:
    a = math.radians(bearing_deg)
    u = np.array([math.cos(a), math.sin(a)])
    return u, np.array([-u[1], u[0]])


def _rect(u, n, s0, s1, l0, l1) -> Polygon:
    pts = [s0 * u + l0 * n, s1 * u + l0 * n, s1 * u + l1 * n, s0 * u + l1 * n]
    return Polygon(pts)


def place_objects(
    spec: ScenarioSpec,
    arm_order: list[int],
    ground: list[GroundPatch],
    junction_radius_m: float,
) -> tuple[list[Prism], list[GroundPatch]]:
    """Buildings, parked cars, poles and trees beside each arm; plus lay-by patches.

    Args:
        spec: the scenario spec (its ``objects`` and ``seed``).
        arm_order: indices into ``spec.arms`` in zone order.
        ground: the net's ground patches (objects keep off the road and sidewalks).
        junction_radius_m: distance from the centre inside which nothing is placed.

    Returns:
        (prisms, extra ground patches).
    """
    o = spec.objects
    rng = np.random.default_rng(spec.seed + 7919)
    road = unary_union(
        [
            Polygon(g.polygon_xy_m).buffer(0)
            for g in ground
            if g.material in (Material.ASPHALT, Material.SIDEWALK)
        ]
    )
    keep_out = prep(road.buffer(0.5))
    placed: list[Polygon] = []
    prisms: list[Prism] = []
    laybys: list[GroundPatch] = []

    def free(p: Polygon) -> bool:
        return not keep_out.intersects(p) and not any(p.intersects(q) for q in placed)

    def add(kind: str, mat: Material, p: Polygon, z0: float, z1: float, block: bool = True):
        prisms.append(Prism(kind, mat, _np(p, 0.0), round(z0, 3), round(z1, 3)))
        if block:
            placed.append(p)

    for k in arm_order:
        arm = spec.arms[k]
        u, n = _arm_frame(arm.angle_deg)
        sw = arm.sidewalk_width_m if arm.sidewalk else 0.0
        half = {
            +1: (arm.lanes_in + arm.left_turn_lanes + arm.right_turn_lanes) * arm.lane_width_m + sw,
            -1: arm.lanes_out * arm.lane_width_m + sw,
        }
        s_start = junction_radius_m + 4.0
        s_end = arm.length_m - 3.0
        for side in (+1, -1):
            nn = n * side
            edge = half[side] + 0.3
            lay = o.parked_cars_per_100m > 0.0
            if lay:
                lb0 = (
                    s_start
                    + 6.0
                    + (arm.turn_lane_length_m if side > 0 and arm.has_turn_lanes else 0)
                )
                if s_end - lb0 > 10.0:
                    strip = _rect(u, nn, lb0, s_end, edge, edge + LAYBY_W_M)
                    laybys.append(GroundPatch(Material.SIDEWALK, 0.0, _np(strip), 1))
                    cl, cw, ch = PARKED_CAR_LWH_M
                    mean_gap = max(100.0 / o.parked_cars_per_100m - cl, 0.5)
                    s = lb0 + rng.uniform(0.5, 2.0)
                    while s + cl < s_end:
                        lat = edge + (LAYBY_W_M - cw) / 2.0
                        car = _rect(u, nn, s, s + cl, lat, lat + cw)
                        add("parked_car", Material.VEHICLE, car, 0.0, ch + rng.uniform(-0.1, 0.2))
                        s += cl + rng.exponential(mean_gap) + 0.5
                else:
                    lay = False
                edge += LAYBY_W_M + 0.3 if lay else 0.0
            if o.pole_spacing_m > 0.0:
                s = s_start + rng.uniform(0.0, o.pole_spacing_m / 2.0)
                while s < s_end:
                    c = s * u + (edge + 0.4) * nn
                    p = box(c[0] - 0.15, c[1] - 0.15, c[0] + 0.15, c[1] + 0.15)
                    if free(p):
                        add("pole", Material.POLE, p, 0.0, o.pole_height_m)
                    s += o.pole_spacing_m
            if o.tree_spacing_m > 0.0:
                s = s_start + rng.uniform(0.0, o.tree_spacing_m)
                while s < s_end:
                    r = rng.uniform(1.2, 2.2)
                    c = s * u + (edge + 1.0 + r) * nn
                    crown = _octagon(c, r)
                    if free(crown):
                        trunk = _octagon(c, 0.2)
                        h = rng.uniform(*o.tree_height_m)
                        add("tree_trunk", Material.VEGETATION, trunk, 0.0, min(2.5, 0.5 * h), False)
                        add("tree_crown", Material.VEGETATION, crown, min(2.5, 0.5 * h), h)
                    s += o.tree_spacing_m * rng.uniform(0.8, 1.2)
                edge += 1.0 + 2.0 * 2.2
            if o.buildings:
                s = s_start + rng.uniform(0.0, 4.0)
                while s < s_end:
                    f = rng.uniform(*o.building_frontage_m)
                    d = rng.uniform(*o.building_depth_m)
                    setb = rng.uniform(*o.building_setback_m)
                    if s + f > arm.length_m + 5.0:
                        break
                    p = _rect(u, nn, s, s + f, edge + setb, edge + setb + d)
                    if free(p):
                        add(
                            "building", Material.BUILDING, p, 0.0, rng.uniform(*o.building_height_m)
                        )
                    s += f + rng.uniform(*o.building_gap_m)
    return prisms, laybys


def _octagon(c: np.ndarray, r: float) -> Polygon:
    a = np.arange(8) * (np.pi / 4.0) + np.pi / 8.0
    return Polygon(np.stack([c[0] + r * np.cos(a), c[1] + r * np.sin(a)], axis=1))


def make_scene(
    net: NetGeometry,
    junction_id: str,
    spec: ScenarioSpec | None = None,
    arm_order: list[int] | None = None,
    crop_xy_m: tuple[np.ndarray, float] | None = None,
    margin_m: float = 15.0,
) -> StaticScene:
    """The :class:`StaticScene` of a net (ground) and, with a spec, its objects."""
    ground = ground_patches(net, junction_id, crop_xy_m)
    objects: list[Prism] = []
    if spec is not None:
        j = net.junctions[junction_id]
        rad = (
            float(np.max(np.linalg.norm(j.shape_xy_m - j.xy_m, axis=1)))
            if len(j.shape_xy_m)
            else 8.0
        )
        objects, laybys = place_objects(spec, arm_order or list(range(len(spec.arms))), ground, rad)
        ground = laybys + ground
    pts = [g.polygon_xy_m for g in ground] + [o.polygon_xy_m for o in objects]
    allp = np.concatenate(pts, axis=0)
    lo, hi = allp.min(axis=0) - margin_m, allp.max(axis=0) + margin_m
    if crop_xy_m is not None:
        c, r = crop_xy_m
        lo, hi = np.maximum(lo, np.asarray(c) - r), np.minimum(hi, np.asarray(c) + r)
    grass = GroundPatch(
        Material.GRASS,
        0.0,
        np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]]),
        0,
    )
    ground = sorted([grass] + ground, key=lambda g: g.priority)
    return StaticScene(tuple(ground), tuple(objects), np.stack([lo, hi]).round(3))
