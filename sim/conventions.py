"""Frame, unit and class conventions: the one place SUMO's values are converted.

Conventions used everywhere else in drogon-sim:

* SI units: metres, seconds, metres per second, radians.
* Poses are the **centre** of the agent's bounding box; yaw is in radians,
  counter-clockwise from the +x axis, wrapped to ``[-pi, pi)``.
* SUMO reports a vehicle's position at the middle of its **front bumper** and
  its heading in **compass degrees** (0 = north = +y, clockwise). Only the
  functions in this module convert those values.
* Axis order ``(batch..., agents, time, features)`` with a boolean ``valid``
  mask; missing data is never NaN.
* The BEV raster: ``H = W = size_px`` cells of ``res_m``; the local frame's
  origin is the grid centre, +x points right (increasing column) and +y up
  (decreasing row). ``raster_from_local`` maps local metres to pixel (col, row)
  with the centre of cell ``(r, c)`` at ``(c + 0.5, r + 0.5)``.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np

DT_S = 0.1
"""Simulation and recording step (10 Hz, as HID); also the closed-loop env step."""

NUM_ZONES = 5
"""G: the intention classes, HID's zones relative to an ego (0 = the middle, 1..4 = the
arms clockwise from the ego's own; a three-way junction leaves one unused)."""


class AgentClass(enum.IntEnum):
    """Agent classes (HID's eight categories, folded onto SUMO's vClasses)."""

    CAR = 0
    TRUCK = 1
    BUS = 2
    MOTORCYCLE = 3
    BICYCLE = 4
    PEDESTRIAN = 5
    OTHER_VEHICLE = 6
    ANIMAL = 7


# Maximum plausible speed per class (m/s), used by plausibility checks.
MAX_SPEED_MPS: dict[AgentClass, float] = {
    AgentClass.CAR: 50.0,
    AgentClass.TRUCK: 40.0,
    AgentClass.BUS: 35.0,
    AgentClass.MOTORCYCLE: 50.0,
    AgentClass.BICYCLE: 15.0,
    AgentClass.PEDESTRIAN: 4.0,
    AgentClass.OTHER_VEHICLE: 40.0,
    AgentClass.ANIMAL: 10.0,
}

_SUMO_VCLASS_TO_CLASS: dict[str, AgentClass] = {
    "passenger": AgentClass.CAR,
    "private": AgentClass.CAR,
    "taxi": AgentClass.CAR,
    "evehicle": AgentClass.CAR,
    "delivery": AgentClass.TRUCK,
    "truck": AgentClass.TRUCK,
    "trailer": AgentClass.TRUCK,
    "bus": AgentClass.BUS,
    "coach": AgentClass.BUS,
    "motorcycle": AgentClass.MOTORCYCLE,
    "moped": AgentClass.MOTORCYCLE,
    "bicycle": AgentClass.BICYCLE,
    "pedestrian": AgentClass.PEDESTRIAN,
}

# HID/H3D label names (matched case-insensitively).
_HID_NAME_TO_CLASS: dict[str, AgentClass] = {
    "car": AgentClass.CAR,
    "pedestrian": AgentClass.PEDESTRIAN,
    "cyclist": AgentClass.BICYCLE,
    "other vehicle": AgentClass.OTHER_VEHICLE,
    "other_vehicle": AgentClass.OTHER_VEHICLE,
    "bus": AgentClass.BUS,
    "truck": AgentClass.TRUCK,
    "motorcyclist": AgentClass.MOTORCYCLE,
    "animals": AgentClass.ANIMAL,
    "animal": AgentClass.ANIMAL,
}


def class_from_sumo_vclass(vclass: str) -> AgentClass:
    """Map a SUMO vClass string to an :class:`AgentClass` (unknown -> OTHER_VEHICLE)."""
    return _SUMO_VCLASS_TO_CLASS.get(vclass, AgentClass.OTHER_VEHICLE)


def class_from_hid_name(name: str) -> AgentClass:
    """Map an HID/H3D class name (case-insensitive) to an :class:`AgentClass`.

    Raises:
        ValueError: the name is not one of HID's eight classes.
    """
    key = name.strip().lower()
    if key not in _HID_NAME_TO_CLASS:
        known = sorted({k for k in _HID_NAME_TO_CLASS})
        raise ValueError(f"unknown HID class name {name!r}; known: {known}")
    return _HID_NAME_TO_CLASS[key]


def wrap_angle(yaw_rad: np.ndarray | float) -> np.ndarray | float:
    """Wrap an angle (radians) to ``[-pi, pi)``."""
    return (np.asarray(yaw_rad) + np.pi) % (2.0 * np.pi) - np.pi


