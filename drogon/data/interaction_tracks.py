"""INTERACTION / INTERPRET track CSVs -> :class:`sim.tracks.Tracks`.

Header ``track_id, frame_id, timestamp_ms, agent_type, x, y, vx, vy, psi_rad,
length, width`` (pedestrian files stop after ``vy``; INTERPRET files put
``case_id`` first and every case is its own scene). Columns are found by
header name, so order and extra columns do not matter. 10 Hz (``frame_id``),
metres in the map frame. ``agent_type`` is matched case-insensitively against
:data:`AGENT_TYPES` (``pedestrian/bicycle`` becomes a pedestrian). Without
``psi_rad`` the yaw follows the velocity (kept while slower than
``MIN_HEADING_SPEED_MPS``); without ``length``/``width`` the class's
:data:`DEFAULT_SIZE_M` is used; heights are :data:`CLASS_HEIGHT_M`. Malformed
rows, a track given twice in one frame, or a missing column are a
:class:`DataFormatError` with ``file:line``.
"""

from __future__ import annotations

import csv
import io
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from drogon.data.errors import DataFormatError, DataNotFoundError
from sim.conventions import DT_S, AgentClass, wrap_angle
from sim.tracks import Tracks

AGENT_TYPES: dict[str, AgentClass] = {
    "car": AgentClass.CAR,
    "truck": AgentClass.TRUCK,
    "bus": AgentClass.BUS,
    "motorcycle": AgentClass.MOTORCYCLE,
    "bicycle": AgentClass.BICYCLE,
    "pedestrian": AgentClass.PEDESTRIAN,
    "pedestrian/bicycle": AgentClass.PEDESTRIAN,
}
CLASS_HEIGHT_M: dict[int, float] = {
    int(AgentClass.CAR): 1.5,
    int(AgentClass.TRUCK): 3.0,
    int(AgentClass.BUS): 3.2,
    int(AgentClass.MOTORCYCLE): 1.4,
    int(AgentClass.BICYCLE): 1.7,
    int(AgentClass.PEDESTRIAN): 1.7,
    int(AgentClass.OTHER_VEHICLE): 2.0,
    int(AgentClass.ANIMAL): 0.8,
}
DEFAULT_SIZE_M: dict[int, tuple[float, float]] = {
    int(AgentClass.PEDESTRIAN): (0.6, 0.6),
    int(AgentClass.BICYCLE): (1.8, 0.6),
    int(AgentClass.CAR): (4.5, 1.8),
}
MIN_HEADING_SPEED_MPS = 0.3
REQUIRED_COLUMNS = ("track_id", "frame_id", "x", "y")


@dataclass(frozen=True)
class TrackRows:
    """Parsed rows of one scene (one case, or one recording): columns as arrays."""

    source: str
    case_id: str | None
    track_id: list[str]
    frame: np.ndarray
    agent_class: np.ndarray
    x: np.ndarray
    y: np.ndarray
    vx: np.ndarray
    vy: np.ndarray
    yaw: np.ndarray  # NaN where not given
    length: np.ndarray  # NaN where not given
    width: np.ndarray


def read_tracks_csv(path: str | Path, id_prefix: str = "") -> list[TrackRows]:
    """Parse one INTERACTION/INTERPRET CSV into per-scene rows (one per ``case_id``).

    Raises:
        DataNotFoundError: no such file.
        DataFormatError: no header, a missing required column, a bad value,
            an unknown agent type, or a track repeated within a frame.
    """
    path = Path(path)
    if not path.is_file():
        raise DataNotFoundError(f"INTERACTION track file not found: {path}")
    try:
        text = path.read_bytes().decode("utf-8")
    except UnicodeDecodeError as e:
        raise DataFormatError(path, f"not UTF-8 text: {e}") from None
    with io.StringIO(text, newline="") as f:
        reader = csv.reader(f)
        try:
            header = [h.strip().lower() for h in next(reader)]
        except StopIteration:
            raise DataFormatError(path, "empty file (expected a header line)") from None
        missing = [c for c in REQUIRED_COLUMNS if c not in header]
        if missing:
            raise DataFormatError(
                path, f"header lacks column(s) {missing}; got {header} (expected e.g. "
                "'track_id,frame_id,timestamp_ms,agent_type,x,y,vx,vy,psi_rad,length,width')", 1
            )  # fmt: skip
        col = {h: i for i, h in enumerate(header)}
        cases: dict[str | None, dict[str, list]] = {}
        seen: dict[tuple, int] = {}
        for line_no, row in enumerate(reader, start=2):
            if not row or all(not c.strip() for c in row):
                continue
            if len(row) != len(header):
                raise DataFormatError(
                    path, f"expected {len(header)} fields, got {len(row)}: {row!r:.100}", line_no
                )
            cell = [c.strip() for c in row]

            def num(name: str, required: bool = True, _cell=cell, _ln=line_no) -> float:
                if name not in col or _cell[col[name]] == "":
                    if required:
                        raise DataFormatError(path, f"empty {name}", _ln)
                    return float("nan")
                try:
                    v = float(_cell[col[name]])
                except ValueError:
                    raise DataFormatError(
                        path, f"{name} is not a number: {_cell[col[name]]!r}", _ln
                    ) from None
                if not np.isfinite(v):
                    raise DataFormatError(path, f"{name} is not finite: {v}", _ln)
                return v

            case = cell[col["case_id"]] if "case_id" in col else None
            if case is not None:
                case = str(int(num("case_id"))) if re.fullmatch(r"[0-9.]+", case) else case
            tid = cell[col["track_id"]]
            if not tid:
                raise DataFormatError(path, "empty track_id", line_no)
            if id_prefix and not tid.upper().startswith(id_prefix):
                tid = id_prefix + tid
            frame_f = num("frame_id")
            if frame_f != int(frame_f):
                raise DataFormatError(path, f"frame_id must be an integer, got {frame_f}", line_no)
            frame = int(frame_f)
            key = (case, tid, frame)
            if key in seen:
                raise DataFormatError(
                    path,
                    f"track {tid} given twice in frame {frame} (first at line {seen[key]})",
                    line_no,
                )
            seen[key] = line_no
            atype = cell[col["agent_type"]].lower() if "agent_type" in col else "car"
            if atype not in AGENT_TYPES:
                raise DataFormatError(
                    path, f"unknown agent_type {atype!r}; known: {sorted(AGENT_TYPES)}", line_no
                )
            d = cases.setdefault(
                case, {k: [] for k in ("tid", "f", "c", "x", "y", "vx", "vy", "yaw", "l", "w")}
            )
            d["tid"].append(tid)
            d["f"].append(frame)
            d["c"].append(int(AGENT_TYPES[atype]))
            d["x"].append(num("x"))
            d["y"].append(num("y"))
            d["vx"].append(num("vx", required=False))
            d["vy"].append(num("vy", required=False))
            d["yaw"].append(num("psi_rad", required=False))
            d["l"].append(num("length", required=False))
            d["w"].append(num("width", required=False))
    out = []
    for case, d in cases.items():
        a = {k: np.asarray(v, np.float64) for k, v in d.items() if k not in ("tid",)}
        out.append(
            TrackRows(
                str(path), case, d["tid"], a["f"].astype(np.int64), a["c"].astype(np.int64),
                a["x"], a["y"], a["vx"], a["vy"], a["yaw"], a["l"], a["w"],
            )
        )  # fmt: skip
    return out


