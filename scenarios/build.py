"""Build a :class:`~scenarios.spec.ScenarioSpec` into a scenario folder.

``build(spec, out_dir)`` writes plain-XML nodes/edges/connections, runs
``netconvert`` from the eclipse-sumo wheel, then writes routes, the
``.sumocfg``, ``static_scene.json``, ``zones.json``, ``spec.json`` and the
``scenario.json`` manifest. Everything is written into a temporary folder beside
``out_dir`` and moved into place at the end, so a failure never leaves a
half-written folder. The same spec gives the same files.

Geometry: the junction ``C`` is at the origin; arm ``k`` (zone ``k``) ends at
node ``E<k>``, ``length_m`` out along its bearing. Edge ids, with ``k`` the zone:
``a<k>_in`` (towards the junction) and ``a<k>_out`` (away); an arm with turn
lanes is split at node ``T<k>`` into ``a<k>_in`` + ``a<k>_pocket`` inbound and
``a<k>_exit`` + ``a<k>_out`` outbound. Lane 0 of each edge is the sidewalk when
the arm has one.
"""

from __future__ import annotations

import json
import logging
import math
import os
import re
import shutil
import subprocess
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from scenarios.demand import RouteFlow, WalkFlow, od_matrix, turn_kind, write_routes, write_sumocfg
from scenarios.files import ScenarioFiles
from scenarios.netgeom import NetGeometry, read_net
from scenarios.scenery import make_scene
from scenarios.spec import ArmSpec, ScenarioSpec
from scenarios.zones import RADIUS_MARGIN_M, Zones, clockwise_order, middle_polygon

log = logging.getLogger(__name__)

JUNCTION_ID = "C"
NETCONVERT_TIMEOUT_S = 60.0
NODE_TYPES = {
    "traffic_light": "traffic_light",
    "priority": "priority",
    "all_way_stop": "allway_stop",
    "right_before_left": "right_before_left",
}
FILE_NAMES = {
    "net": "net.net.xml",
    "routes": "routes.rou.xml",
    "sumocfg": "scenario.sumocfg",
    "zones": "zones.json",
    "static_scene": "static_scene.json",
    "spec": "spec.json",
}


class BuildError(RuntimeError):
    """Building a scenario failed (netconvert error, disconnected route, ...)."""


# --- SUMO tools ----------------------------------------------------------------------


def sumo_home() -> Path:
    """SUMO_HOME of the eclipse-sumo wheel (never a system install)."""
    try:
        import sumo
    except ImportError:  # pragma: no cover - dependency missing
        raise BuildError(
            "the eclipse-sumo package is not installed (pip install eclipse-sumo)"
        ) from None
    return Path(sumo.SUMO_HOME)


def sumo_binary(name: str) -> Path:
    """Path of a SUMO tool (``netconvert``, ``netgenerate``, ``sumo``) from the wheel."""
    p = sumo_home() / "bin" / name
    if not p.is_file():
        raise BuildError(f"{name} not found at {p}: is the eclipse-sumo wheel complete?")
    return p


def run_sumo_tool(
    name: str, args: list[str], cwd: Path, timeout_s: float = NETCONVERT_TIMEOUT_S
) -> str:
    """Run a SUMO tool with a timeout; return its stderr.

    Raises:
        BuildError: non-zero exit or timeout, with the tool's stderr.
    """
    env = dict(os.environ, SUMO_HOME=str(sumo_home()))
    cmd = [str(sumo_binary(name)), *args]
    try:
        r = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout_s)
    except subprocess.TimeoutExpired:
        raise BuildError(f"{name} did not finish within {timeout_s:g} s") from None
    if r.returncode != 0:
        err = (r.stderr or r.stdout).strip()[-2000:]
        raise BuildError(f"{name} failed (exit {r.returncode}): {err}")
    return r.stderr


