"""Recorded agent tracks of one episode (the recorder's output, the dataset's input)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Tracks:
    """All agents of one episode, on a common 10 Hz time base. World frame, SI units.

    Missing data is marked by ``valid``; invalid entries are zero, never NaN.

    Attributes:
        agent_ids: ``(A,)`` SUMO ids (vehicles and persons).
        agent_class: ``(A,)`` int8 :class:`sim.conventions.AgentClass`.
        t_s: ``(T,)`` float64 simulation time of each frame, seconds.
        xyz_m: ``(A, T, 3)`` float32 box centre (z = bottom of the box).
        yaw_rad: ``(A, T)`` float32 yaw, radians CCW from +x.
        size_m: ``(A, 3)`` float32 length, width, height.
        speed_mps: ``(A, T)`` float32 speed along the heading.
        zone: ``(A, T)`` int8 absolute zone the centre is in (0 = middle,
            1..4 = arms clockwise from arm 1 of ``zones.json``; -1 = none).
        dest_zone: ``(A,)`` int8 absolute zone of the route's destination arm
            (-1 unknown, e.g. pedestrians without a route end arm).
        valid: ``(A, T)`` bool, agent present in that frame.
        is_ego: ``(A,)`` bool, agents chosen as sensor carriers (egos).
    """

    agent_ids: tuple[str, ...]
    agent_class: np.ndarray
    t_s: np.ndarray
    xyz_m: np.ndarray
    yaw_rad: np.ndarray
    size_m: np.ndarray
    speed_mps: np.ndarray
    zone: np.ndarray
    dest_zone: np.ndarray
    valid: np.ndarray
    is_ego: np.ndarray

    def __post_init__(self) -> None:
        a, t = len(self.agent_ids), len(self.t_s)
        expect = {
            "agent_class": (a,),
            "xyz_m": (a, t, 3),
            "yaw_rad": (a, t),
            "size_m": (a, 3),
            "speed_mps": (a, t),
            "zone": (a, t),
            "dest_zone": (a,),
            "valid": (a, t),
            "is_ego": (a,),
        }
        for name, shape in expect.items():
            got = np.shape(getattr(self, name))
            if got != shape:
                raise ValueError(f"Tracks.{name} has shape {got}, expected {shape}")

    @property
    def num_agents(self) -> int:
        return len(self.agent_ids)

    @property
    def num_frames(self) -> int:
        return len(self.t_s)

    def arrays(self) -> dict[str, np.ndarray]:
        """All array fields by name (for storage)."""
        return {
            "agent_class": self.agent_class,
            "t_s": self.t_s,
            "xyz_m": self.xyz_m,
            "yaw_rad": self.yaw_rad,
            "size_m": self.size_m,
            "speed_mps": self.speed_mps,
            "zone": self.zone,
            "dest_zone": self.dest_zone,
            "valid": self.valid,
            "is_ego": self.is_ego,
        }
