"""Record SUMO frames into :class:`sim.tracks.Tracks` (every agent, every frame).

The per-step work is only appending the subscription results; zones,
destinations and ego choice are computed once per episode, vectorized.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from scenarios.files import ScenarioFiles
from scenarios.zones import Zones
from sim.conventions import DT_S, AgentClass
from sim.runner import AgentStatic, FrameState, SumoSimulation
from sim.tracks import Tracks

log = logging.getLogger(__name__)

EGO_CLASSES = (int(AgentClass.CAR),)


@dataclass(frozen=True)
class RecordConfig:
    """How an episode is recorded.

    Attributes:
        warmup_s: simulated seconds before recording starts (traffic fills the net).
        duration_s: recorded simulated seconds.
        max_egos: at most this many sensor carriers per episode (vehicles that
            cross the junction from one arm to another), chosen by the seed.
        min_ego_frames: an ego must be present at least this many frames.
        ego_classes: agent classes that may carry the sensor.
    """

    warmup_s: float = 30.0
    duration_s: float = 60.0
    max_egos: int = 4
    min_ego_frames: int = 50
    ego_classes: tuple[int, ...] = EGO_CLASSES

    def __post_init__(self) -> None:
        if self.duration_s <= 0:
            raise ValueError(f"RecordConfig.duration_s must be > 0, got {self.duration_s}")
        if self.warmup_s < 0:
            raise ValueError(f"RecordConfig.warmup_s must be >= 0, got {self.warmup_s}")
        if self.max_egos < 0:
            raise ValueError(f"RecordConfig.max_egos must be >= 0, got {self.max_egos}")


@dataclass(frozen=True)
class EpisodeEvents:
    """Things worth counting that happened during an episode.

    Attributes:
        collisions: ``(time_s, collider, victim)`` triples.
        teleports: ``(time_s, vehicle)`` pairs.
        wall_s: wall time of the recorded steps (SUMO step + recording), without
            start-up, warm-up and the per-episode post-processing.
    """

    collisions: tuple[tuple[float, str, str], ...]
    teleports: tuple[tuple[float, str], ...]
    wall_s: float


class Recorder:
    """Accumulates :class:`FrameState`s; :meth:`finish` builds the episode's Tracks."""

    def __init__(self) -> None:
        self._frames: list[FrameState] = []
        self._static: dict[str, AgentStatic] = {}
        self._teleported: dict[str, float] = {}

    def note_departures(self, frame: FrameState) -> None:
        """Remember the constants of agents departing in an unrecorded (warm-up) frame."""
        for st in frame.departed:
            self._static[st.agent_id] = st

    def add(self, frame: FrameState) -> None:
        self.note_departures(frame)
        for vid in frame.teleports:
            self._teleported.setdefault(vid, frame.time_s)
        self._frames.append(frame)

    @property
    def num_frames(self) -> int:
        return len(self._frames)

    def finish(self, zones: Zones, config: RecordConfig, seed: int) -> Tracks:
        """Build :class:`Tracks` with zones, destinations and the chosen egos."""
        frames = self._frames
        t = len(frames)
        ids = sorted({i for f in frames for i in f.ids}, key=_natural_key)
        col = {vid: k for k, vid in enumerate(ids)}
        a = len(ids)
        xyz = np.zeros((a, t, 3), np.float32)
        yaw = np.zeros((a, t), np.float32)
        speed = np.zeros((a, t), np.float32)
        valid = np.zeros((a, t), bool)
        for j, f in enumerate(frames):
            if not f.ids:
                continue
            rows = np.fromiter((col[i] for i in f.ids), dtype=np.int64, count=len(f.ids))
            xyz[rows, j] = f.xyz_m
            yaw[rows, j] = f.yaw_rad
            speed[rows, j] = f.speed_mps
            valid[rows, j] = True
        t_s = np.array([f.time_s for f in frames], np.float64)
        # A teleport jumps the vehicle: its track ends where the teleport starts.
        for vid, t0 in self._teleported.items():
            if vid in col:
                valid[col[vid], t_s >= t0] = False
        xyz[~valid] = 0.0
        yaw[~valid] = 0.0
        speed[~valid] = 0.0

        statics = [self._static.get(vid) for vid in ids]
        agent_class = np.array(
            [s.agent_class if s else int(AgentClass.OTHER_VEHICLE) for s in statics], np.int8
        )
        size = np.array([s.size_m if s else (0.0, 0.0, 0.0) for s in statics], np.float32).reshape(
            a, 3
        )
        zone = np.where(valid, zones.zone_of(xyz[..., :2].astype(np.float64)), -1).astype(np.int8)
        dest = np.array(
            [_dest_arm(zones, s) for s in statics] if a else np.zeros(0), np.int8
        ).reshape(a)
        is_ego = _choose_egos(statics, zones, valid, config, seed)
        return Tracks(
            agent_ids=tuple(ids),
            agent_class=agent_class,
            t_s=t_s,
            xyz_m=xyz,
            yaw_rad=yaw,
            size_m=size,
            speed_mps=speed,
            zone=zone,
            dest_zone=dest,
            valid=valid,
            is_ego=is_ego,
        )


