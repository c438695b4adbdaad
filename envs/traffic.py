"""The other agents as the env sees them: per-step frames and a short history.

:class:`AgentFrame` is one step's agents (the ego excluded) as arrays;
:class:`History` keeps the last few frames so predictors can read agent pasts.
World frame, SI units.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from operator import itemgetter

import numpy as np

from sim.conventions import AgentClass
from sim.runner import AgentStatic, FrameState

VULNERABLE = (int(AgentClass.PEDESTRIAN), int(AgentClass.BICYCLE))


@dataclass(frozen=True)
class AgentFrame:
    """Agents other than the ego at one step.

    Attributes:
        time_s: simulation time.
        ids: ``(A,)`` SUMO ids.
        xy_m: ``(A, 2)`` float64 box centres.
        yaw_rad, speed_mps: ``(A,)`` float64.
        length_m, width_m, height_m: ``(A,)`` float64.
        agent_class: ``(A,)`` int64 :class:`sim.conventions.AgentClass`.
        road_ids: ``(A,)`` current edge ids.
    """

    time_s: float
    ids: tuple[str, ...]
    xy_m: np.ndarray
    yaw_rad: np.ndarray
    speed_mps: np.ndarray
    length_m: np.ndarray
    width_m: np.ndarray
    height_m: np.ndarray
    agent_class: np.ndarray
    road_ids: tuple[str, ...]

    @property
    def velocity_mps(self) -> np.ndarray:
        """``(A, 2)`` velocity along the heading."""
        return self.speed_mps[:, None] * np.stack([np.cos(self.yaw_rad), np.sin(self.yaw_rad)], -1)


def _picker(idx: list[int], n_all: int):
    """A function taking the items ``idx`` of an ``n_all``-tuple as a tuple, in one
    call (None when ``idx`` is every item, in order)."""
    if idx == list(range(n_all)):
        return None
    if len(idx) > 1:
        return itemgetter(*idx)
    if idx:
        i = idx[0]
        return lambda row: (row[i],)
    return lambda row: ()


class AgentBook:
    """Constants of every agent seen in the episode (size, class), by id."""

    def __init__(self) -> None:
        self.static: dict[str, AgentStatic] = {}
        self._rows_key: tuple | None = None
        self._rows_val: tuple = ()

    def update(self, frame: FrameState) -> None:
        for st in frame.departed:
            self.static[st.agent_id] = st
            self._rows_key = None

    def _rows(self, ids_all: tuple[str, ...], exclude: str) -> tuple:
        """Rows of ``ids_all`` kept (known, not ``exclude``), their ids, sizes and
        classes; kept while the ids and the book are unchanged."""
        key = (ids_all, exclude, len(self.static))
        if key != self._rows_key:
            idx = [i for i, v in enumerate(ids_all) if v != exclude and v in self.static]
            ids = tuple(ids_all[i] for i in idx)
            size = np.array([self.static[v].size_m for v in ids], np.float64).reshape(-1, 3)
            cls = np.array([self.static[v].agent_class for v in ids], np.int64)
            for a in (size, cls):
                a.setflags(write=False)  # shared by the frames of these ids
            self._rows_key = key
            self._rows_val = (np.array(idx, np.int64), ids, size, cls, _picker(idx, len(ids_all)))
        return self._rows_val

    def frame(self, f: FrameState, exclude: str) -> AgentFrame:
        """The agents of ``f`` except ``exclude`` (the ego)."""
        idx, ids, size, cls, pick = self._rows(f.ids, exclude)
        n = len(ids)
        return AgentFrame(
            time_s=f.time_s,
            ids=ids,
            xy_m=f.xyz_m[idx, :2] if n else np.zeros((0, 2)),
            yaw_rad=f.yaw_rad[idx] if n else np.zeros(0),
            speed_mps=f.speed_mps[idx] if n else np.zeros(0),
            length_m=size[:, 0],
            width_m=size[:, 1],
            height_m=size[:, 2],
            agent_class=cls,
            road_ids=f.road_ids if pick is None else pick(f.road_ids),
        )


class History:
    """The last ``max_frames`` agent frames and ego poses (oldest first)."""

    def __init__(self, max_frames: int) -> None:
        self.max_frames = max_frames
        self.frames: deque[AgentFrame] = deque(maxlen=max_frames)
        self.ego: deque[tuple[float, float, float, float] | None] = deque(maxlen=max_frames)

    def clear(self) -> None:
        self.frames.clear()
        self.ego.clear()

    def push(self, frame: AgentFrame, ego_pose: tuple[float, float, float, float] | None) -> None:
        """Add a frame; ``ego_pose`` is (x, y, yaw, speed) or None before the ego exists."""
        self.frames.append(frame)
        self.ego.append(ego_pose)

    def tracks(self, ids: list[str], tau: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Past centres of ``ids`` over the last ``tau`` frames.

        Returns:
            ``xy_m`` ``(N, tau, 2)`` float64 world frame (0 where invalid),
            ``yaw_rad`` ``(N, tau)`` float64, ``valid`` ``(N, tau)`` bool. The last
            column is the newest frame; frames older than the history are invalid.
        """
        n = len(ids)
        xy = np.zeros((n, tau, 2))
        yaw = np.zeros((n, tau))
        valid = np.zeros((n, tau), bool)
        frames = list(self.frames)[-tau:]
        off = tau - len(frames)
        row = {v: i for i, v in enumerate(ids)}
        for j, fr in enumerate(frames):
            pairs = [(i, k) for k, v in enumerate(fr.ids) if (i := row.get(v)) is not None]
            if pairs:
                ii = np.fromiter((i for i, _ in pairs), np.int64, len(pairs))
                kk = np.fromiter((k for _, k in pairs), np.int64, len(pairs))
                xy[ii, off + j] = fr.xy_m[kk]
                yaw[ii, off + j] = fr.yaw_rad[kk]
                valid[ii, off + j] = True
        return xy, yaw, valid

    def ego_track(self, tau: int) -> tuple[np.ndarray, np.ndarray]:
        """``(tau, 4)`` ego (x, y, yaw, speed) and ``(tau,)`` valid over the last frames."""
        out = np.zeros((tau, 4))
        valid = np.zeros(tau, bool)
        poses = list(self.ego)[-tau:]
        off = tau - len(poses)
        for j, p in enumerate(poses):
            if p is not None:
                out[off + j] = p
                valid[off + j] = True
        return out, valid
