"""What one closed-loop episode leaves behind: the ego's track and its events.

The env appends one row per SUMO step (10 Hz); :mod:`envs.metrics` turns the log
into numbers. World frame, SI units.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class CollisionEvent:
    """A collision of the ego with another agent.

    Attributes:
        time_s: simulation time of the step it was detected in.
        other_id: the other agent's SUMO id.
        other_class: its :class:`sim.conventions.AgentClass` value.
        at_fault: the ego is at fault (rule in :func:`envs.metrics.ego_at_fault`).
        kind: "rear" (same direction), "crossing" or "frontal" (see the rule).
        source: "sumo" (SUMO reported it) or "geometry" (box overlap found by the env).
    """

    time_s: float
    other_id: str
    other_class: int
    at_fault: bool
    kind: str
    source: str


@dataclass
class EpisodeLog:
    """The ego's track and events of one episode (one row per 0.1 s step).

    Attributes:
        scenario: scenario name.
        seed: the episode's seed (None for an unseeded reset).
        route: ``(origin_arm, dest_arm)`` absolute zones.
        route_length_m: arc length from the ego's start to its goal.
        t_s, xy_m, yaw_rad, speed_mps, accel_mps2: per-step ego state.
        progress_m: per-step arc length travelled along the route from the start.
        offroad_m: per-step largest distance of an ego box corner outside the drivable area.
        ttc_s: per-step time to collision (``inf`` when none within the horizon).
        speed_limit_mps: per-step speed limit of the ego's lane.
        in_junction: per-step: the ego's front is on one of the junction's internal
            lanes (SUMO puts a vehicle there once its front bumper crosses the stop line).
        front_to_entry_m: per-step arc length from the ego's front bumper to the
            junction entry (the stop line) along its route; negative once past it.
        signal: per-step SUMO state character of the ego's next traffic-light link
            ("r", "y", "G", ... ; "" when there is none within range or it is behind).
        heading_error_rad: per-step absolute angle between the ego's heading and the
            direction of the lane SUMO places it on, in [0, pi] (0 off any known lane).
        junction_control: SUMO type of the junction of interest ("traffic_light",
            "allway_stop", "priority", ...).
        collisions: collision events (the first one ends the episode).
        termination: "collision", "offroad", "arrived", "ego_lost", "time_limit",
            "sumo_error" or "".
        error: what went wrong when ``termination == "sumo_error"``.
        arrival_time_s: seconds from the start to arrival (None if it did not arrive).
    """

    scenario: str = ""
    seed: int | None = None
    route: tuple[int, int] = (0, 0)
    route_length_m: float = 0.0
    t_s: list[float] = field(default_factory=list)
    xy_m: list[tuple[float, float]] = field(default_factory=list)
    yaw_rad: list[float] = field(default_factory=list)
    speed_mps: list[float] = field(default_factory=list)
    accel_mps2: list[float] = field(default_factory=list)
    progress_m: list[float] = field(default_factory=list)
    offroad_m: list[float] = field(default_factory=list)
    ttc_s: list[float] = field(default_factory=list)
    speed_limit_mps: list[float] = field(default_factory=list)
    in_junction: list[bool] = field(default_factory=list)
    front_to_entry_m: list[float] = field(default_factory=list)
    signal: list[str] = field(default_factory=list)
    heading_error_rad: list[float] = field(default_factory=list)
    junction_control: str = ""
    collisions: list[CollisionEvent] = field(default_factory=list)
    termination: str = ""
    error: str = ""
    arrival_time_s: float | None = None

    def append(
        self,
        t_s: float,
        xy_m: tuple[float, float],
        yaw_rad: float,
        speed_mps: float,
        accel_mps2: float,
        progress_m: float,
        offroad_m: float,
        ttc_s: float,
        speed_limit_mps: float,
        in_junction: bool = False,
        front_to_entry_m: float = 0.0,
        signal: str = "",
        heading_error_rad: float = 0.0,
    ) -> None:
        """Add one step's row (the last four feed :mod:`envs.infractions`)."""
        self.t_s.append(t_s)
        self.xy_m.append(xy_m)
        self.yaw_rad.append(yaw_rad)
        self.speed_mps.append(speed_mps)
        self.accel_mps2.append(accel_mps2)
        self.progress_m.append(progress_m)
        self.offroad_m.append(offroad_m)
        self.ttc_s.append(ttc_s)
        self.speed_limit_mps.append(speed_limit_mps)
        self.in_junction.append(bool(in_junction))
        self.front_to_entry_m.append(float(front_to_entry_m))
        self.signal.append(signal)
        self.heading_error_rad.append(float(heading_error_rad))

    @property
    def num_steps(self) -> int:
        return len(self.t_s)

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1] - self.t_s[0]) if len(self.t_s) > 1 else 0.0

    def arrays(self) -> dict[str, np.ndarray]:
        """The per-step lists as float64 arrays (``xy_m`` is ``(T, 2)``)."""
        return {
            "t_s": np.asarray(self.t_s, np.float64),
            "xy_m": np.asarray(self.xy_m, np.float64).reshape(-1, 2),
            "yaw_rad": np.asarray(self.yaw_rad, np.float64),
            "speed_mps": np.asarray(self.speed_mps, np.float64),
            "accel_mps2": np.asarray(self.accel_mps2, np.float64),
            "progress_m": np.asarray(self.progress_m, np.float64),
            "offroad_m": np.asarray(self.offroad_m, np.float64),
            "ttc_s": np.asarray(self.ttc_s, np.float64),
            "speed_limit_mps": np.asarray(self.speed_limit_mps, np.float64),
            "in_junction": np.asarray(self.in_junction, bool),
            "front_to_entry_m": np.asarray(self.front_to_entry_m, np.float64),
            "heading_error_rad": np.asarray(self.heading_error_rad, np.float64),
        }
