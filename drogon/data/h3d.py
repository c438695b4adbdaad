"""HID / H3D driving scenarios: file layout, world tracks, report.

Layouts (see ``shared/FORMATS.md``), per scenario folder ``scenario_NNN/``,
per frame ``FFF`` (3 or more digits):

* flat (H3D): ``pointcloud1_FFF.ply``, ``labels_3d1_FFF.txt``, ``odom_FFF.txt``,
  ``gps_FFF.csv`` side by side;
* sub-folder (later releases): the same names under ``pointcloud/``,
  ``labels/``, ``odom/``, ``gps/`` (also accepted: ``pointclouds/``,
  ``lidar/``, ``label/``, ``odometry/``).

For each kind the first of its folders (scenario root first) that holds any
such file is used.

The per-frame files are parsed by :mod:`drogon.data.h3d_labels` (label
columns, the optional HID ``zone`` column, header and duplicate-id rules).

Policies (each counted in :class:`H3DReport`):

* a track id repeated within one frame: the **first** line is kept, later
  ones are dropped;
* a track that changes class: its most frequent class wins;
* a frame number missing for a kind (no file): that frame has no data of that
  kind; without odometry a frame's labels cannot be placed in the world and
  are dropped; tracks are simply invalid on frames they skip;
* any malformed line or file is a :class:`DataFormatError` naming
  ``file:line`` (nothing is guessed).

World from ego (FORMATS.md): ``xw = x cos(ye) - y sin(ye) + xe``,
``yw = x sin(ye) + y cos(ye) + ye_y``, ``yaw_w = yaw + ye``; heights add
``ze`` (roll and pitch are ignored). Frames are 10 Hz: ``t_s = 0.1 * (frame -
first frame)``. :class:`sim.tracks.Tracks` stores the box **bottom** height,
``cz - height / 2 + ze``.
"""

from __future__ import annotations

import logging
import re
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from drogon.data.errors import DataFormatError, DataNotFoundError
from drogon.data.h3d_labels import FrameLabels, parse_gps_text, parse_labels_text, parse_odom_text
from sim.conventions import DT_S, AgentClass, wrap_angle
from sim.tracks import Tracks

log = logging.getLogger(__name__)

KINDS: dict[str, tuple[str, str, tuple[str, ...]]] = {
    "pointcloud": ("pointcloud1_", ".ply", ("pointcloud", "pointclouds", "lidar")),
    "labels": ("labels_3d1_", ".txt", ("labels", "label")),
    "odom": ("odom_", ".txt", ("odom", "odometry")),
    "gps": ("gps_", ".csv", ("gps",)),
}
"""kind -> (file prefix, suffix, sub-folder names)."""

EGO_ID = "ego"
EGO_SIZE_M = (4.8, 1.9, 1.5)
"""Length, width, height given to the ego (the sensor car is not labelled), metres."""


# -- layout -------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ScenarioFiles:
    """What a scenario folder holds.

    Attributes:
        root: the scenario folder.
        layout: ``"flat"``, ``"subfolder"`` or ``"mixed"`` (kinds in both places).
        files: kind -> {frame number: path}.
        folders: kind -> the folder its files were taken from (None: none found).
    """

    root: Path
    layout: str
    files: dict[str, dict[int, Path]]
    folders: dict[str, Path | None]

    @property
    def name(self) -> str:
        return self.root.name

    def frame_range(self) -> tuple[int, int] | None:
        nums = [f for d in self.files.values() for f in d]
        return (min(nums), max(nums)) if nums else None


def scan_scenario(root: str | Path) -> ScenarioFiles:
    """Find every per-frame file of a scenario folder, in either layout.

    Raises:
        DataNotFoundError: no such folder, or no labels/odometry/point cloud found.
    """
    root = Path(root)
    if not root.is_dir():
        raise DataNotFoundError(f"H3D scenario folder not found: {root}")
    files: dict[str, dict[int, Path]] = {}
    folders: dict[str, Path | None] = {}
    where = set()
    for kind, (prefix, suffix, subs) in KINDS.items():
        pat = re.compile(rf"^{re.escape(prefix)}(\d+){re.escape(suffix)}$", re.IGNORECASE)
        files[kind], folders[kind] = {}, None
        for d in (root, *(root / s for s in subs)):
            if not d.is_dir():
                continue
            found = {}
            for p in d.iterdir():
                m = pat.match(p.name)
                if m and p.is_file():
                    n = int(m.group(1))
                    if n in found:
                        raise DataFormatError(
                            p, f"frame {n} given twice ({found[n].name} and {p.name})"
                        )
                    found[n] = p
            if found:
                files[kind], folders[kind] = dict(sorted(found.items())), d
                where.add("flat" if d == root else "subfolder")
                break
    if not any(files[k] for k in ("labels", "odom", "pointcloud")):
        raise DataNotFoundError(
            f"{root}: no H3D frames found (looked for labels_3d1_FFF.txt, odom_FFF.txt, "
            f"pointcloud1_FFF.ply in the folder and in labels/, odom/, pointcloud/)"
        )
    layout = where.pop() if len(where) == 1 else "mixed"
    return ScenarioFiles(root, layout, files, folders)