def strip_generated_header(path: Path) -> None:
    """Drop SUMO's ``<!-- generated on DATE ... -->`` comment (dates and paths)."""
    text = path.read_text()
    text = re.sub(r"<!-- generated on .*?-->\s*", "", text, count=1, flags=re.S)
    path.write_text(text)


# --- atomic output folder ---------------------------------------------------------------


def prepare_out_dir(out_dir: Path, overwrite: bool) -> Path:
    """Check ``out_dir`` may be written and return a fresh temporary folder beside it.

    Raises:
        FileExistsError: ``out_dir`` exists, is not empty and ``overwrite`` is False.
        NotADirectoryError: ``out_dir`` exists and is a file.
    """
    out_dir = Path(out_dir)
    if out_dir.exists():
        if not out_dir.is_dir():
            raise NotADirectoryError(f"{out_dir} exists and is not a folder")
        if any(out_dir.iterdir()) and not overwrite:
            raise FileExistsError(
                f"{out_dir} exists and is not empty (use overwrite=True / --overwrite)"
            )
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.tmp-", dir=out_dir.parent))
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o777 & ~umask)  # mkdtemp makes it private; give it normal permissions
    return tmp


def commit_out_dir(tmp: Path, out_dir: Path) -> None:
    """Move the finished ``tmp`` folder to ``out_dir`` (replacing an old one)."""
    out_dir = Path(out_dir)
    trash = None
    if out_dir.exists():
        trash = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.old-", dir=out_dir.parent))
        os.replace(out_dir, trash / "old")
    os.replace(tmp, out_dir)
    if trash is not None:
        shutil.rmtree(trash, ignore_errors=True)


# --- network XML --------------------------------------------------------------------


@dataclass(frozen=True)
class _Arm:
    zone: int
    spec: ArmSpec
    in_edges: tuple[str, ...]  # outermost first
    out_edges: tuple[str, ...]  # innermost first

    @property
    def approach(self) -> str:
        return self.in_edges[-1]

    @property
    def exit(self) -> str:
        return self.out_edges[0]

    @property
    def base(self) -> int:
        """Index of the first vehicle lane (1 with a sidewalk)."""
        return 1 if self.spec.sidewalk else 0

    @property
    def approach_lanes(self) -> int:
        a = self.spec
        return a.lanes_in + a.left_turn_lanes + a.right_turn_lanes


def _arms(spec: ScenarioSpec, order: list[int]) -> list[_Arm]:
    out = []
    for z, i in enumerate(order, start=1):
        a = spec.arms[i]
        if a.has_turn_lanes:
            out.append(_Arm(z, a, (f"a{z}_in", f"a{z}_pocket"), (f"a{z}_exit", f"a{z}_out")))
        else:
            out.append(_Arm(z, a, (f"a{z}_in",), (f"a{z}_out",)))
    return out


def _majors(spec: ScenarioSpec, order: list[int]) -> set[int]:
    """Zones of the major road: the arms marked major, else the most opposite pair."""
    marked = {z for z, i in enumerate(order, 1) if spec.arms[i].major}
    if marked:
        return marked
    best, key = set(), None
    for z1, i in enumerate(order, 1):
        for z2, j in enumerate(order, 1):
            if z2 <= z1:
                continue
            a, b = spec.arms[i], spec.arms[j]
            dev = abs(((a.angle_deg - b.angle_deg) % 360.0) - 180.0)
            k = (round(dev, 6), -(a.lanes_in + b.lanes_in + a.lanes_out + b.lanes_out), z1, z2)
            if key is None or k < key:
                best, key = {z1, z2}, k
    return best


