"""The one module that talks to SUMO (libsumo in-process, or traci over a socket).

libsumo runs in the calling process and allows a single simulation per process;
:class:`SumoSimulation` guards that with a clear error. ``backend="auto"`` takes
libsumo when no libsumo simulation runs in the process and otherwise starts SUMO
as a child process driven through a labelled traci connection (slower, but any
number of them can run side by side); ``backend="traci"`` always does, and the GUI
(``sumo-gui``) always runs through traci. SUMO's binaries come from the
eclipse-sumo wheel (:func:`scenarios.build.sumo_binary`, ``sumo.SUMO_HOME``),
never from a system install. Each step returns a
:class:`FrameState` built from subscriptions (one bulk call per domain per step,
no per-vehicle getters in the loop), with positions already converted by
:mod:`sim.conventions` to box centres and yaw in radians.
"""

from __future__ import annotations

import itertools
import logging
import os
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from scenarios.build import sumo_binary  # the wheel's tools, found in one place
from sim.conventions import (
    DT_S,
    class_from_sumo_vclass,
    front_bumper_from_centre,
    sumo_angle_from_yaw,
    yaw_from_sumo_angle,
)

log = logging.getLogger(__name__)

_LOCK = threading.Lock()
_ACTIVE: SumoSimulation | None = None
_LABELS = itertools.count()
BACKENDS = ("libsumo", "traci", "auto")
"""``libsumo``: in-process, one per process (fastest); ``traci``: a SUMO child process
over a labelled socket connection; ``auto``: libsumo if free, else traci."""


class SumoError(RuntimeError):
    """SUMO failed to start or failed during a run."""


class SimulationAlreadyRunning(SumoError):
    """A second libsumo simulation was requested in a process that already runs one."""


@dataclass(frozen=True)
class AgentStatic:
    """Per-agent constants, read once when the agent departs.

    Attributes:
        agent_id: SUMO id.
        agent_class: :class:`sim.conventions.AgentClass` value.
        size_m: ``(3,)`` length, width, height.
        route_edges: the vehicle's route (empty for persons).
        is_person: True for pedestrians.
        type_id: SUMO vType id.
    """

    agent_id: str
    agent_class: int
    size_m: tuple[float, float, float]
    route_edges: tuple[str, ...]
    is_person: bool
    type_id: str


@dataclass(frozen=True)
class FrameState:
    """Agents present at one simulation step. World frame, SI units.

    Attributes:
        time_s: simulation time after the step.
        ids: ``(A,)`` agent ids in a deterministic order (vehicles then persons,
            each sorted by departure order).
        xyz_m: ``(A, 3)`` float64 box centre (z = bottom).
        yaw_rad: ``(A,)`` float64.
        speed_mps: ``(A,)`` float64.
        road_ids: ``(A,)`` current edge id (junction-internal edges start with ':').
        departed: agents that entered in this step, with their constants.
        arrived: ids of agents that left in this step.
        collisions: ``(collider, victim)`` vehicle id pairs that collided in this step.
        teleports: ids of vehicles that started a teleport in this step.
    """

    time_s: float
    ids: tuple[str, ...]
    xyz_m: np.ndarray
    yaw_rad: np.ndarray
    speed_mps: np.ndarray
    road_ids: tuple[str, ...]
    departed: tuple[AgentStatic, ...] = ()
    arrived: tuple[str, ...] = ()
    collisions: tuple[tuple[str, str], ...] = ()
    teleports: tuple[str, ...] = ()


