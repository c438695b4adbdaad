"""The ego vehicle in SUMO: inserting it on a route, driving it by command, tracking it.

The ego is an ordinary SUMO vehicle whose safety checks are off
(:meth:`sim.runner.SumoSimulation.set_ego_manual`, speed mode 32): it does not
brake for others, for red lights or at the end of a queue, so the planner's
mistakes become real collisions. Longitudinal commands set its speed for the next
step (``v' = clip(v + a dt, 0, v_max)``); steering commands move it with a
kinematic bicycle through ``moveToXY`` (it may then leave its lane and the road).
It keeps SUMO's strategic lane changes so it can follow its route.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from envs.actions import EgoCommand
from envs.config import IntersectionConfig
from envs.road import EgoRoute, LanePath, RoadError, RoadMap
from sim.conventions import DT_S
from sim.runner import FrameState, SumoSimulation

EGO_ID = "drogon_ego"
EGO_TYPE = "drogon_ego_type"
INSERT_TIMEOUT_S = 3.0
"""Give up on an insertion position after this long (s) and draw another."""
INSERT_TRIES = 6
WHEELBASE_FRACTION = 0.6
"""Wheelbase of the steering bicycle model as a fraction of the ego's length."""
LANE_STRATEGIC_ONLY = 1
"""SUMO lane-change mode: strategic changes only (to follow the route)."""


class EgoInsertionError(RuntimeError):
    """The ego could not be inserted into the scenario."""


@dataclass
class EgoState:
    """The ego after a step. World frame, SI units."""

    xy_m: np.ndarray
    yaw_rad: float
    speed_mps: float
    accel_mps2: float = 0.0
    jerk_mps3: float = 0.0
    lane_id: str = ""
    road_id: str = ""


