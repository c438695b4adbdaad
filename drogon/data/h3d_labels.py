"""HID / H3D per-frame text files: labels, odometry, GPS.

Labels (``labels_3d1_FFF.txt``): comma-separated, one object a line,
``class, track_id, state, cx, cy, cz, length, width, height, yaw_rad`` in the
sensor frame (x forward, y left, z up; ``cz`` the box centre), plus an
optional 11th column ``zone`` (HID's zone label: the absolute zone the agent
is in at that frame, 0 = middle, 1..4 clockwise, -1 unknown). Class names
match case-insensitively (:func:`sim.conventions.class_from_hid_name`);
``state`` is ``static`` or ``dynamic`` (any case). A header line is tolerated
as the first non-empty line only (recognised by a non-numeric ``cx``); a track
id repeated within one frame keeps its **first** line (later ones are counted
in ``FrameLabels.duplicates`` and dropped). Any other deviation is a
:class:`DataFormatError` naming ``file:line``.

Odometry (``odom_FFF.txt``): one line ``x y z roll pitch yaw`` (spaces or
commas), a header line tolerated. GPS (``gps_FFF.csv``): a header line, then
rows of 21 numbers.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from drogon.data.errors import DataFormatError
from sim.conventions import class_from_hid_name

log = logging.getLogger(__name__)

GPS_COLUMNS = 21
LABEL_COLUMNS = 10
_STATES = {"static": False, "dynamic": True}


@dataclass(frozen=True)
class FrameLabels:
    """The objects of one label file, sensor frame.

    Attributes:
        track_ids: ``K`` track ids (strings, as written).
        agent_class: ``(K,)`` int64 :class:`AgentClass`.
        dynamic: ``(K,)`` bool, state ``dynamic``.
        box: ``(K, 7)`` float64 ``cx, cy, cz, length, width, height, yaw_rad``.
        zone: ``(K,)`` int64 zone label (-1 where the column is absent).
        has_zone: whether the file carries the zone column.
        duplicates: lines dropped because their track id repeated in the frame.
        header_skipped: whether a header line was skipped.
    """

    track_ids: tuple[str, ...]
    agent_class: np.ndarray
    dynamic: np.ndarray
    box: np.ndarray
    zone: np.ndarray
    has_zone: bool = False
    duplicates: int = 0
    header_skipped: bool = False

    @staticmethod
    def empty() -> FrameLabels:
        return FrameLabels(
            (), np.zeros(0, np.int64), np.zeros(0, bool), np.zeros((0, 7)), np.zeros(0, np.int64)
        )


def _is_float(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True


def parse_labels_text(text: str, path: str | Path = "<labels>") -> FrameLabels:
    """Parse one ``labels_3d1_FFF.txt`` (see module docstring).

    Raises:
        DataFormatError: wrong column count, unknown class or state, a
            non-numeric or non-finite value, a non-positive box size, a zone
            outside -1..4, a header anywhere but the first line.
    """
    ids: list[str] = []
    cls: list[int] = []
    dyn: list[bool] = []
    boxes: list[list[float]] = []
    zones: list[int] = []
    seen: set[str] = set()
    dup = 0
    header = False
    has_zone: bool | None = None
    first = True
    for line_no, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line:
            continue
        parts = [p.strip() for p in line.split(",")]
        looks_header = (
            len(parts) >= 4 and not _is_float(parts[3]) and any(c.isalpha() for c in parts[3])
        )
        if first:
            first = False
            if looks_header:
                header = True
                continue
        elif looks_header:
            raise DataFormatError(
                path,
                f"non-numeric cx {parts[3]!r}: a header is only accepted as the first line",
                line_no,
            )
        if len(parts) not in (LABEL_COLUMNS, LABEL_COLUMNS + 1):
            raise DataFormatError(
                path,
                f"expected {LABEL_COLUMNS} comma-separated columns 'class, track_id, state, cx, cy, "
                f"cz, length, width, height, yaw_rad' (+ optional zone), got {len(parts)}: {line!r}",
                line_no,
            )
        row_zone = len(parts) == LABEL_COLUMNS + 1
        if has_zone is None:
            has_zone = row_zone
        elif has_zone != row_zone:
            raise DataFormatError(path, "some lines have the zone column and some do not", line_no)
        try:
            c = int(class_from_hid_name(parts[0]))
        except ValueError as e:
            raise DataFormatError(path, str(e), line_no) from None
        state = parts[2].lower()
        if state not in _STATES:
            raise DataFormatError(
                path, f"state must be 'static' or 'dynamic', got {parts[2]!r}", line_no
            )
        try:
            vals = [float(v) for v in parts[3:10]]
        except ValueError:
            raise DataFormatError(path, f"non-numeric box value in {line!r}", line_no) from None
        if not np.all(np.isfinite(vals)):
            raise DataFormatError(path, f"non-finite box value in {line!r}", line_no)
        if min(vals[3:6]) <= 0:
            raise DataFormatError(path, f"box size must be > 0, got {vals[3:6]}", line_no)
        z = -1
        if row_zone:
            zf = float(parts[10]) if _is_float(parts[10]) else float("nan")
            if not np.isfinite(zf) or zf != int(zf):
                raise DataFormatError(path, f"zone must be an integer, got {parts[10]!r}", line_no)
            z = int(float(parts[10]))
            if not -1 <= z <= 4:
                raise DataFormatError(path, f"zone must be in -1..4, got {z}", line_no)
        tid = parts[1]
        if not tid:
            raise DataFormatError(path, "empty track_id", line_no)
        if tid in seen:
            dup += 1
            log.debug("%s:%d: track %s repeated in the frame, kept the first", path, line_no, tid)
            continue
        seen.add(tid)
        ids.append(tid)
        cls.append(c)
        dyn.append(_STATES[state])
        boxes.append(vals)
        zones.append(z)
    return FrameLabels(
        tuple(ids),
        np.asarray(cls, np.int64),
        np.asarray(dyn, bool),
        np.asarray(boxes, np.float64).reshape(-1, 7),
        np.asarray(zones, np.int64),
        bool(has_zone),
        dup,
        header,
    )


def parse_odom_text(text: str, path: str | Path = "<odom>") -> np.ndarray:
    """Parse one ``odom_FFF.txt``: ``x y z roll pitch yaw`` (spaces or commas).

    A non-numeric first line is skipped as a header; exactly one data line is expected.

    Returns:
        ``(6,)`` float64.

    Raises:
        DataFormatError: no data line, more than one, or not 6 finite numbers.
    """
    rows = []
    first = True
    for line_no, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line:
            continue
        parts = line.replace(",", " ").split()
        numeric = all(_is_float(p) for p in parts)
        if first and not numeric:
            first = False
            continue
        first = False
        if len(parts) != 6 or not numeric:
            raise DataFormatError(
                path, f"expected 6 numbers 'x y z roll pitch yaw', got {line!r}", line_no
            )
        vals = np.asarray([float(p) for p in parts])
        if not np.all(np.isfinite(vals)):
            raise DataFormatError(path, f"non-finite odometry {line!r}", line_no)
        rows.append((line_no, vals))
    if not rows:
        raise DataFormatError(path, "no odometry line 'x y z roll pitch yaw'")
    if len(rows) > 1:
        raise DataFormatError(
            path, "more than one odometry line (one pose per frame expected)", rows[1][0]
        )
    return rows[0][1]


def parse_gps_text(text: str, path: str | Path = "<gps>") -> np.ndarray:
    """Parse one ``gps_FFF.csv``: a header line, then rows of 21 comma-separated numbers.

    Returns:
        ``(R, 21)`` float64.

    Raises:
        DataFormatError: no header, or a row without 21 numbers.
    """
    lines = [(i, ln.strip()) for i, ln in enumerate(text.splitlines(), start=1) if ln.strip()]
    if not lines:
        raise DataFormatError(path, "empty GPS file (expected a header line and data rows)")
    head_no, head = lines[0]
    if all(_is_float(p) for p in head.split(",")):
        raise DataFormatError(path, "missing header line (the first line is numeric)", head_no)
    rows = []
    for line_no, line in lines[1:]:
        parts = line.split(",")
        if len(parts) != GPS_COLUMNS or not all(_is_float(p) for p in parts):
            raise DataFormatError(
                path, f"expected {GPS_COLUMNS} numbers, got {len(parts)} fields", line_no
            )
        rows.append([float(p) for p in parts])
    return np.asarray(rows, np.float64).reshape(-1, GPS_COLUMNS)