def find_scenarios(root: str | Path) -> list[Path]:
    """Scenario folders under ``root`` (``root`` itself if it is one).

    Sub-folders are scenarios when they hold H3D frames (named ``scenario_*`` or not).

    Raises:
        DataNotFoundError: nothing found.
    """
    root = Path(root)
    if not root.is_dir():
        raise DataNotFoundError(f"HID/H3D path not found: {root}")
    try:
        scan_scenario(root)
        return [root]
    except DataNotFoundError:
        pass
    out = []
    for d in sorted(p for p in root.iterdir() if p.is_dir()):
        try:
            scan_scenario(d)
        except DataNotFoundError:
            continue
        out.append(d)
    if not out:
        raise DataNotFoundError(
            f"{root}: no H3D scenario folders (scenario_NNN/ with frames) found"
        )
    return out


# -- tracks -------------------------------------------------------------------------------------


@dataclass
class H3DReport:
    """What a scenario folder held and what was missing or dropped.

    Attributes:
        scenario: folder name.
        layout: flat / subfolder / mixed.
        frame_range: first and last frame number seen (any kind).
        present: kind -> frames found.
        missing: kind -> frame numbers in the range without that kind's file.
        label_headers: label files whose header line was skipped.
        duplicate_ids: label lines dropped (track id repeated in a frame).
        class_changes: tracks whose class changed between frames.
        labels_without_odom: label files dropped for lack of odometry.
        tracks_by_class: class name -> number of tracks.
        has_zone_labels: whether labels carry the zone column.
        drivable: ``"mask"``, ``"polygons"`` or ``"none"``.
        zones: ``"labels"``, ``"zones.json"``, ``"derived"`` or ``"none"``.
        notes: other findings.
    """

    scenario: str
    layout: str
    frame_range: tuple[int, int] | None
    present: dict[str, int] = field(default_factory=dict)
    missing: dict[str, list[int]] = field(default_factory=dict)
    label_headers: int = 0
    duplicate_ids: int = 0
    class_changes: int = 0
    labels_without_odom: int = 0
    tracks_by_class: dict[str, int] = field(default_factory=dict)
    has_zone_labels: bool = False
    drivable: str = "none"
    zones: str = "none"
    notes: list[str] = field(default_factory=list)

    def lines(self) -> list[str]:
        """Human-readable report lines."""
        fr = f"{self.frame_range[0]:03d}..{self.frame_range[1]:03d}" if self.frame_range else "none"
        out = [f"{self.scenario} ({self.layout} layout), frames {fr}"]
        for kind in KINDS:
            miss = self.missing.get(kind, [])
            n = self.present.get(kind, 0)
            status = "OK" if not miss and n else ("MISSING" if n == 0 else f"{len(miss)} missing")
            tail = f": {_ranges(miss)}" if miss and n else ""
            out.append(f"  {kind:<10} {n:5d} files  {status}{tail}")
        if self.tracks_by_class:
            out.append(
                "  tracks     "
                + ", ".join(f"{k} {v}" for k, v in sorted(self.tracks_by_class.items()))
            )
        issues = [
            (self.label_headers, "label files with a header line (skipped)"),
            (self.duplicate_ids, "duplicate track ids in a frame (first kept)"),
            (self.class_changes, "tracks that change class (majority kept)"),
            (self.labels_without_odom, "label files without odometry (dropped)"),
        ]
        out += [f"  {n} {what}" for n, what in issues if n]
        out.append(f"  drivable   {self.drivable}")
        out.append(
            f"  zones      {self.zones}{'' if self.has_zone_labels else ' (no zone column in labels)'}"
        )
        out += [f"  note: {n}" for n in self.notes]
        return out