class Ego:
    """Insertion, commands and route bookkeeping of the ego.

    Attributes:
        route: the ego's route.
        ref_path: the route's centre line chosen at insertion (progress and goal).
        lane_path: the centre line from the ego's current lane (observations).
        start_s_m, entry_s_m, exit_s_m, goal_s_m: arc lengths on ``ref_path``.
        s_m: current arc length on ``ref_path``.
        lane_s_m: current arc length on ``lane_path``.
        state: the latest :class:`EgoState`.
        speed_limit_mps: the current lane's limit.
        vid: the ego's SUMO vehicle id (:data:`EGO_ID` in the single-ego env).
    """

    def __init__(self, road: RoadMap, config: IntersectionConfig, vid: str = EGO_ID) -> None:
        self.road = road
        self.config = config
        self.vid = vid
        self.state: EgoState | None = None
        self._limits: dict[str, float] = {}

    # ------------------------------------------------------------------ insertion
    @staticmethod
    def define_type(sim: SumoSimulation, config: IntersectionConfig) -> None:
        vt = sim.api.vehicletype
        if EGO_TYPE in vt.getIDList():
            return
        vt.copy("DEFAULT_VEHTYPE", EGO_TYPE)
        vt.setVehicleClass(EGO_TYPE, "passenger")
        vt.setLength(EGO_TYPE, config.ego_length_m)
        vt.setWidth(EGO_TYPE, config.ego_width_m)
        vt.setMinGap(EGO_TYPE, 0.5)
        vt.setMaxSpeed(EGO_TYPE, config.ego_max_speed_mps)
        vt.setAccel(EGO_TYPE, max(config.accel_range_mps2[1], 0.1))
        vt.setDecel(EGO_TYPE, max(-config.accel_range_mps2[0], 0.1))
        vt.setEmergencyDecel(EGO_TYPE, max(-config.accel_range_mps2[0], 0.1))
        vt.setImperfection(EGO_TYPE, 0.0)
        vt.setSpeedFactor(EGO_TYPE, 1.0)
        vt.setColor(EGO_TYPE, (230, 30, 30, 255))

    def choose_route(self, rng: np.random.Generator) -> EgoRoute:
        c = self.config
        routes = self.road.routes
        if c.ego_origin_arm is not None:
            routes = [r for r in routes if r.origin_arm == c.ego_origin_arm]
        if c.ego_dest_arm is not None:
            routes = [r for r in routes if r.dest_arm == c.ego_dest_arm]
        if not routes:
            raise RoadError(
                f"no ego route with origin arm {c.ego_origin_arm} and destination arm "
                f"{c.ego_dest_arm}; routes: {[(r.origin_arm, r.dest_arm) for r in self.road.routes]}"
            )
        origins = sorted({r.origin_arm for r in routes})
        o = origins[int(rng.integers(len(origins)))]
        cand = [r for r in routes if r.origin_arm == o]
        return cand[int(rng.integers(len(cand)))]

    def insert(
        self,
        sim: SumoSimulation,
        rng: np.random.Generator,
        on_frame,
        manual: bool = True,
        route: EgoRoute | None = None,
    ) -> FrameState:
        """Insert the ego on a drawn route and position; step until it is in the net.

        ``on_frame(frame)`` is called for every step taken while waiting. With
        ``manual=False`` SUMO keeps driving it safely until :meth:`take_control`
        (several egos inserted one after the other). ``route`` fixes the route
        instead of drawing one.

        Raises:
            EgoInsertionError: no insertion succeeded after :data:`INSERT_TRIES` tries.
        """
        c = self.config
        self.define_type(sim, c)
        api = sim.api
        fixed, vid = route, self.vid
        for attempt in range(INSERT_TRIES):
            route = fixed if fixed is not None else self.choose_route(rng)
            path = self.road.path(route.edges)
            entry, exit_ = self.road.junction_span(path)
            d = float(rng.uniform(*c.start_before_entry_m))
            lane, pos, s0 = self._depart_lane_pos(path, max(entry - d, 1.0))
            edge = lane.rsplit("_", 1)[0]
            edges = route.edges[route.edges.index(edge) :]
            limit = self._limit(api, lane)
            v0 = (
                float(rng.uniform(*c.start_speed_frac)) * limit
                if attempt < INSERT_TRIES - 2
                else 0.0
            )
            rid = f"{vid}_route_{attempt}_{sim.time_s:.1f}"
            api.route.add(rid, list(edges))
            api.vehicle.add(
                vid,
                rid,
                typeID=EGO_TYPE,
                depart="now",
                departLane=lane.rsplit("_", 1)[1],
                departPos=f"{pos:.2f}",
                departSpeed=f"{v0:.2f}",
            )
            for _ in range(int(round(INSERT_TIMEOUT_S / DT_S))):
                frame = sim.step()
                on_frame(frame)
                if vid in frame.ids:
                    if manual:
                        self.take_control(sim)
                    self._start(route, edges, path, entry, exit_, s0, frame, api)
                    return frame
            api.vehicle.remove(vid)
            frame = sim.step()
            on_frame(frame)
        raise EgoInsertionError(
            f"could not insert the ego in scenario {self.road.files.name!r} after {INSERT_TRIES} tries"
        )

    def take_control(self, sim: SumoSimulation) -> None:
        """Turn SUMO's safety checks off for the ego: from now on the actions drive it."""
        sim.set_ego_manual(self.vid)
        sim.api.vehicle.setLaneChangeMode(self.vid, LANE_STRATEGIC_ONLY)

    def _depart_lane_pos(self, path: LanePath, s_m: float) -> tuple[str, float, float]:
        """The normal lane containing arc length ``s_m`` (or the last one before it)."""
        acc = 0.0
        best = None
        for ln in path.lane_ids:
            shape = self.road._lane_shape[ln]
            seg = float(np.linalg.norm(np.diff(shape, axis=0), axis=1).sum())
            if not ln.startswith(":"):
                if acc <= s_m <= acc + seg:
                    return ln, max(s_m - acc, 0.5), s_m
                if acc + seg < s_m:
                    best = (ln, max(seg - 1.0, 0.5), acc + max(seg - 1.0, 0.5))
            acc += seg
        if best is None:
            raise RoadError(f"no lane to start on along {path.lane_ids}")
        return best

    def _start(self, route, edges, path, entry, exit_, s0, frame: FrameState, api) -> None:
        self.route = route
        self.edges = tuple(edges)
        self.ref_path = path
        self.entry_s_m, self.exit_s_m = entry, exit_
        self.goal_s_m = min(exit_ + self.config.goal_after_exit_m, path.length_m - 1.0)
        i = frame.ids.index(self.vid)
        xy = frame.xyz_m[i, :2].copy()
        s, _ = path.project_near(xy, s0 - 20.0, s0 + 20.0)
        self.start_s_m = self.s_m = s
        lane = api.vehicle.getLaneID(self.vid)
        self.lane_path = path
        self._lane_path_for(lane)
        self.lane_s_m, _ = self.lane_path.project_near(xy, 0.0, self.lane_path.length_m)
        self.state = EgoState(
            xy,
            float(frame.yaw_rad[i]),
            float(frame.speed_mps[i]),
            lane_id=lane,
            road_id=frame.road_ids[i],
        )
        self.speed_limit_mps = self._limit(api, lane)

    def _limit(self, api, lane: str) -> float:
        if lane not in self._limits:
            try:
                self._limits[lane] = float(api.lane.getMaxSpeed(lane))
            except Exception:  # noqa: BLE001 - an unknown lane keeps the last limit
                self._limits[lane] = getattr(self, "speed_limit_mps", 13.89)
        return self._limits[lane]

    def _lane_path_for(self, lane: str) -> None:
        if lane in self.lane_path.lane_ids or lane.startswith(":"):
            return
        edge = lane.rsplit("_", 1)[0]
        if edge not in self.edges:
            return
        rest = self.edges[self.edges.index(edge) :]
        try:
            self.lane_path = self.road.path(rest, lane)
        except RoadError:
            pass

    @property
    def route_length_m(self) -> float:
        return self.goal_s_m - self.start_s_m

    @property
    def progress_m(self) -> float:
        return self.s_m - self.start_s_m

    # ------------------------------------------------------------------ commands
    def apply(self, sim: SumoSimulation, cmd: EgoCommand) -> None:
        """Send the command for the next step to SUMO."""
        st = self.state
        v = min(max(st.speed_mps + cmd.accel_mps2 * DT_S, 0.0), self.config.ego_max_speed_mps)
        if cmd.steer_rad is None:
            sim.set_speed(self.vid, v)
            return
        wb = WHEELBASE_FRACTION * self.config.ego_length_m
        yaw = st.yaw_rad + v / wb * math.tan(cmd.steer_rad) * DT_S
        xy = st.xy_m + v * DT_S * np.array([math.cos(yaw), math.sin(yaw)])
        sim.set_speed(self.vid, v)
        edge = st.road_id if st.road_id and not st.road_id.startswith(":") else ""
        lane = int(st.lane_id.rsplit("_", 1)[1]) if edge and st.lane_id else -1
        sim.move_to_pose(self.vid, edge, lane, xy, yaw)

    def update(self, sim: SumoSimulation, frame: FrameState) -> bool:
        """Read the ego's new state from ``frame``; False if it is no longer in the net."""
        try:
            i = frame.ids.index(self.vid)
        except ValueError:
            return False
        st = self.state
        xy = frame.xyz_m[i, :2].copy()
        speed = float(frame.speed_mps[i])
        acc = (speed - st.speed_mps) / DT_S
        lane = sim.api.vehicle.getLaneID(self.vid)
        if lane != st.lane_id and lane:
            self.speed_limit_mps = self._limit(sim.api, lane)
            old = self.lane_path
            self._lane_path_for(lane)
            if self.lane_path is not old:
                self.lane_s_m, _ = self.lane_path.project_near(xy, 0.0, 30.0)
        self.state = EgoState(
            xy,
            float(frame.yaw_rad[i]),
            speed,
            acc,
            (acc - st.accel_mps2) / DT_S,
            lane or st.lane_id,
            frame.road_ids[i],
        )
        self.s_m, _ = self.ref_path.project_near(xy, self.s_m - 5.0, self.s_m + 15.0)
        self.lane_s_m, _ = self.lane_path.project_near(
            xy, self.lane_s_m - 5.0, self.lane_s_m + 15.0
        )
        return True