def tracks_from_rows(rows: Sequence[TrackRows]) -> Tracks:
    """Merge parsed rows (e.g. a recording's vehicle and pedestrian files) into world tracks."""
    frames = np.concatenate([r.frame for r in rows])
    f0, f1 = int(frames.min()), int(frames.max())
    t_n = f1 - f0 + 1
    ids: dict[str, int] = {}
    for r in rows:
        for t in r.track_id:
            ids.setdefault(t, len(ids))
    a_n = len(ids)
    xy = np.zeros((a_n, t_n, 2))
    vel = np.zeros((a_n, t_n, 2))
    yaw = np.full((a_n, t_n), np.nan)
    valid = np.zeros((a_n, t_n), bool)
    cls = np.zeros(a_n, np.int8)
    length = np.full(a_n, np.nan)
    width = np.full(a_n, np.nan)
    for r in rows:
        arow = np.array([ids[t] for t in r.track_id])
        ti = r.frame - f0
        xy[arow, ti] = np.column_stack([r.x, r.y])
        vel[arow, ti] = np.nan_to_num(np.column_stack([r.vx, r.vy]))
        yaw[arow, ti] = r.yaw
        valid[arow, ti] = True
        cls[arow] = r.agent_class
        ok = np.isfinite(r.length)
        length[arow[ok]] = r.length[ok]
        ok = np.isfinite(r.width)
        width[arow[ok]] = r.width[ok]
    speed = np.hypot(vel[..., 0], vel[..., 1])
    # Yaw from velocity where not given; carried while slow.
    for a in range(a_n):
        if np.isfinite(yaw[a][valid[a]]).all():
            continue
        last = 0.0
        for t in np.flatnonzero(valid[a]):
            if np.isfinite(yaw[a, t]):
                last = yaw[a, t]
            elif speed[a, t] >= MIN_HEADING_SPEED_MPS:
                last = float(np.arctan2(vel[a, t, 1], vel[a, t, 0]))
            yaw[a, t] = last
    size = np.zeros((a_n, 3), np.float32)
    for a in range(a_n):
        dl, dw = DEFAULT_SIZE_M.get(int(cls[a]), DEFAULT_SIZE_M[int(AgentClass.CAR)])
        size[a] = (
            length[a] if np.isfinite(length[a]) else dl,
            width[a] if np.isfinite(width[a]) else dw,
            CLASS_HEIGHT_M[int(cls[a])],
        )
    xyz = np.concatenate([xy, np.zeros((a_n, t_n, 1))], axis=-1)
    return Tracks(
        agent_ids=tuple(ids),
        agent_class=cls,
        t_s=np.arange(t_n) * DT_S,
        xyz_m=np.where(valid[..., None], xyz, 0).astype(np.float32),
        yaw_rad=np.where(valid, wrap_angle(np.nan_to_num(yaw)), 0).astype(np.float32),
        size_m=size,
        speed_mps=np.where(valid, speed, 0).astype(np.float32),
        zone=np.full((a_n, t_n), -1, np.int8),
        dest_zone=np.full(a_n, -1, np.int8),
        valid=valid,
        is_ego=np.zeros(a_n, bool),
    )