def _natural_key(s: str) -> tuple:
    """Sort ids like ``flow_2.10`` after ``flow_2.9``."""
    out: list = []
    for part in s.replace(".", " . ").replace("_", " _ ").split():
        out.append((0, int(part), "") if part.isdigit() else (1, 0, part))
    return tuple(out)


def _dest_arm(zones: Zones, st: AgentStatic | None) -> int:
    if st is None or not st.route_edges:
        return -1
    return zones.arm_of_edge(st.route_edges[-1])


def _origin_arm(zones: Zones, st: AgentStatic) -> int:
    return zones.arm_of_edge(st.route_edges[0]) if st.route_edges else -1


def _choose_egos(
    statics: list[AgentStatic | None],
    zones: Zones,
    valid: np.ndarray,
    config: RecordConfig,
    seed: int,
) -> np.ndarray:
    """Pick up to ``max_egos`` vehicles that drive through the junction between two arms."""
    a = len(statics)
    cand = []
    for k, st in enumerate(statics):
        if st is None or st.is_person or st.agent_class not in config.ego_classes:
            continue
        o, d = _origin_arm(zones, st), _dest_arm(zones, st)
        if o < 1 or d < 1 or o == d:
            continue
        if valid[k].sum() < config.min_ego_frames:
            continue
        cand.append(k)
    is_ego = np.zeros(a, bool)
    if cand and config.max_egos > 0:
        rng = np.random.default_rng(seed)
        pick = rng.choice(len(cand), size=min(config.max_egos, len(cand)), replace=False)
        is_ego[np.asarray(cand)[np.sort(pick)]] = True
    return is_ego


def record_episode(
    files: ScenarioFiles,
    seed: int,
    config: RecordConfig | None = None,
    *,
    gui: bool = False,
    progress=None,
) -> tuple[Tracks, EpisodeEvents]:
    """Run one seeded SUMO episode of a built scenario and record every agent.

    Args:
        files: a built scenario (``scenarios.build`` or ``scenarios.importer``).
        seed: SUMO seed; the same seed gives the same tracks.
        config: warm-up, duration and ego selection.
        gui: watch it in ``sumo-gui`` (through traci).
        progress: optional callable ``progress(frames_done)`` called every 100 frames.

    Returns:
        The episode's :class:`Tracks` (10 Hz) and its :class:`EpisodeEvents`.
    """
    config = config or RecordConfig()
    zones = Zones.load(files.zones)
    rec = Recorder()
    n_warm = int(round(config.warmup_s / DT_S))
    n_rec = int(round(config.duration_s / DT_S))
    collisions: list[tuple[float, str, str]] = []
    teleports: list[tuple[float, str]] = []
    with SumoSimulation(Path(files.sumocfg), seed=seed, gui=gui) as sim:
        for _ in range(n_warm):
            rec.note_departures(sim.step())
        start = time.perf_counter()
        for j in range(n_rec):
            f = sim.step()
            rec.add(f)
            collisions += [(f.time_s, c, v) for c, v in f.collisions]
            teleports += [(f.time_s, v) for v in f.teleports]
            if progress is not None and (j + 1) % 100 == 0:
                progress(j + 1)
        wall = time.perf_counter() - start
    tracks = rec.finish(zones, config, seed)
    return tracks, EpisodeEvents(tuple(collisions), tuple(teleports), wall)