def yaw_from_sumo_angle(angle_deg: np.ndarray | float) -> np.ndarray | float:
    """SUMO compass heading (degrees, 0 = north, clockwise) -> yaw (rad, CCW from +x)."""
    return wrap_angle(np.deg2rad(90.0 - np.asarray(angle_deg, dtype=np.float64)))


def sumo_angle_from_yaw(yaw_rad: np.ndarray | float) -> np.ndarray | float:
    """Yaw (rad, CCW from +x) -> SUMO compass heading (degrees in ``[0, 360)``)."""
    return (90.0 - np.rad2deg(np.asarray(yaw_rad, dtype=np.float64))) % 360.0


def centre_from_front_bumper(
    front_xy_m: np.ndarray, yaw_rad: np.ndarray, length_m: np.ndarray
) -> np.ndarray:
    """Shift SUMO's front-bumper position back by half the length.

    Args:
        front_xy_m: ``(..., 2)`` front-bumper middle, world frame, metres.
        yaw_rad: ``(...)`` yaw, radians CCW from +x.
        length_m: ``(...)`` vehicle length, metres.

    Returns:
        ``(..., 2)`` box centre, world frame, metres.
    """
    front_xy_m = np.asarray(front_xy_m, dtype=np.float64)
    half = 0.5 * np.asarray(length_m, dtype=np.float64)
    yaw = np.asarray(yaw_rad, dtype=np.float64)
    return front_xy_m - np.stack([np.cos(yaw) * half, np.sin(yaw) * half], axis=-1)


def front_bumper_from_centre(
    centre_xy_m: np.ndarray, yaw_rad: np.ndarray, length_m: np.ndarray
) -> np.ndarray:
    """Inverse of :func:`centre_from_front_bumper` (for ``moveToXY``)."""
    centre_xy_m = np.asarray(centre_xy_m, dtype=np.float64)
    half = 0.5 * np.asarray(length_m, dtype=np.float64)
    yaw = np.asarray(yaw_rad, dtype=np.float64)
    return centre_xy_m + np.stack([np.cos(yaw) * half, np.sin(yaw) * half], axis=-1)


def se2(x_m: float, y_m: float, yaw_rad: float) -> np.ndarray:
    """3x3 homogeneous transform ``world_from_local`` of a pose (x, y, yaw)."""
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    return np.array([[c, -s, x_m], [s, c, y_m], [0.0, 0.0, 1.0]], dtype=np.float64)


def invert_se2(t: np.ndarray) -> np.ndarray:
    """Invert a 3x3 rigid 2D transform."""
    r = t[:2, :2]
    out = np.eye(3, dtype=np.float64)
    out[:2, :2] = r.T
    out[:2, 2] = -r.T @ t[:2, 2]
    return out


def transform_points(t: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Apply a 3x3 transform to ``(..., 2)`` points."""
    xy = np.asarray(xy, dtype=np.float64)
    return xy @ t[:2, :2].T + t[:2, 2]


@dataclass(frozen=True)
class BevGrid:
    """A square top-down grid centred on the local frame's origin.

    Attributes:
        size_px: cells per side (H = W); the paper uses 160.
        res_m: cell size in metres; the paper uses 0.5.
    """

    size_px: int = 160
    res_m: float = 0.5

    def __post_init__(self) -> None:
        if self.size_px <= 0:
            raise ValueError(f"BevGrid.size_px must be > 0, got {self.size_px}")
        if not self.res_m > 0:
            raise ValueError(f"BevGrid.res_m must be > 0, got {self.res_m}")

    @property
    def extent_m(self) -> float:
        """Side length of the grid in metres."""
        return self.size_px * self.res_m

    @property
    def raster_from_local(self) -> np.ndarray:
        """3x3 matrix: local metres (x right, y up) -> raster (col, row) in pixels."""
        half = 0.5 * self.extent_m
        inv = 1.0 / self.res_m
        return np.array(
            [[inv, 0.0, half * inv], [0.0, -inv, half * inv], [0.0, 0.0, 1.0]],
            dtype=np.float64,
        )

    @property
    def local_from_raster(self) -> np.ndarray:
        """Inverse of :attr:`raster_from_local`."""
        return np.linalg.inv(self.raster_from_local)

    def cell_centres_local(self) -> np.ndarray:
        """``(H, W, 2)`` local-frame coordinates (m) of every cell centre."""
        idx = np.arange(self.size_px, dtype=np.float64) + 0.5
        cols, rows = np.meshgrid(idx, idx)
        pix = np.stack([cols, rows], axis=-1)
        return transform_points(self.local_from_raster, pix)