@dataclass
class SumoSimulation:
    """One SUMO simulation.

    Use as a context manager; :meth:`close` may be called more than once.

    Attributes:
        sumocfg: the scenario's ``.sumocfg``.
        seed: SUMO's random seed (driver imperfection, departures, ...).
        gui: run through traci and ``sumo-gui`` so a person can watch.
        step_length_s: simulation step (0.1 s = 10 Hz, as HID).
        extra_args: further SUMO command-line options.
        begin_s: simulation begin time.
        backend: one of :data:`BACKENDS`; :attr:`backend_used` says which one runs.
        sumo_wall_s: wall time spent inside SUMO's own step (``simulationStep``, of
            :meth:`step` and :meth:`fast_forward`) since the start, seconds; the rest
            of a caller's time is its own (the throughput bench splits a step by it).
    """

    sumocfg: Path
    seed: int = 0
    gui: bool = False
    step_length_s: float = DT_S
    extra_args: tuple[str, ...] = ()
    begin_s: float = 0.0
    backend: str = "libsumo"
    backend_used: str = field(default="", init=False)
    label: str = field(default="", init=False)
    sumo_wall_s: float = field(default=0.0, init=False)
    _api: object = field(default=None, init=False, repr=False)
    _tc: object = field(default=None, init=False, repr=False)
    _static: dict[str, AgentStatic] = field(default_factory=dict, init=False, repr=False)
    _order: dict[str, int] = field(default_factory=dict, init=False, repr=False)
    _counter: int = field(default=0, init=False, repr=False)
    _rows_key: tuple | None = field(default=None, init=False, repr=False)
    _rows_val: tuple = field(default=(), init=False, repr=False)

    # ------------------------------------------------------------------ life cycle
    def start(self) -> SumoSimulation:
        global _ACTIVE
        sumocfg = Path(self.sumocfg)
        if not sumocfg.is_file():
            raise FileNotFoundError(f"SUMO config {sumocfg} does not exist")
        import traci.constants as tc

        self._tc = tc
        cmd = [
            str(sumo_binary("sumo-gui" if self.gui else "sumo")),
            "-c",
            str(sumocfg),
            "--seed",
            str(int(self.seed)),
            "--step-length",
            f"{self.step_length_s:g}",
            "--begin",
            f"{self.begin_s:g}",
            "--no-step-log",
            "true",
            "--no-warnings",
            "true",
            "--duration-log.disable",
            "true",
            *self.extra_args,
        ]
        if self.backend not in BACKENDS:
            raise ValueError(f"backend={self.backend!r}: expected one of {list(BACKENDS)}")
        use_traci = self.gui or self.backend == "traci"
        if not use_traci:
            with _LOCK:
                if _ACTIVE is not None:
                    if self.backend == "libsumo":
                        raise SimulationAlreadyRunning(
                            "libsumo runs one simulation per process and one is already "
                            f"running ({_ACTIVE.sumocfg}); close it first, use backend='auto' "
                            "or 'traci', or use one process per simulation (e.g. "
                            "gymnasium.make_vec(..., vectorization_mode='async'))"
                        )
                    use_traci = True
                else:
                    _ACTIVE = self
        if use_traci:
            import traci

            self.label = f"drogon-sim-{os.getpid()}-{next(_LABELS)}"
            try:
                traci.start(cmd, label=self.label, doSwitch=False)
                api = traci.getConnection(self.label)
            except Exception as exc:  # traci raises FatalTraCIError, OSError, ...
                raise SumoError(f"SUMO (traci) failed to start with {sumocfg}: {exc}") from exc
            self.backend_used = "traci"
        else:
            import libsumo

            api = libsumo
            try:
                api.start(cmd)
            except Exception as exc:  # libsumo raises its own error types
                self._release()
                raise SumoError(f"SUMO failed to start with {sumocfg}: {exc}") from exc
            self.backend_used = "libsumo"
        self._api = api
        api.simulation.subscribe(
            [
                tc.VAR_DEPARTED_VEHICLES_IDS,
                tc.VAR_ARRIVED_VEHICLES_IDS,
                tc.VAR_COLLIDING_VEHICLES_IDS,
                tc.VAR_TELEPORT_STARTING_VEHICLES_IDS,
                tc.VAR_DEPARTED_PERSONS_IDS,
                tc.VAR_ARRIVED_PERSONS_IDS,
            ]
        )
        log.debug("started SUMO: %s", " ".join(cmd))
        return self

    def _release(self) -> None:
        global _ACTIVE
        with _LOCK:
            if _ACTIVE is self:
                _ACTIVE = None

    def close(self) -> None:
        """Close the simulation (idempotent)."""
        api, self._api = self._api, None
        if api is not None:
            try:
                api.close()
            except Exception as exc:  # noqa: BLE001 - closing must not raise twice
                log.warning("SUMO close raised: %s", exc)
        self._release()

    def __enter__(self) -> SumoSimulation:
        return self.start() if self._api is None else self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def api(self):
        """The underlying libsumo/traci module (for levers this class does not wrap)."""
        if self._api is None:
            raise SumoError("the simulation is not running (call start() first)")
        return self._api

    @property
    def constants(self):
        return self._tc

    # ------------------------------------------------------------------ stepping
    def _register(self, vid: str, is_person: bool) -> AgentStatic:
        api, tc = self._api, self._tc
        dom = api.person if is_person else api.vehicle
        vclass = "pedestrian" if is_person else dom.getVehicleClass(vid)
        static = AgentStatic(
            agent_id=vid,
            agent_class=int(class_from_sumo_vclass(vclass)),
            size_m=(float(dom.getLength(vid)), float(dom.getWidth(vid)), float(dom.getHeight(vid))),
            route_edges=() if is_person else tuple(dom.getRoute(vid)),
            is_person=is_person,
            type_id=dom.getTypeID(vid),
        )
        dom.subscribe(vid, [tc.VAR_POSITION3D, tc.VAR_ANGLE, tc.VAR_SPEED, tc.VAR_ROAD_ID])
        self._static[vid] = static
        self._order[vid] = self._counter
        self._counter += 1
        self._rows_key = None
        return static

    def step(self) -> FrameState:
        """Advance one step and return the state of every agent present."""
        api, tc = self.api, self._tc
        t0 = time.perf_counter()
        try:
            api.simulationStep()
        except Exception as exc:
            raise SumoError(f"SUMO step failed at t={self.time_s:.1f} s: {exc}") from exc
        finally:
            self.sumo_wall_s += time.perf_counter() - t0
        sim = api.simulation.getSubscriptionResults()
        departed: list[AgentStatic] = [
            self._register(v, False) for v in sim.get(tc.VAR_DEPARTED_VEHICLES_IDS, ())
        ]
        departed += [
            self._register(p, True)
            for p in sim.get(tc.VAR_DEPARTED_PERSONS_IDS, ())
            if p not in self._static
        ]
        arrived = tuple(sim.get(tc.VAR_ARRIVED_VEHICLES_IDS, ())) + tuple(
            sim.get(tc.VAR_ARRIVED_PERSONS_IDS, ())
        )
        collisions = (
            tuple((c.collider, c.victim) for c in api.simulation.getCollisions())
            if sim.get(tc.VAR_COLLIDING_VEHICLES_IDS)
            else ()
        )
        teleports = tuple(sim.get(tc.VAR_TELEPORT_STARTING_VEHICLES_IDS, ()))

        res = api.vehicle.getAllSubscriptionResults()
        pres = api.person.getAllSubscriptionResults()
        if pres:
            res = {**res, **pres}
        # A teleporting vehicle (time-to-teleport) is off the road and reports invalid
        # 2-value positions: leave it out of the frame until it is back.
        p3, ang, spd, road = tc.VAR_POSITION3D, tc.VAR_ANGLE, tc.VAR_SPEED, tc.VAR_ROAD_ID
        off = tuple(v for v, r in res.items() if len(r.get(p3, ())) != 3)
        key = (tuple(res), off)
        if key == self._rows_key:  # the same agents as the last step: same order and sizes
            ids, half = self._rows_val
        else:
            gone = set(off)
            ids = tuple(sorted((v for v in res if v not in gone), key=self._order.__getitem__))
            half = 0.5 * np.fromiter((self._static[v].size_m[0] for v in ids), np.float64, len(ids))
            self._rows_key, self._rows_val = key, (ids, half)
        n = len(ids)
        rows = [res[v] for v in ids]
        # x, y, z, angle, speed of every agent in one conversion
        vals = np.array([r[p3] + (r[ang], r[spd]) for r in rows], np.float64).reshape(n, 5)
        xyz = np.ascontiguousarray(vals[:, :3])
        angle = np.ascontiguousarray(vals[:, 3])
        speed = np.ascontiguousarray(vals[:, 4])
        roads = [r[road] for r in rows]
        yaw = np.asarray(yaw_from_sumo_angle(angle), dtype=np.float64)
        if n:
            xyz[:, 0] -= half * np.cos(yaw)  # front bumper -> centre (see sim.conventions)
            xyz[:, 1] -= half * np.sin(yaw)
        for vid in arrived:
            self._static.pop(vid, None)
            self._order.pop(vid, None)
        if arrived:
            self._rows_key = None
        return FrameState(
            time_s=float(api.simulation.getTime()),
            ids=ids,
            xyz_m=xyz,
            yaw_rad=yaw,
            speed_mps=speed,
            road_ids=tuple(roads),
            departed=tuple(departed),
            arrived=arrived,
            collisions=collisions,
            teleports=teleports,
        )

    @property
    def time_s(self) -> float:
        return float(self._api.simulation.getTime()) if self._api is not None else float("nan")

    def static(self, agent_id: str) -> AgentStatic:
        """Constants of an agent currently in the simulation."""
        return self._static[agent_id]

    # ------------------------------------------------------------------ ego levers
    def set_ego_manual(self, vid: str) -> None:
        """Turn SUMO's safety checks off for ``vid`` so the planner's mistakes collide."""
        self.api.vehicle.setSpeedMode(vid, 32)  # only respect the physical max decel
        self.api.vehicle.setLaneChangeMode(vid, 0)

    def set_speed(self, vid: str, speed_mps: float) -> None:
        self.api.vehicle.setSpeed(vid, float(speed_mps))

    def move_to_pose(self, vid: str, edge_id: str, lane: int, centre_xy_m, yaw_rad: float) -> None:
        """Place a vehicle's centre at ``centre_xy_m`` with ``yaw_rad`` (converted for SUMO)."""
        length = self._static[vid].size_m[0]
        fx, fy = front_bumper_from_centre(np.asarray(centre_xy_m), yaw_rad, length)
        self.api.vehicle.moveToXY(
            vid, edge_id, lane, float(fx), float(fy), float(sumo_angle_from_yaw(yaw_rad)), 2
        )

    def save_state(self, path: str | os.PathLike) -> None:
        self.api.simulation.saveState(str(path))

    def load_state(self, path: str | os.PathLike) -> None:
        """Restore a saved state (agents keep their subscriptions and constants)."""
        self.api.simulation.loadState(str(path))
        self._rows_key = None
        tc = self._tc
        for vid, st in self._static.items():
            dom = self.api.person if st.is_person else self.api.vehicle
            try:
                dom.subscribe(vid, [tc.VAR_POSITION3D, tc.VAR_ANGLE, tc.VAR_SPEED, tc.VAR_ROAD_ID])
            except Exception:  # noqa: BLE001 - agent may not exist in the restored state
                pass

    # ------------------------------------------------------------------ closed-loop helpers
    # (used by envs/: a fast warm-up and look-ahead bookkeeping; the API above is unchanged)
    def fast_forward(self, until_s: float) -> None:
        """Advance to ``until_s`` in one libsumo call (no per-step frames), then
        register and subscribe every agent present, as :meth:`step` would have.

        Agents that departed and arrived within the jump are never seen; the next
        :meth:`step`'s ``departed`` does not list the agents registered here.
        """
        api = self.api
        if until_s <= self.time_s + 1e-9:
            return
        self._rows_key = None
        t0 = time.perf_counter()
        try:
            api.simulationStep(float(until_s))
        except Exception as exc:
            raise SumoError(f"SUMO fast-forward to t={until_s:.1f} s failed: {exc}") from exc
        finally:
            self.sumo_wall_s += time.perf_counter() - t0
        self.adopt_present()

    def adopt_present(self) -> None:
        """Make the bookkeeping match the agents SUMO holds now: forget the agents
        that are gone, register and subscribe those it does not know (after
        :meth:`fast_forward`, or after a :meth:`load_state` of a state this simulation
        did not save, as :class:`sim.shadow.ShadowSimulation` loads them)."""
        api = self.api
        self._rows_key = None
        present = set(api.vehicle.getIDList())
        for vid in list(self._static):
            if not self._static[vid].is_person and vid not in present:
                self._static.pop(vid, None)
                self._order.pop(vid, None)
        for vid in api.vehicle.getIDList():
            if vid not in self._static:
                self._register(vid, False)
        persons = set(api.person.getIDList())
        for pid in list(self._static):
            if self._static[pid].is_person and pid not in persons:
                self._static.pop(pid, None)
                self._order.pop(pid, None)
        for pid in sorted(persons):
            if pid not in self._static:
                self._register(pid, True)

    def known_agents(self) -> dict[str, AgentStatic]:
        """Constants of every agent currently registered (a copy)."""
        return dict(self._static)

    def bookkeeping(self) -> tuple[dict, dict, int]:
        """A copy of the per-agent bookkeeping, for :meth:`restore_bookkeeping` after a
        :meth:`load_state` (a look-ahead that rolled forward and back)."""
        return dict(self._static), dict(self._order), self._counter

    def restore_bookkeeping(self, book: tuple[dict, dict, int]) -> None:
        self._static, self._order, self._counter = dict(book[0]), dict(book[1]), book[2]
        self._rows_key = None