def _lane_plan(n_lanes: int, right_n: int, left_n: int, kinds: dict[int, str]) -> list[set[int]]:
    """Destination zones served by each approach lane (index 0 = rightmost vehicle lane)."""
    rd = {z for z, k in kinds.items() if k == "right"}
    sd = {z for z, k in kinds.items() if k == "straight"}
    ld = {z for z, k in kinds.items() if k == "left"}
    r = right_n if rd else 0
    lft = left_n if ld else 0
    plan: list[set[int]] = [set() for _ in range(n_lanes)]
    for i in range(r):
        plan[i] |= rd
    for i in range(n_lanes - lft, n_lanes):
        plan[i] |= ld
    mid = list(range(r, n_lanes - lft))
    for i in mid:
        plan[i] |= sd
    need_r, need_l = bool(rd) and r == 0, bool(ld) and lft == 0
    if sd:
        if need_r:
            plan[mid[0]] |= rd
        if need_l:
            plan[mid[-1]] |= ld
    elif need_r and need_l:
        half = (len(mid) + 1) // 2
        for i in mid[:half]:
            plan[i] |= rd
        for i in mid[len(mid) - half :]:
            plan[i] |= ld
    elif need_r:
        for i in mid:
            plan[i] |= rd
    elif need_l:
        for i in mid:
            plan[i] |= ld
    return plan


def _to_lane(kind: str, j: int, k: int, m: int) -> int:
    """Target lane (0 = rightmost) for the j-th of k lanes serving a movement into m lanes."""
    if kind == "right":
        return min(j, m - 1)
    if kind == "left":
        return max(m - k + j, 0) if k <= m else max(m - 1 - (k - 1 - j), 0)
    return min(j, m - 1)


def write_plain_xml(spec: ScenarioSpec, order: list[int], arms: list[_Arm], d: Path) -> None:
    """Write ``nodes.nod.xml``, ``edges.edg.xml`` and ``connections.con.xml`` into ``d``."""
    ctrl = NODE_TYPES[spec.control.kind]
    majors = _majors(spec, order)
    bearings = {a.zone: a.spec.angle_deg for a in arms}
    nodes = ["<nodes>", f'    <node id="{JUNCTION_ID}" x="0.00" y="0.00" type="{ctrl}"/>']
    edges = ["<edges>"]
    conns = ["<connections>"]

    def xy(bearing: float, r: float) -> str:
        a = math.radians(bearing)
        return f'x="{r * math.cos(a):.3f}" y="{r * math.sin(a):.3f}"'

    def edge(eid: str, frm: str, to: str, a: _Arm, n_veh: int) -> None:
        s = a.spec
        prio = 3 if (spec.control.kind == "priority" and a.zone in majors) else 2
        lanes = []
        if s.sidewalk:
            lanes.append(
                f'        <lane index="0" allow="pedestrian" width="{s.sidewalk_width_m:g}"/>'
            )
        for i in range(n_veh):
            lanes.append(
                f'        <lane index="{a.base + i}" disallow="pedestrian" width="{s.lane_width_m:g}"/>'
            )
        edges.append(
            f'    <edge id="{eid}" from="{frm}" to="{to}" priority="{prio}" '
            f'numLanes="{a.base + n_veh}" speed="{s.speed_limit_mps:g}">'
        )
        edges.extend(lanes)
        edges.append("    </edge>")

    for a in arms:
        s = a.spec
        z = a.zone
        nodes.append(f'    <node id="E{z}" {xy(s.angle_deg, s.length_m)} type="dead_end"/>')
        if s.has_turn_lanes:
            nodes.append(
                f'    <node id="T{z}" {xy(s.angle_deg, s.turn_lane_length_m)} type="priority"/>'
            )
            edge(f"a{z}_in", f"E{z}", f"T{z}", a, s.lanes_in)
            edge(f"a{z}_pocket", f"T{z}", JUNCTION_ID, a, a.approach_lanes)
            edge(f"a{z}_exit", JUNCTION_ID, f"T{z}", a, s.lanes_out)
            edge(f"a{z}_out", f"T{z}", f"E{z}", a, s.lanes_out)
            b, n, r = a.base, s.lanes_in, s.right_turn_lanes
            for i in range(n):  # widening: through lanes continue, outer lanes feed the pockets
                targets = [r + i]
                if i == 0:
                    targets += list(range(r))
                if i == n - 1:
                    targets += list(range(r + n, a.approach_lanes))
                for t in sorted(targets):
                    conns.append(
                        f'    <connection from="a{z}_in" to="a{z}_pocket" fromLane="{b + i}" toLane="{b + t}"/>'
                    )
            for i in range(s.lanes_out):
                conns.append(
                    f'    <connection from="a{z}_exit" to="a{z}_out" fromLane="{b + i}" toLane="{b + i}"/>'
                )
        else:
            edge(f"a{z}_in", f"E{z}", JUNCTION_ID, a, s.lanes_in)
            edge(f"a{z}_out", JUNCTION_ID, f"E{z}", a, s.lanes_out)

    by_zone = {a.zone: a for a in arms}
    for a in arms:
        kinds = {
            o.zone: turn_kind(bearings[o.zone] - bearings[a.zone]) for o in arms if o.zone != a.zone
        }
        plan = _lane_plan(a.approach_lanes, a.spec.right_turn_lanes, a.spec.left_turn_lanes, kinds)
        for dz in sorted(kinds, key=lambda z: (bearings[z] - bearings[a.zone]) % 360.0):
            serving = [i for i, p in enumerate(plan) if dz in p]
            dst = by_zone[dz]
            m = dst.spec.lanes_out
            for j, i in enumerate(serving):
                t = _to_lane(kinds[dz], j, len(serving), m)
                conns.append(
                    f'    <connection from="{a.approach}" to="{dst.exit}" '
                    f'fromLane="{a.base + i}" toLane="{dst.base + t}"/>'
                )
    for a in arms:
        if a.spec.crossing:
            conns.append(
                f'    <crossing node="{JUNCTION_ID}" edges="{a.approach} {a.exit}" priority="true"/>'
            )
    nodes.append("</nodes>")
    edges.append("</edges>")
    conns.append("</connections>")
    (d / "nodes.nod.xml").write_text("\n".join(nodes) + "\n")
    (d / "edges.edg.xml").write_text("\n".join(edges) + "\n")
    (d / "connections.con.xml").write_text("\n".join(conns) + "\n")


