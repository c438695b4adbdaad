"""One ego's side of an episode, shared by the single-ego env and each ego of the multi-ego env.

:class:`EgoSide` holds what is measured of one ego at each simulation step and what it
observes: its pose and body, the collision, off-road and TTC tests, the row of the
infraction metrics (in the junction, distance to the stop line, next signal, heading
error), the next traffic-light link, the episode log's step row and the observation's
:class:`envs.observations.EgoView`. :class:`envs.intersection_env.SumoDrivingEnv` and
:class:`envs.multi_agent.EgoSlot` both are one, so an ego's metrics and observation mean
the same in either env.

A host holds ``ego`` (:class:`envs.ego.Ego`), ``config``, ``agents`` (the other agents'
latest :class:`envs.traffic.AgentFrame`), ``episode``, ``sim``, ``road`` and ``scene``:
the object that knows the intersection, with ``junction_prefix``, ``has_tls``,
``junction_control``, ``action_type``, ``obs_types`` and ``entry_time`` (when each
vehicle first entered the junction). The single-ego env is its own scene; an ego of the
multi-ego env shares the env's.
"""

from __future__ import annotations

import math

import numpy as np

from envs import fastgeom
from envs import infractions as I
from envs import metrics as M
from envs.episode import CollisionEvent
from envs.observations import SIGNAL_RANGE_M, EgoView, nearest_agents
from sim.runner import FrameState

SIGNAL_VALUES = {"r": 1.0, "R": 1.0, "u": 1.0, "y": 0.5, "Y": 0.5}
"""The observation's ``signal_state`` of a SUMO link state (1 red, 0.5 yellow, 0 else)."""