def _ranges(nums: list[int]) -> str:
    if not nums:
        return ""
    out, start, prev = [], nums[0], nums[0]
    for n in nums[1:] + [None]:  # type: ignore[list-item]
        if n is not None and n == prev + 1:
            prev = n
            continue
        out.append(f"{start}" if start == prev else f"{start}-{prev}")
        if n is not None:
            start = prev = n
    return ", ".join(out[:12]) + (" ..." if len(out) > 12 else "")


@dataclass(frozen=True)
class H3DScenario:
    """One scenario read into world tracks.

    Attributes:
        files: the scenario's files.
        frames: ``(T,)`` int64 frame numbers of the time base (first..last, gaps included).
        odom: ``(T, 6)`` float64 ego ``x y z roll pitch yaw`` (zeros where missing).
        odom_valid: ``(T,)`` bool.
        labels: per time index, the frame's labels (None where missing or unusable).
        tracks: world tracks; row 0 is the ego (``agent_ids[0] == "ego"``).
        label_zone: ``(A, T)`` int8 zone column of the labels (-1 where absent).
        report: findings.
    """

    files: ScenarioFiles
    frames: np.ndarray
    odom: np.ndarray
    odom_valid: np.ndarray
    labels: tuple[FrameLabels | None, ...]
    tracks: Tracks
    label_zone: np.ndarray
    report: H3DReport

    @property
    def name(self) -> str:
        return self.files.name

    def world_from_sensor(self, t: int) -> np.ndarray:
        """``(3, 3)`` planar pose of the sensor at time index ``t`` (FORMATS.md transform)."""
        x, y, _, _, _, yaw = self.odom[t]
        c, s = np.cos(yaw), np.sin(yaw)
        return np.array([[c, -s, x], [s, c, y], [0.0, 0.0, 1.0]])

    def cloud_path(self, t: int) -> Path | None:
        return self.files.files["pointcloud"].get(int(self.frames[t]))


def sensor_to_world(box: np.ndarray, odom: np.ndarray) -> np.ndarray:
    """Boxes ``(K, 7)`` (cx, cy, cz, l, w, h, yaw) from the sensor frame to the world.

    Uses FORMATS.md's transform; ``cz`` gains the odometry ``z``.
    """
    box = np.asarray(box, np.float64)
    xe, ye_y, ze, _, _, ye = odom
    c, s = np.cos(ye), np.sin(ye)
    out = box.copy()
    out[:, 0] = box[:, 0] * c - box[:, 1] * s + xe
    out[:, 1] = box[:, 0] * s + box[:, 1] * c + ye_y
    out[:, 2] = box[:, 2] + ze
    out[:, 6] = wrap_angle(box[:, 6] + ye)
    return out


def read_scenario(root: str | Path) -> H3DScenario:
    """Read a scenario folder's labels and odometry into world tracks.

    Zones are not assigned here (``tracks.zone`` holds the label column where
    present, else -1); :func:`drogon.data.h3d_samples.assign_zones` fills them.

    Raises:
        DataNotFoundError: see :func:`scan_scenario`; or no frame with odometry.
        DataFormatError: a malformed label, odometry or GPS file.
    """
    files = scan_scenario(root)
    rng = files.frame_range()
    assert rng is not None
    frames = np.arange(rng[0], rng[1] + 1, dtype=np.int64)
    t_n = frames.size
    report = H3DReport(files.name, files.layout, rng)
    all_frames = set(frames.tolist())
    for kind in KINDS:
        have = files.files[kind]
        report.present[kind] = len(have)
        report.missing[kind] = sorted(all_frames - set(have)) if have else []
    for n, p in files.files["gps"].items():
        parse_gps_text(p.read_text(), p)  # validated; positions come from odometry
        del n
    odom = np.zeros((t_n, 6))
    odom_valid = np.zeros(t_n, bool)
    for n, p in files.files["odom"].items():
        odom[n - rng[0]] = parse_odom_text(p.read_text(), p)
        odom_valid[n - rng[0]] = True
    if not odom_valid.any():
        raise DataNotFoundError(
            f"{files.root}: no odometry files (odom_FFF.txt); cannot place tracks"
        )
    labels: list[FrameLabels | None] = [None] * t_n
    has_zone = False
    for n, p in files.files["labels"].items():
        lab = parse_labels_text(p.read_text(), p)
        report.label_headers += int(lab.header_skipped)
        report.duplicate_ids += lab.duplicates
        has_zone |= lab.has_zone
        if not odom_valid[n - rng[0]]:
            report.labels_without_odom += 1
            continue
        labels[n - rng[0]] = lab
    report.has_zone_labels = has_zone
    tracks, label_zone, class_changes = _build_tracks(frames, odom, odom_valid, labels)
    report.class_changes = class_changes
    names = {int(c): c.name.lower() for c in AgentClass}
    report.tracks_by_class = dict(Counter(names[int(c)] for c in tracks.agent_class[1:]))
    return H3DScenario(files, frames, odom, odom_valid, tuple(labels), tracks, label_zone, report)