def netconvert_args(spec: ScenarioSpec, arms: list[_Arm], net_name: str) -> list[str]:
    c = spec.control
    has_left_pockets = any(a.spec.left_turn_lanes > 0 for a in arms)
    layout = "incoming" if (c.protected_left and not has_left_pockets) else "opposites"
    args = [
        "--node-files", "nodes.nod.xml",
        "--edge-files", "edges.edg.xml",
        "--connection-files", "connections.con.xml",
        "--output-file", net_name,
        "--offset.disable-normalization", "true",
        "--no-turnarounds", "true",
        "--junctions.corner-detail", "5",
        "--junctions.join", "false",
        "--crossings.guess", "false",
        "--sidewalks.guess", "false",
        "--walkingareas", "true",
        "--xml-validation", "never",
        "--seed", str(spec.seed),
        "--tls.default-type", "static",
        "--tls.layout", layout,
        "--tls.green.time", str(max(1, round(c.green_s))),
        "--tls.yellow.time", str(max(1, round(c.yellow_s))),
        "--tls.allred.time", str(round(c.all_red_s)),
        "--tls.left-green.time", str(max(1, round(c.left_green_s))),
    ]  # fmt: skip
    if c.protected_left:
        args += ["--tls.minor-left.max-speed", "0.01"]
    return args


# --- build -------------------------------------------------------------------------


