"""Sample windows: which ego, which frames, which target agents, and their labels.

A window covers ``tau`` past frames ``t0-tau+1 .. t0`` and ``delta`` future frames
``t0+1 .. t0+delta`` of one ego. Everything is expressed in the ego's local frame
at ``t0-tau+1`` (the paper's preprocessing). Pure numpy; rendering the BEV
frames of a window is :mod:`sim.samples`' job.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from scenarios.zones import Zones
from sim.conventions import AgentClass, BevGrid, invert_se2, se2, transform_points
from sim.tracks import Tracks

VEHICLE_CLASSES: tuple[int, ...] = (
    int(AgentClass.CAR),
    int(AgentClass.TRUCK),
    int(AgentClass.BUS),
    int(AgentClass.MOTORCYCLE),
    int(AgentClass.BICYCLE),
    int(AgentClass.OTHER_VEHICLE),
)


@dataclass(frozen=True)
class WindowConfig:
    """Sample windowing.

    Attributes:
        tau: past frames (BEV images and past trajectory), 10 Hz.
        delta: future frames to predict, 10 Hz (40 = 4 s, the paper's longest horizon).
        stride: frames between the starts of consecutive windows of one ego.
        grid: the BEV grid (160 x 160 at 0.5 m, as the paper).
        target_classes: classes whose agents become prediction targets.
        min_past_frames: a target needs at least this many valid past frames,
            including t0.
        max_agents: at most this many targets per window (nearest to the ego first).
    """

    tau: int = 10
    delta: int = 40
    stride: int = 10
    grid: BevGrid = field(default_factory=BevGrid)
    target_classes: tuple[int, ...] = VEHICLE_CLASSES
    min_past_frames: int = 2
    max_agents: int = 32

    def __post_init__(self) -> None:
        for name in ("tau", "delta", "stride", "min_past_frames", "max_agents"):
            if getattr(self, name) < 1:
                raise ValueError(f"WindowConfig.{name} must be >= 1, got {getattr(self, name)}")
        if self.min_past_frames > self.tau:
            raise ValueError(
                f"WindowConfig.min_past_frames={self.min_past_frames} exceeds tau={self.tau}"
            )

    @property
    def length(self) -> int:
        return self.tau + self.delta


@dataclass(frozen=True)
class Window:
    """One sample window.

    Attributes:
        ego: row of the ego in the episode's :class:`Tracks`.
        start: frame index of ``t0 - tau + 1``.
        agents: ``(N,)`` rows of the target agents (the ego first if it is a target).
        world_from_local: ``(3, 3)`` pose of the ego at ``start``.
        ego_arm: absolute arm the ego approaches from (zone 1 after relabelling).
    """

    ego: int
    start: int
    agents: np.ndarray
    world_from_local: np.ndarray
    ego_arm: int


def _approach_arm(tracks: Tracks, ego: int, frame: int) -> int:
    """The last arm zone (>= 1) the ego was in at or before ``frame``; else its first arm."""
    z = tracks.zone[ego, : frame + 1]
    v = tracks.valid[ego, : frame + 1]
    arms = np.flatnonzero(v & (z >= 1))
    if arms.size:
        return int(z[arms[-1]])
    later = np.flatnonzero(tracks.valid[ego] & (tracks.zone[ego] >= 1))
    return int(tracks.zone[ego, later[0]]) if later.size else 1


def ego_windows(tracks: Tracks, ego: int, cfg: WindowConfig) -> list[Window]:
    """All windows of one ego where it is present for the whole window."""
    v = tracks.valid[ego]
    n = cfg.length
    if v.size < n:
        return []
    # Frames where a fully valid window of length n starts.
    run = np.convolve(v.astype(np.int32), np.ones(n, np.int32), mode="valid") == n
    starts = np.flatnonzero(run)
    if starts.size == 0:
        return []
    # Regular stride, anchored at the first valid start.
    starts = starts[(starts - starts[0]) % cfg.stride == 0]
    half = 0.5 * cfg.grid.extent_m
    out = []
    cls_ok = np.isin(tracks.agent_class, cfg.target_classes)
    for s in starts:
        t0 = s + cfg.tau - 1
        x, y, _ = tracks.xyz_m[ego, s]
        world_from_local = se2(float(x), float(y), float(tracks.yaw_rad[ego, s]))
        local_from_world = invert_se2(world_from_local)
        past_ok = tracks.valid[:, s : t0 + 1].sum(axis=1) >= cfg.min_past_frames
        cand = np.flatnonzero(cls_ok & tracks.valid[:, t0] & past_ok)
        if cand.size == 0:
            continue
        p = transform_points(local_from_world, tracks.xyz_m[cand, t0, :2])
        inside = (np.abs(p[:, 0]) < half) & (np.abs(p[:, 1]) < half)
        cand, p = cand[inside], p[inside]
        order = np.argsort(np.hypot(p[:, 0], p[:, 1]), kind="stable")
        agents = cand[order][: cfg.max_agents]
        if agents.size == 0:
            continue
        out.append(
            Window(
                ego=ego,
                start=int(s),
                agents=agents.astype(np.int64),
                world_from_local=world_from_local,
                ego_arm=_approach_arm(tracks, ego, int(s)),
            )
        )
    return out


def window_arrays(tracks: Tracks, w: Window, zones: Zones, cfg: WindowConfig) -> dict:
    """Trajectories, masks and labels of a window's targets, in its local frame.

    Returns:
        dict with ``past_xy_m (N, tau, 2)``, ``past_valid (N, tau)``,
        ``future_xy_m (N, delta, 2)``, ``future_valid (N, delta)``,
        ``zone (N,)`` (relative zone at t0+delta: the zone occupied then if the
        agent is still present, else its route destination arm, else its last
        zone), ``dest_zone (N,)`` (relative, -1 unknown), ``agent_class (N,)``.
    """
    s, t0 = w.start, w.start + cfg.tau - 1
    end = t0 + cfg.delta
    rows = w.agents
    local_from_world = invert_se2(w.world_from_local)
    xy = tracks.xyz_m[rows, s : end + 1, :2].astype(np.float64)  # (N, tau+delta, 2)
    valid = tracks.valid[rows, s : end + 1]  # (N, tau+delta)
    xy = np.where(valid[..., None], transform_points(local_from_world, xy), 0.0)
    zone_abs = tracks.zone[rows, s : end + 1]
    last = np.where(valid, np.arange(valid.shape[1]), -1).max(axis=1)  # (N,)
    at_end = valid[:, -1]
    dest_abs = tracks.dest_zone[rows].astype(np.int64)
    last_zone = zone_abs[np.arange(rows.size), np.maximum(last, 0)].astype(np.int64)
    label_abs = np.where(at_end, zone_abs[:, -1], np.where(dest_abs >= 1, dest_abs, last_zone))
    return {
        "past_xy_m": xy[:, : cfg.tau].astype(np.float32),
        "past_valid": valid[:, : cfg.tau].copy(),
        "future_xy_m": xy[:, cfg.tau :].astype(np.float32),
        "future_valid": valid[:, cfg.tau :].copy(),
        "zone": np.asarray(zones.relabel(label_abs, w.ego_arm), np.int64),
        "dest_zone": np.asarray(zones.relabel(dest_abs, w.ego_arm), np.int64),
        "agent_class": tracks.agent_class[rows].astype(np.int64),
    }
