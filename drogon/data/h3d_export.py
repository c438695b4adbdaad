"""Write scenarios in the H3D layout (PLY clouds, label, odometry and GPS files).

Pure functions over arrays, so any source (the synthetic dataset, a test) can
export: per frame a sensor-frame cloud, the sensor-frame boxes
(:class:`drogon.data.h3d.FrameLabels`) and the ego odometry. The files are
exactly what :func:`drogon.data.h3d.read_scenario` reads:

* ``pointcloud1_FFF.ply``: binary PLY with float32 ``x, y, z, radius,
  confidence`` (``radius`` carries the intensity in [0, 1], ``confidence`` 1);
* ``labels_3d1_FFF.txt``: ``class, track_id, state, cx, cy, cz, length,
  width, height, yaw_rad`` (+ ``zone`` when given), no header, sensor frame,
  ``cz`` the box centre;
* ``odom_FFF.txt``: ``x y z roll pitch yaw`` of the sensor in the world;
* ``gps_FFF.csv``: the 21-column header and one row (timestamp, zeros: there
  is no geodetic position in a simulation);
* optional ``zones.json`` (:mod:`scenarios.zones` schema) and
  ``drivable_polygons.json``.

Every file is written to a temporary name and renamed, so an interrupted
export leaves complete files only. ``layout="subfolder"`` puts each kind in
``pointcloud/``, ``labels/``, ``odom/``, ``gps/``.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from drogon.data.h3d import FrameLabels
from scenarios.atomic import atomic_write_text
from scenarios.zones import Zones
from sim.conventions import AgentClass, invert_se2, se2, transform_points, wrap_angle
from sim.ply import write_ply
from sim.tracks import Tracks

HID_CLASS_NAMES: dict[int, str] = {
    int(AgentClass.CAR): "Car",
    int(AgentClass.TRUCK): "Truck",
    int(AgentClass.BUS): "Bus",
    int(AgentClass.MOTORCYCLE): "Motorcyclist",
    int(AgentClass.BICYCLE): "Cyclist",
    int(AgentClass.PEDESTRIAN): "Pedestrian",
    int(AgentClass.OTHER_VEHICLE): "Other vehicle",
    int(AgentClass.ANIMAL): "Animals",
}
"""AgentClass -> HID/H3D label name."""

GPS_HEADER = (
    "timestamp,long_rel,lat_rel,in_height,tilt_roll,tilt_pitch,tilt_yaw,vel_x,vel_y,vel_z,"
    "std_dev_x,std_dev_y,std_dev_z,std_dev_roll,std_dev_pitch,std_dev_yaw,"
    "std_dev_vel_x,std_dev_vel_y,std_dev_vel_z,abs_lat,abs_long"
)
LAYOUTS = ("flat", "subfolder")
_SUB = {"pointcloud": "pointcloud", "labels": "labels", "odom": "odom", "gps": "gps"}


def _atomic_text(path: Path, text: str) -> None:
    """One exported text file, atomically; not fsynced (per-frame files, rebuilt by a rerun)."""
    atomic_write_text(path, text, fsync=False)


def format_labels(labels: FrameLabels) -> str:
    """The text of one ``labels_3d1_FFF.txt`` (``%.6f``, no header)."""
    lines = []
    write_zone = labels.has_zone
    for k, tid in enumerate(labels.track_ids):
        if "," in tid or not tid.strip():
            raise ValueError(f"track id {tid!r} cannot be written (empty or contains a comma)")
        cx, cy, cz, length, width, height, yaw = labels.box[k]
        row = [
            HID_CLASS_NAMES[int(labels.agent_class[k])],
            tid,
            "dynamic" if labels.dynamic[k] else "static",
            *(f"{v:.6f}" for v in (cx, cy, cz, length, width, height, yaw)),
        ]
        if write_zone:
            row.append(str(int(labels.zone[k])))
        lines.append(", ".join(row))
    return "\n".join(lines) + ("\n" if lines else "")


def write_frame(
    scenario_dir: str | Path,
    frame: int,
    points_sensor: np.ndarray | None,
    labels: FrameLabels | None,
    odom: np.ndarray | None,
    layout: str = "flat",
    timestamp_s: float | None = None,
    binary_ply: bool = True,
) -> None:
    """Write one frame's files (each part may be None to leave that file out).

    Args:
        scenario_dir: the ``scenario_NNN`` folder (created).
        frame: frame number (``FFF``, zero-padded to 3 digits).
        points_sensor: ``(N, 4)`` x, y, z, intensity in the sensor frame.
        labels: sensor-frame boxes.
        odom: ``(6,)`` x y z roll pitch yaw of the sensor in the world.
        layout: ``"flat"`` or ``"subfolder"``.
        timestamp_s: GPS timestamp (default ``0.1 * frame``); GPS is written with the odometry.
        binary_ply: binary (else ASCII) PLY.
    """
    if layout not in LAYOUTS:
        raise ValueError(f"unknown H3D layout {layout!r}; known: {list(LAYOUTS)}")
    root = Path(scenario_dir)

    def where(kind: str) -> Path:
        d = root / _SUB[kind] if layout == "subfolder" else root
        d.mkdir(parents=True, exist_ok=True)
        return d

    tag = f"{int(frame):03d}"
    if points_sensor is not None:
        p = np.asarray(points_sensor, np.float32).reshape(-1, 4)
        write_ply(
            where("pointcloud") / f"pointcloud1_{tag}.ply",
            {"x": p[:, 0], "y": p[:, 1], "z": p[:, 2], "radius": p[:, 3],
             "confidence": np.ones(len(p), np.float32)},
            binary=binary_ply,
        )  # fmt: skip
    if labels is not None:
        _atomic_text(where("labels") / f"labels_3d1_{tag}.txt", format_labels(labels))
    if odom is not None:
        o = np.asarray(odom, np.float64).reshape(6)
        _atomic_text(where("odom") / f"odom_{tag}.txt", " ".join(f"{v:.6f}" for v in o) + "\n")
        ts = 0.1 * int(frame) if timestamp_s is None else float(timestamp_s)
        row = ",".join([f"{ts:.3f}"] + ["0"] * 20)
        _atomic_text(where("gps") / f"gps_{tag}.csv", GPS_HEADER + "\n" + row + "\n")


def write_scenario(
    scenario_dir: str | Path,
    points_sensor: Sequence[np.ndarray | None],
    labels: Sequence[FrameLabels | None],
    odom: np.ndarray,
    odom_valid: np.ndarray | None = None,
    layout: str = "flat",
    first_frame: int = 0,
    zones: Zones | None = None,
    drivable_polygons: Sequence[np.ndarray] | None = None,
    binary_ply: bool = True,
) -> Path:
    """Write a whole scenario (frames ``first_frame ..``).

    Args:
        scenario_dir: output folder.
        points_sensor: per frame ``(N, 4)`` cloud or None.
        labels: per frame labels or None.
        odom: ``(T, 6)`` sensor poses.
        odom_valid: ``(T,)`` bool; frames without odometry get no odom/GPS file.
        layout: ``"flat"`` or ``"subfolder"``.
        first_frame: number of the first frame.
        zones: written as ``zones.json`` when given (world frame).
        drivable_polygons: world polygons written as ``drivable_polygons.json``.

    Returns:
        The scenario folder.
    """
    t_n = len(odom)
    if len(points_sensor) != t_n or len(labels) != t_n:
        raise ValueError(
            f"frames disagree: {len(points_sensor)} clouds, {len(labels)} label sets, {t_n} poses"
        )
    ok = np.ones(t_n, bool) if odom_valid is None else np.asarray(odom_valid, bool)
    root = Path(scenario_dir)
    root.mkdir(parents=True, exist_ok=True)
    for t in range(t_n):
        write_frame(
            root, first_frame + t, points_sensor[t], labels[t], odom[t] if ok[t] else None, layout,
            binary_ply=binary_ply,
        )  # fmt: skip
    if zones is not None:
        _atomic_text(root / "zones.json", json.dumps(zones.to_json()))
    if drivable_polygons is not None:
        polys = [np.asarray(p, np.float64).round(4).tolist() for p in drivable_polygons]
        _atomic_text(root / "drivable_polygons.json", json.dumps(polys))
    return root


def labels_from_tracks(
    tracks: Tracks,
    ego: int,
    sensor_height_m: float = 1.8,
    with_zone: bool = False,
    static_speed_mps: float | None = None,
) -> tuple[list[FrameLabels | None], np.ndarray, np.ndarray]:
    """Sensor-frame labels and odometry of one ego's drive, from world tracks.

    The sensor sits on the ego's roof centre, ``sensor_height_m`` above its box
    bottom, levelled (as :func:`sim.lidar.sensor_pose`); the ego itself is not
    labelled. Every other valid agent is a box; ``state`` is ``dynamic`` unless
    ``static_speed_mps`` is given and the agent never moves faster than it.

    Args:
        tracks: world tracks (box bottom z).
        ego: row of the sensor carrier.
        sensor_height_m: mount height above the ego's box bottom.
        with_zone: write the absolute ``tracks.zone`` as the 11th label column.
        static_speed_mps: threshold for ``static`` tracks (None: all dynamic).

    Returns:
        ``(labels, odom (T, 6), odom_valid (T,))``; labels are None where the ego is absent.
    """
    t_n = tracks.num_frames
    odom = np.zeros((t_n, 6))
    ok = tracks.valid[ego].copy()
    odom[:, 0:2] = tracks.xyz_m[ego, :, :2]
    odom[:, 2] = tracks.xyz_m[ego, :, 2] + sensor_height_m
    odom[:, 5] = tracks.yaw_rad[ego]
    odom[~ok] = 0.0
    static = np.zeros(tracks.num_agents, bool)
    if static_speed_mps is not None:
        vmax = np.where(tracks.valid, tracks.speed_mps, 0.0).max(axis=1)
        static = vmax < static_speed_mps
    out: list[FrameLabels | None] = []
    for t in range(t_n):
        if not ok[t]:
            out.append(None)
            continue
        rows = np.flatnonzero(tracks.valid[:, t] & (np.arange(tracks.num_agents) != ego))
        sensor_from_world = invert_se2(se2(odom[t, 0], odom[t, 1], odom[t, 5]))
        xy = transform_points(sensor_from_world, tracks.xyz_m[rows, t, :2])
        size = tracks.size_m[rows].astype(np.float64)
        cz = tracks.xyz_m[rows, t, 2] + 0.5 * size[:, 2] - odom[t, 2]
        yaw = wrap_angle(tracks.yaw_rad[rows, t].astype(np.float64) - odom[t, 5])
        box = np.column_stack([xy, cz, size, yaw])
        out.append(
            FrameLabels(
                tuple(str(tracks.agent_ids[r]) for r in rows),
                tracks.agent_class[rows].astype(np.int64),
                ~static[rows],
                box,
                tracks.zone[rows, t].astype(np.int64),
                has_zone=with_zone,
            )
        )
    return out, odom, ok