def _flows(
    spec: ScenarioSpec, arms: list[_Arm], net: NetGeometry
) -> tuple[list[RouteFlow], list[WalkFlow]]:
    bearings = [a.spec.angle_deg for a in arms]
    od = od_matrix(spec.demand, bearings)
    flows = []
    for a in arms:
        for b in arms:
            if a.zone == b.zone:
                continue
            edges = (*a.in_edges, *b.out_edges)
            for e1, e2 in zip(edges[:-1], edges[1:], strict=True):
                if (e1, e2) not in net.connections:
                    raise BuildError(
                        f"route zone {a.zone} -> zone {b.zone}: no connection {e1} -> {e2} in the built net"
                    )
            flows.append(RouteFlow(a.zone, b.zone, edges, float(od[a.zone - 1, b.zone - 1])))
    walks = []
    ped_arms = [a for a in arms if a.spec.crossing] or [a for a in arms if a.spec.sidewalk]
    pairs = [(a, b) for a in ped_arms for b in ped_arms if a.zone != b.zone]
    if spec.demand.pedestrians_per_h > 0.0 and pairs:
        per = spec.demand.pedestrians_per_h / len(pairs)
        walks = [WalkFlow(a.zone, b.zone, a.in_edges[0], b.out_edges[-1], per) for a, b in pairs]
    return flows, walks


def build(spec: ScenarioSpec, out_dir: str | Path, overwrite: bool = False) -> ScenarioFiles:
    """Build ``spec`` into ``out_dir``.

    Args:
        spec: the scenario.
        out_dir: the folder to create (must be absent or empty unless ``overwrite``).
        overwrite: replace an existing non-empty folder.

    Returns:
        The :class:`ScenarioFiles` of the finished folder.

    Raises:
        FileExistsError: ``out_dir`` is not empty and ``overwrite`` is False.
        BuildError: netconvert failed or the built net lacks a needed connection.
    """
    t0 = time.perf_counter()
    out_dir = Path(out_dir).resolve()
    tmp = prepare_out_dir(out_dir, overwrite)
    try:
        order = clockwise_order([a.angle_deg for a in spec.arms], 0)
        arms = _arms(spec, order)
        write_plain_xml(spec, order, arms, tmp)
        stderr = run_sumo_tool("netconvert", netconvert_args(spec, arms, FILE_NAMES["net"]), tmp)
        if stderr.strip():
            log.debug("netconvert: %s", stderr.strip())
        net_path = tmp / FILE_NAMES["net"]
        strip_generated_header(net_path)
        net = read_net(net_path)
        if JUNCTION_ID not in net.junctions:
            raise BuildError(f"netconvert dropped junction {JUNCTION_ID!r}")
        flows, walks = _flows(spec, arms, net)
        write_routes(
            tmp / FILE_NAMES["routes"], flows, walks, spec.demand, spec.behaviour, spec.duration_s
        )
        write_sumocfg(
            tmp / FILE_NAMES["sumocfg"],
            net_path,
            tmp / FILE_NAMES["routes"],
            spec.seed,
            spec.duration_s,
        )
        j = net.junctions[JUNCTION_ID]
        zones = Zones.from_bearings(
            JUNCTION_ID,
            j.xy_m,
            middle_polygon(j.shape_xy_m, j.xy_m),
            [a.spec.angle_deg for a in arms],
            [a.spec.length_m + RADIUS_MARGIN_M for a in arms],
            [a.in_edges for a in arms],
            [a.out_edges for a in arms],
        )
        zones.save(tmp / FILE_NAMES["zones"])
        make_scene(net, JUNCTION_ID, spec, order).save(tmp / FILE_NAMES["static_scene"])
        (tmp / FILE_NAMES["spec"]).write_text(json.dumps(spec.to_dict(), indent=2, sort_keys=True))
        files = ScenarioFiles(
            root=tmp,
            name=spec.name,
            net=net_path,
            routes=tmp / FILE_NAMES["routes"],
            sumocfg=tmp / FILE_NAMES["sumocfg"],
            zones=tmp / FILE_NAMES["zones"],
            static_scene=tmp / FILE_NAMES["static_scene"],
            spec=tmp / FILE_NAMES["spec"],
            junction_id=JUNCTION_ID,
        )
        files.write_manifest()
        commit_out_dir(tmp, out_dir)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    log.info("built %s in %.2f s -> %s", spec.name, time.perf_counter() - t0, out_dir)
    return ScenarioFiles.load(out_dir)