class EgoSide:
    """Per-ego measurements and observation (see the module docstring); a mixin."""

    def _begin_ego_side(self) -> None:
        """Forget the previous episode's stop, signal and body caches."""
        self._stop_done = False
        self._signal_cache: tuple[float, str, float] = (math.nan, "", SIGNAL_RANGE_M)
        self._corner_cache: tuple = (None, None)
        self._last_view: EgoView | None = None
        self._ego_diag_m = math.hypot(self.config.ego_length_m, self.config.ego_width_m)

    # ------------------------------------------------------------------ body
    def ego_pose(self) -> tuple[float, float, float, float]:
        """x, y (m), yaw (rad), speed (m/s) of the ego now (the history's ego row)."""
        st = self.ego.state
        return (float(st.xy_m[0]), float(st.xy_m[1]), st.yaw_rad, st.speed_mps)

    def ego_corners(self) -> np.ndarray:
        """The ego's body rectangle now, (4, 2) world corners (computed once per pose)."""
        st = self.ego.state
        key = (float(st.xy_m[0]), float(st.xy_m[1]), st.yaw_rad)
        if self._corner_cache[0] != key:
            c, s = math.cos(st.yaw_rad), math.sin(st.yaw_rad)
            hl, hw = 0.5 * self.config.ego_length_m, 0.5 * self.config.ego_width_m
            x, y = key[0], key[1]
            self._corner_cache = (
                key,
                np.array(
                    [
                        [x + c * hl - s * hw, y + s * hl + c * hw],
                        [x - c * hl - s * hw, y - s * hl + c * hw],
                        [x - c * hl + s * hw, y - s * hl - c * hw],
                        [x + c * hl + s * hw, y + s * hl - c * hw],
                    ]
                ),
            )
        return self._corner_cache[1]

    def offroad_m(self) -> float:
        """How far (m) the ego's body reaches outside the drivable area (0 on it)."""
        d = self.road.drivable  # = d.distance_outside_m(corners).max(), compiled
        return fastgeom.max_outside_m(self.ego_corners(), d.origin_xy_m, d.res_m, d.outside_m)

    # ------------------------------------------------------------------ tests
    def record_collisions(self, frame: FrameState) -> bool:
        """Log this step's collisions of the ego (SUMO's report, or the bodies overlap),
        each with its fault; whether it collided."""
        vid, ag, st = self.ego.vid, self.agents, self.ego.state
        others = {b if a == vid else a: "sumo" for a, b in frame.collisions if vid in (a, b)}
        if ag.ids:
            # = box_corners + boxes_overlap for the boxes near enough to touch (compiled)
            for k in fastgeom.overlapping(
                self.ego_corners(), ag.xy_m, ag.yaw_rad, ag.length_m, ag.width_m,
                st.xy_m, 0.5 * self._ego_diag_m,
            ):  # fmt: skip
                others.setdefault(ag.ids[k], "geometry")
        if not others:
            return False
        row = {v: i for i, v in enumerate(ag.ids)}
        entry = self.scene.entry_time
        for oid, source in sorted(others.items()):
            i = row.get(oid)
            if i is None:
                continue
            fault, kind = M.ego_at_fault(
                st.xy_m, st.yaw_rad, st.speed_mps, ag.xy_m[i], float(ag.yaw_rad[i]),
                entry.get(vid), entry.get(oid),
            )  # fmt: skip
            self.episode.collisions.append(
                CollisionEvent(frame.time_s, oid, int(ag.agent_class[i]), fault, kind, source)
            )
        return bool(self.episode.collisions)

    def front_to_entry_m(self) -> float:
        """Distance (m) from the ego's front to the junction's entry along its path."""
        return self.ego.entry_s_m - self.ego.s_m - 0.5 * self.config.ego_length_m

    def next_signal(self) -> tuple[str, float]:
        """SUMO state character and distance (m, from the ego's front) of the ego's next
        traffic-light link within :data:`SIGNAL_RANGE_M` (``("", SIGNAL_RANGE_M)`` if none);
        read once per simulation step."""
        t = self.sim.time_s if self.sim is not None else math.nan
        if self._signal_cache[0] != t:
            ch, dist = "", SIGNAL_RANGE_M
            try:
                for _tls, _idx, d, state in self.sim.api.vehicle.getNextTLS(self.ego.vid):
                    if d <= SIGNAL_RANGE_M:
                        ch, dist = state, float(d)
                    break
            except Exception:  # noqa: BLE001 - no signal information (e.g. ego just left)
                pass
            self._signal_cache = (t, ch, dist)
        return self._signal_cache[1], self._signal_cache[2]

    def junction_row(self) -> tuple[bool, float, str, float]:
        """In the junction, front-to-stop-line distance (m), next signal character and
        heading error (rad) of the ego now (the inputs of :mod:`envs.infractions`)."""
        scene, st = self.scene, self.ego.state
        inside = st.road_id.startswith(scene.junction_prefix)
        front = self.front_to_entry_m()
        signal = ""
        if scene.has_tls and not inside and front < SIGNAL_RANGE_M:
            signal = self.next_signal()[0]
        if (
            not self._stop_done
            and st.speed_mps < I.STOP_SPEED_MPS
            and -0.5 <= front <= I.STOP_ZONE_M
            and not inside
        ):
            self._stop_done = True
        err = 0.0
        if scene.action_type.steering:  # lane-following actions keep the ego on its lanes
            h = self.road.lane_heading_rad(st.lane_id, st.xy_m)
            if h is not None:
                err = abs((st.yaw_rad - h + math.pi) % (2 * math.pi) - math.pi)
        return inside, front, signal, err

    # ------------------------------------------------------------------ the log
    def log_step(self, offroad_m: float) -> None:
        """Append the ego's row of this step to the episode log."""
        st, ag, c = self.ego.state, self.agents, self.config
        ttc = fastgeom.time_to_collision_s(  # = M.time_to_collision_s, compiled
            st.xy_m, st.yaw_rad, st.speed_mps, (c.ego_length_m, c.ego_width_m),
            ag.xy_m, ag.yaw_rad, ag.speed_mps, ag.length_m, ag.width_m,
            M.TTC_HORIZON_S, M.TTC_STEP_S, M.STOPPED_SPEED_MPS, M.SAME_DIRECTION_RAD,
        )  # fmt: skip
        self.episode.append(
            round(self.sim.time_s - self._t0, 6),
            (float(st.xy_m[0]), float(st.xy_m[1])),
            st.yaw_rad,
            st.speed_mps,
            st.accel_mps2,
            self.ego.progress_m,
            offroad_m,
            ttc,
            self.ego.speed_limit_mps,
            *self.junction_row(),
        )

    # ------------------------------------------------------------------ observation
    def ego_view(self) -> EgoView:
        """The ego as observation types see it."""
        scene, e, st = self.scene, self.ego, self.ego.state
        sig, dist = 0.0, SIGNAL_RANGE_M
        if scene.has_tls:
            ch, d = self.next_signal()
            if ch:
                sig, dist = SIGNAL_VALUES.get(ch, 0.0), d
        elif scene.junction_control in I.STOP_CONTROLS and not self._stop_done:
            # An all-way stop is a red light until the ego has stood at its stop line.
            front = self.front_to_entry_m()
            if -1.0 < front < SIGNAL_RANGE_M and not st.road_id.startswith(scene.junction_prefix):
                sig, dist = 1.0, max(front, 0.0)
        # Junction entry/exit and goal are measured on the reference path, the path
        # ahead on the current lane: shift the lane path so both share the ego's position.
        shift = e.lane_s_m - e.s_m
        return EgoView(
            xy_m=st.xy_m,
            yaw_rad=st.yaw_rad,
            speed_mps=st.speed_mps,
            accel_mps2=st.accel_mps2,
            length_m=self.config.ego_length_m,
            width_m=self.config.ego_width_m,
            speed_limit_mps=e.speed_limit_mps,
            s_m=e.lane_s_m,
            entry_s_m=e.entry_s_m + shift,
            exit_s_m=e.exit_s_m + shift,
            goal_s_m=e.goal_s_m + shift,
            signal_state=sig,
            signal_dist_m=dist,
            path=e.lane_path,
        )

    def ego_observation(self) -> dict[str, np.ndarray]:
        """The ego's observation now: every observation type of the scene, over its
        nearest agents (``observed_ids`` says which, in row order)."""
        view = self.ego_view()
        c = self.config
        idx = nearest_agents(view.xy_m, self.agents, c.max_agents, c.obs_range_m)
        self.observed_ids = tuple(self.agents.ids[i] for i in idx)
        self._last_view = view
        out: dict[str, np.ndarray] = {}
        for o in self.scene.obs_types:
            out.update(o.observe(view, self.agents, idx, self))
        return out
