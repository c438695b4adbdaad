"""Demand: OD matrices, SUMO vTypes/flows/persons (``.rou.xml``) and the ``.sumocfg``.

Every vehicle flow has an explicit route whose last edge lies on its
destination arm, so each vehicle's destination zone is known from its route
(``Zones.arm_of_edge(route[-1])``). Flow ids are ``f_<origin>_<dest>`` and
person flows ``p_<origin>_<dest>``, with zone numbers.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

from scenarios.spec import DemandSpec, DriverBehaviourSpec, TurnRatios

STEP_LENGTH_S = 0.1
TIME_TO_TELEPORT_S = 120.0
"""A vehicle stuck this long is teleported (SUMO's default 300 s lets deadlocks grow)."""

PEDESTRIAN_SIZE_M = (0.35, 0.55, 1.72)
"""(length, width, height) of a pedestrian."""


@dataclass(frozen=True)
class RouteFlow:
    """One OD flow.

    Attributes:
        origin: origin zone (1..n).
        dest: destination zone (1..n).
        edges: the route's edges, first on the origin arm, last on the destination arm.
        vph: vehicles per hour.
    """

    origin: int
    dest: int
    edges: tuple[str, ...]
    vph: float


@dataclass(frozen=True)
class WalkFlow:
    """One pedestrian OD flow (from one arm's sidewalk to another's)."""

    origin: int
    dest: int
    from_edge: str
    to_edge: str
    per_h: float


def turn_kind(ccw_offset_deg: float) -> str:
    """Turn kind of a movement, from the destination arm's bearing minus the origin
    arm's bearing (CCW, degrees). Right-hand traffic: small offsets turn right."""
    off = ccw_offset_deg % 360.0
    if off < 135.0:
        return "right"
    if off <= 225.0:
        return "straight"
    return "left"


def od_matrix(demand: DemandSpec, bearings_deg: list[float]) -> np.ndarray:
    """``(n, n)`` float64 OD flows in veh/h, rows = origin zone - 1 (zone order).

    Uses ``demand.od_vph`` if set, else splits each arm's inflow by turn ratios
    (a turn kind absent at an arm has its share given to the others).
    """
    n = len(bearings_deg)
    if demand.od_vph is not None:
        return np.asarray(demand.od_vph, dtype=np.float64)
    inflow = (
        np.asarray(demand.inflow_vph, dtype=np.float64)
        if demand.inflow_vph is not None
        else np.full(n, demand.default_inflow_vph)
    )
    per_arm = demand.turn_ratios_per_arm
    ratios = (
        list(per_arm) if per_arm is not None and len(per_arm) == n else [demand.turn_ratios] * n
    )
    return split_by_turns(inflow, bearings_deg, ratios)


def split_by_turns(
    inflow: np.ndarray, bearings_deg: list[float], ratios: list[TurnRatios]
) -> np.ndarray:
    """``(n, n)`` OD flows: arm ``i``'s inflow split by ``ratios[i]`` over its turns."""
    n = len(bearings_deg)
    od = np.zeros((n, n))
    for i in range(n):
        kinds = {j: turn_kind(bearings_deg[j] - bearings_deg[i]) for j in range(n) if j != i}
        w = {
            j: getattr(ratios[i], k) / sum(1 for x in kinds.values() if x == k)
            for j, k in kinds.items()
        }
        tot = sum(w.values())
        if tot <= 0.0:  # only turn kinds with ratio 0 exist here: spread evenly
            w = {j: 1.0 for j in kinds}
            tot = float(len(kinds))
        for j, wj in w.items():
            od[i, j] = inflow[i] * wj / tot
    return od


def _attrs(**kw: object) -> str:
    return " ".join(f"{k}={quoteattr(str(v))}" for k, v in kw.items())


def _fmt(x: float) -> str:
    return f"{x:.6g}"


def vtype_xml(demand: DemandSpec, behaviour: DriverBehaviourSpec) -> list[str]:
    """vType lines: one vTypeDistribution ``vehicles`` (normal + reckless per class)
    and the pedestrian vType ``pedestrian``."""
    b = behaviour
    shares = np.array([v.share for v in demand.vehicle_types], dtype=np.float64)
    shares /= shares.sum()
    lines = ['    <vTypeDistribution id="vehicles">']
    for vt, share in zip(demand.vehicle_types, shares, strict=True):
        common = dict(
            vClass=vt.vclass,
            length=_fmt(vt.length_m),
            width=_fmt(vt.width_m),
            height=_fmt(vt.height_m),
            accel=_fmt(vt.accel_mps2),
            decel=_fmt(vt.decel_mps2),
            emergencyDecel=_fmt(max(vt.decel_mps2 * 2.0, 7.5 if vt.vclass != "bicycle" else 5.0)),
            maxSpeed=_fmt(vt.max_speed_mps),
            minGap=_fmt(vt.min_gap_m),
            speedFactor=_fmt(b.speed_factor_mean),
            speedDev=_fmt(b.speed_factor_dev),
            sigma=_fmt(b.sigma),
        )
        p_normal = share * (1.0 - b.reckless_share)
        p_reckless = share * b.reckless_share
        if p_normal > 0.0:
            lines.append(
                "        <vType "
                + _attrs(
                    id=vt.name, probability=_fmt(p_normal), impatience=_fmt(b.impatience), **common
                )
                + "/>"
            )
        if p_reckless > 0.0:
            lines.append(
                "        <vType "
                + _attrs(
                    id=f"{vt.name}_reckless",
                    probability=_fmt(p_reckless),
                    impatience="1",
                    jmIgnoreFoeProb=_fmt(b.reckless_ignore_foe_prob),
                    jmIgnoreFoeSpeed=_fmt(b.reckless_ignore_foe_speed_mps),
                    jmIgnoreJunctionFoeProb=_fmt(b.reckless_ignore_junction_foe_prob),
                    jmDriveAfterRedTime=_fmt(b.reckless_drive_after_red_s),
                    jmDriveAfterYellowTime=_fmt(b.reckless_drive_after_red_s + 3.0),
                    **common,
                )
                + "/>"
            )
    lines.append("    </vTypeDistribution>")
    pl, pw, ph = PEDESTRIAN_SIZE_M
    lines.append(
        "    <vType "
        + _attrs(
            id="pedestrian",
            vClass="pedestrian",
            length=pl,
            width=pw,
            height=ph,
            maxSpeed="1.9",
            speedFactor="1.0",
            speedDev="0.15",
        )
        + "/>"
    )
    return lines


def write_routes(
    path: Path,
    flows: list[RouteFlow],
    walks: list[WalkFlow],
    demand: DemandSpec,
    behaviour: DriverBehaviourSpec,
    duration_s: float,
) -> None:
    """Write the ``.rou.xml``: vTypes, one route + flow per OD pair, person flows.

    Poisson arrivals use ``probability`` (per second); otherwise ``vehsPerHour``.
    """
    lines = ['<?xml version="1.0" encoding="UTF-8"?>', "<routes>"]
    lines += vtype_xml(demand, behaviour)
    end = _fmt(duration_s)
    for f in flows:
        if f.vph <= 0.0:
            continue
        rid = f"r_{f.origin}_{f.dest}"
        lines.append("    <route " + _attrs(id=rid, edges=" ".join(f.edges)) + "/>")
    for f in sorted(flows, key=lambda f: (f.origin, f.dest)):
        if f.vph <= 0.0:
            continue
        rate = (
            {"probability": _fmt(min(f.vph / 3600.0, 1.0))}
            if demand.poisson
            else {"vehsPerHour": _fmt(f.vph)}
        )
        lines.append(
            "    <flow "
            + _attrs(
                id=f"f_{f.origin}_{f.dest}",
                type="vehicles",
                route=f"r_{f.origin}_{f.dest}",
                begin="0",
                end=end,
                departLane="best",
                departSpeed="desired",
                departPos="base",
                **rate,
            )
            + "/>"
        )
    for w in walks:
        if w.per_h <= 0.0:
            continue
        rate = (
            {"probability": _fmt(min(w.per_h / 3600.0, 1.0))}
            if demand.poisson
            else {"personsPerHour": _fmt(w.per_h)}
        )
        lines.append(
            "    <personFlow "
            + _attrs(id=f"p_{w.origin}_{w.dest}", type="pedestrian", begin="0", end=end, **rate)
            + ">"
        )
        lines.append("        <walk " + _attrs(**{"from": w.from_edge, "to": w.to_edge}) + "/>")
        lines.append("    </personFlow>")
    lines.append("</routes>")
    path.write_text("\n".join(lines) + "\n")


def write_sumocfg(path: Path, net: Path, routes: Path, seed: int, duration_s: float) -> None:
    """Write the ``.sumocfg`` (net and routes referenced by file name, same folder)."""
    opts = {
        "input": [("net-file", net.name), ("route-files", routes.name)],
        "time": [("begin", "0"), ("end", _fmt(duration_s)), ("step-length", str(STEP_LENGTH_S))],
        "processing": [
            ("collision.check-junctions", "true"),
            ("collision.action", "warn"),
            ("collision.mingap-factor", "0"),
            ("time-to-teleport", _fmt(TIME_TO_TELEPORT_S)),
            ("time-to-teleport.disconnected", "0"),
            ("ignore-route-errors", "true"),
            ("pedestrian.model", "striping"),
            ("max-depart-delay", "60"),
        ],
        "random_number": [("seed", str(seed))],
        "report": [("no-step-log", "true"), ("duration-log.disable", "true")],
    }
    lines = ['<?xml version="1.0" encoding="UTF-8"?>', "<configuration>"]
    for section, items in opts.items():
        lines.append(f"    <{section}>")
        lines += [f"        <{k} value={quoteattr(v)}/>" for k, v in items]
        lines.append(f"    </{section}>")
    lines.append("</configuration>")
    path.write_text("\n".join(lines) + "\n")