def _build_tracks(
    frames: np.ndarray, odom: np.ndarray, odom_valid: np.ndarray, labels: list[FrameLabels | None]
) -> tuple[Tracks, np.ndarray, int]:
    t_n = frames.size
    order: dict[str, int] = {}
    for lab in labels:
        if lab is not None:
            for tid in lab.track_ids:
                order.setdefault(tid, len(order))
    a_n = 1 + len(order)
    xyz = np.zeros((a_n, t_n, 3), np.float32)
    yaw = np.zeros((a_n, t_n), np.float32)
    valid = np.zeros((a_n, t_n), bool)
    zone = np.full((a_n, t_n), -1, np.int8)
    sizes: list[list[np.ndarray]] = [[] for _ in range(a_n)]
    classes: list[Counter] = [Counter() for _ in range(a_n)]
    # Ego from odometry.
    xyz[0, :, 0], xyz[0, :, 1] = odom[:, 0], odom[:, 1]
    xyz[0, :, 2] = odom[:, 2]
    yaw[0] = wrap_angle(odom[:, 5])
    valid[0] = odom_valid
    for t, lab in enumerate(labels):
        if lab is None or not lab.track_ids:
            continue
        rows = np.array([1 + order[tid] for tid in lab.track_ids])
        w = sensor_to_world(lab.box, odom[t])
        xyz[rows, t, 0], xyz[rows, t, 1] = w[:, 0], w[:, 1]
        xyz[rows, t, 2] = w[:, 2] - 0.5 * w[:, 5]
        yaw[rows, t] = w[:, 6]
        valid[rows, t] = True
        zone[rows, t] = lab.zone
        for r, b, c in zip(rows, lab.box, lab.agent_class, strict=True):
            sizes[r].append(b[3:6])
            classes[r][int(c)] += 1
    size = np.zeros((a_n, 3), np.float32)
    size[0] = EGO_SIZE_M
    agent_class = np.zeros(a_n, np.int8)
    agent_class[0] = int(AgentClass.CAR)
    changes = 0
    for r in range(1, a_n):
        size[r] = np.median(np.stack(sizes[r]), axis=0)
        agent_class[r] = classes[r].most_common(1)[0][0]
        changes += int(len(classes[r]) > 1)
    speed = _speeds(xyz[..., :2].astype(np.float64), valid, DT_S)
    tracks = Tracks(
        agent_ids=(EGO_ID, *order.keys()),
        agent_class=agent_class,
        t_s=(frames - frames[0]).astype(np.float64) * DT_S,
        xyz_m=xyz,
        yaw_rad=yaw,
        size_m=size,
        speed_mps=speed,
        zone=zone.copy(),
        dest_zone=np.full(a_n, -1, np.int8),
        valid=valid,
        is_ego=np.arange(a_n) == 0,
    )
    return tracks, zone, changes


def _speeds(xy: np.ndarray, valid: np.ndarray, dt_s: float) -> np.ndarray:
    """Speed from neighbouring valid frames (forward difference, backward at a track's end)."""
    d = np.linalg.norm(np.diff(xy, axis=1), axis=-1) / dt_s  # (A, T-1)
    pair = valid[:, 1:] & valid[:, :-1]
    fwd = np.where(pair, d, np.nan)
    out = np.full(valid.shape, np.nan)
    out[:, :-1] = fwd
    back = np.full(valid.shape, np.nan)
    back[:, 1:] = fwd
    out = np.where(np.isnan(out), back, out)
    return np.where(valid & ~np.isnan(out), out, 0.0).astype(np.float32)


__all__ = [
    "KINDS", "EGO_ID", "EGO_SIZE_M", "FrameLabels", "parse_labels_text", "parse_odom_text",
    "parse_gps_text", "ScenarioFiles", "scan_scenario", "find_scenarios", "H3DReport",
    "H3DScenario", "sensor_to_world", "read_scenario",
]  # fmt: skip
