"""INTERACTION dataset: CSV tracks + Lanelet2 maps -> SceneSamples (no LiDAR).

Tracks: ``vehicle_tracks_NNN.csv`` / ``pedestrian_tracks_NNN.csv`` (or
INTERPRET files with ``case_id``), parsed by :mod:`drogon.data.interaction_tracks`;
a vehicle and a pedestrian file of the same ``NNN`` form one scene, each
INTERPRET case its own. Pedestrian track ids are prefixed with ``P`` (unless
they start with it) so they never collide with vehicle ids of the same recording.

Map (:mod:`drogon.data.lanelet`): given, or found beside the CSV (one
``.osm`` in its folder), or up to three folders up in ``maps/<name>.osm`` with
``<name>`` the CSV's folder (INTERACTION ``recorded_trackfiles/<name>/``) or its
stem without ``_train``/``_val``/``_obs`` (INTERPRET). Drivable area = the
drivable lanelets; without a map ``nondrivable`` is zeros and the report says so.

Zones: derived from the map's junction (:func:`drogon.data.junction.derive_zones`
on the lanelet centrelines, as many arms as the lanelets show): the centre is
where most lanelets of several headings overlap, the arms are the directions
the lanelets through it leave in. Without a map, from the vehicle tracks (four
arms). Always ``meta["zones_derived"] = True``.

BEV (same channels and normalization as :func:`sim.bev.project_points`): the
map as LiDAR would see it -- drivable lanelets as ground (height 0, asphalt
intensity 0.10, ``GROUND_POINTS_PER_CELL`` returns), painted lines (``line_thin``,
``line_thick``) at intensity 0.70 and curbs at 0.15 m / 0.38 -- with every agent
of that frame drawn over it as its box, top at the class height
(:data:`CLASS_HEIGHT_M`), vehicle intensity 0.28, pedestrian 0.22. The static
map M is the map layer's intensity. Egos: every vehicle that passes through the
middle zone, windows from :func:`sim.windows.ego_windows` as for synthetic data.
"""

from __future__ import annotations

import dataclasses
import logging
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from drogon.data.errors import DataNotFoundError
from drogon.data.interaction_tracks import (
    AGENT_TYPES,
    CLASS_HEIGHT_M,
    TrackRows,
    read_tracks_csv,
    tracks_from_rows,
)
from drogon.data.junction import derive_zones
from drogon.data.lanelet import CURB_TYPES, PAINT_TYPES, LaneletMap, read_lanelet_map
from drogon.data.lazy import LazyScenes
from drogon.data.masks import DrivablePolygons
from drogon.data.raster import channel_values, rasterize_boxes, rasterize_polygons
from scenarios.dictio import check_fields
from scenarios.zones import Zones
from sim.conventions import DT_S, AgentClass, BevGrid, invert_se2, transform_points
from sim.sample import SceneSample
from sim.tracks import Tracks
from sim.windows import VEHICLE_CLASSES, Window, WindowConfig, ego_windows, window_arrays

log = logging.getLogger(__name__)

VEHICLE_INTENSITY = 0.28
PEDESTRIAN_INTENSITY = 0.22
ASPHALT_INTENSITY = 0.10
PAINT_INTENSITY = 0.70
CURB_INTENSITY = 0.38
CURB_HEIGHT_M = 0.15
GROUND_POINTS_PER_CELL = 4.0
AGENT_POINTS_PER_CELL = 10.0


@dataclass(frozen=True)
class InteractionConfig:
    """How INTERACTION recordings become samples.

    Attributes:
        windows: tau, delta, stride, grid, targets (the synthetic defaults).
        map_path: Lanelet2 map; None looks for it (see module docstring).
        lat0_deg, lon0_deg: projection origin of lat/lon map nodes.
        middle_radius_m: radius of the derived middle zone.
        max_egos: at most this many egos per scene (None: every crossing vehicle).
    """

    windows: WindowConfig = field(default_factory=WindowConfig)
    map_path: str | None = None
    lat0_deg: float = 0.0
    lon0_deg: float = 0.0
    middle_radius_m: float = 10.0
    max_egos: int | None = None


# -- scenes -------------------------------------------------------------------------------------


def find_map(csv_path: Path) -> Path | None:
    """The Lanelet2 map of a track file (see module docstring), or None."""
    here = sorted(csv_path.parent.glob("*.osm"))
    if len(here) == 1:
        return here[0]
    names = [csv_path.parent.name, re.sub(r"_(train|val|obs|test)$", "", csv_path.stem)]
    up = csv_path.parent
    for _ in range(3):
        up = up.parent
        for n in names:
            p = up / "maps" / f"{n}.osm"
            if p.is_file():
                return p
    return None


def _csv_groups(path: Path) -> list[list[Path]]:
    """Track files grouped by recording (vehicle + pedestrian of the same NNN)."""
    if path.is_file():
        return [[path]]
    if not path.is_dir():
        raise DataNotFoundError(f"INTERACTION path not found: {path}")
    files = sorted(path.glob("*.csv"))
    if not files:
        raise DataNotFoundError(f"{path}: no .csv track files")
    groups: dict[str, list[Path]] = {}
    for f in files:
        m = re.fullmatch(r"(?:vehicle|pedestrian)_tracks_(\d+)", f.stem)
        groups.setdefault(m.group(1) if m else f.stem, []).append(f)
    # Vehicles first, so their rows come before the pedestrians'.
    return [
        sorted(g, key=lambda f: (f.stem.startswith("pedestrian"), f.name)) for g in groups.values()
    ]


@dataclass
class InteractionScene:
    """One scene: tracks with zones and egos, its map, its windows."""

    name: str
    tracks: Tracks
    lanelet_map: LaneletMap | None
    zones: Zones
    zones_source: str
    windows: list[Window]
    drivable: DrivablePolygons | None
    notes: list[str]


def _prepare(
    name: str, tracks: Tracks, lmap: LaneletMap | None, cfg: InteractionConfig
) -> InteractionScene:
    notes = []
    veh = np.isin(tracks.agent_class, VEHICLE_CLASSES)
    if lmap is not None and lmap.centrelines():
        zones = derive_zones(lmap.centrelines(), None, cfg.middle_radius_m, junction_id=name)
        source = "map junction"
    else:
        paths = [
            tracks.xyz_m[a, tracks.valid[a], :2].astype(np.float64) for a in np.flatnonzero(veh)
        ]
        zones = derive_zones(paths, 4, cfg.middle_radius_m, junction_id=name)
        source = "trajectories"
        notes.append("no Lanelet2 map: zones from the tracks, nondrivable all zeros")
    z = np.where(tracks.valid, zones.zone_of(tracks.xyz_m[..., :2].astype(np.float64)), -1).astype(
        np.int8
    )
    dest = np.full(tracks.num_agents, -1, np.int8)
    crossing = np.zeros(tracks.num_agents, bool)
    for a in range(tracks.num_agents):
        za = z[a][tracks.valid[a]]
        crossing[a] = bool(np.any(za == 0))
        if za.size and za[-1] >= 1 and crossing[a]:
            dest[a] = za[-1]
    is_ego = veh & crossing
    if cfg.max_egos is not None:
        keep = np.flatnonzero(is_ego)[: cfg.max_egos]
        is_ego = np.isin(np.arange(tracks.num_agents), keep)
    tracks = dataclasses.replace(tracks, zone=z, dest_zone=dest, is_ego=is_ego)
    windows = [w for e in np.flatnonzero(is_ego) for w in ego_windows(tracks, int(e), cfg.windows)]
    drivable = (
        DrivablePolygons(tuple(lmap.drivable_polygons()), lmap.path) if lmap is not None else None
    )
    return InteractionScene(name, tracks, lmap, zones, source, windows, drivable, notes)


def map_layer(lmap: LaneletMap | None, local_from_world: np.ndarray, grid: BevGrid) -> np.ndarray:
    """``(3, H, W)`` float32 BEV of the map alone (ground, paint, curbs) in a local frame."""
    n = grid.size_px
    out = np.zeros((3, n, n), np.float32)
    if lmap is None:
        return out
    polys = [transform_points(local_from_world, p) for p in lmap.drivable_polygons()]
    road = rasterize_polygons(polys, grid).astype(bool)
    g = channel_values(np.zeros(1), np.array([ASPHALT_INTENSITY]), GROUND_POINTS_PER_CELL)[0]
    out[:, road] = g[:, None]
    for types, height, inten in (
        (PAINT_TYPES, 0.0, PAINT_INTENSITY),
        (CURB_TYPES, CURB_HEIGHT_M, CURB_INTENSITY),
    ):
        lines = lmap.lines_of_type(types)
        if not lines:
            continue
        layer = np.zeros((n, n), np.uint8)
        shift = 4
        pts = [
            np.round(
                (
                    transform_points(grid.raster_from_local, transform_points(local_from_world, ln))
                    - 0.5
                )
                * 16
            ).astype(np.int32)
            for ln in lines
        ]
        cv2.polylines(layer, pts, False, 1, thickness=1, lineType=cv2.LINE_8, shift=shift)
        v = channel_values(np.array([height]), np.array([inten]), GROUND_POINTS_PER_CELL)[0]
        m = layer.astype(bool)
        out[:, m] = np.maximum(out[:, m], v[:, None])
    return out


class InteractionScenes(LazyScenes):
    """All ego windows of some INTERACTION scenes as SceneSamples, rendered on access."""

    def __init__(self, scenes: Sequence[InteractionScene], config: InteractionConfig) -> None:
        self.scenes = list(scenes)
        self.config = config
        self.index = [(i, j) for i, s in enumerate(self.scenes) for j in range(len(s.windows))]

    def __len__(self) -> int:
        return len(self.index)

    def _item(self, i: int) -> SceneSample:
        k, j = self.index[i]
        return self.render(self.scenes[k], self.scenes[k].windows[j])

    def render(self, sc: InteractionScene, w: Window) -> SceneSample:
        wc = self.config.windows
        tr = sc.tracks
        arrays = window_arrays(tr, w, sc.zones, wc)
        local_from_world = invert_se2(w.world_from_local)
        base = map_layer(sc.lanelet_map, local_from_world, wc.grid)
        frames = slice(w.start, w.start + wc.tau)
        vis = tr.valid[:, frames].T  # (tau, A)
        rows = np.flatnonzero(vis.any(axis=0))
        centre = transform_points(local_from_world, tr.xyz_m[rows, frames, :2].astype(np.float64))
        centre = np.transpose(centre, (1, 0, 2))  # (tau, A', 2)
        dyaw = np.arctan2(w.world_from_local[1, 0], w.world_from_local[0, 0])
        yaw = (tr.yaw_rad[rows, frames].astype(np.float64) - dyaw).T
        cls = tr.agent_class[rows]
        heights = np.array([CLASS_HEIGHT_M[int(c)] for c in cls])
        inten = np.where(
            np.isin(cls, VEHICLE_CLASSES) & (cls != int(AgentClass.BICYCLE)),
            VEHICLE_INTENSITY,
            PEDESTRIAN_INTENSITY,
        )
        values = channel_values(heights, inten, AGENT_POINTS_PER_CELL)
        agents = rasterize_boxes(centre, yaw, tr.size_m[rows, :2], vis[:, rows], values, wc.grid)
        occupied = agents[:, 2:3] > 0  # (tau, 1, H, W): agents hide the ground below them
        bev = np.where(occupied, agents, base[None])
        n = wc.grid.size_px
        d = (
            sc.drivable.nondrivable(w.world_from_local, wc.grid)
            if sc.drivable
            else np.zeros((1, n, n), np.float32)
        )
        t0 = w.start + wc.tau - 1
        meta = {
            "source": "interaction",
            "scenario": sc.name,
            "ego": tr.agent_ids[w.ego],
            "start": int(w.start),
            "t0_s": float(tr.t_s[t0]),
            "agent_ids": [tr.agent_ids[i] for i in w.agents],
            "tau": wc.tau,
            "delta": wc.delta,
            "dt_s": DT_S,
            "num_goals": sc.zones.num_zones,
            "goal_kind": "zones",
            "zones_source": sc.zones_source,
            "zones_derived": True,
            "nondrivable": "lanelets" if sc.drivable else "none",
        }
        return SceneSample(
            bev=bev.astype(np.float32),
            static_map=base[1:2].copy(),
            nondrivable=d,
            world_from_local=w.world_from_local,
            meta=meta,
            **arrays,
        )


def load_interaction(
    path: str | Path, config: InteractionConfig | None = None, **overrides
) -> InteractionScenes:
    """Open INTERACTION/INTERPRET track files (a CSV, or a folder of them) with their map.

    Args:
        path: a track CSV or a folder (``vehicle_tracks_NNN.csv`` +
            ``pedestrian_tracks_NNN.csv`` of the same NNN form one scene).
        config: sample settings; ``overrides`` replace its fields by name
            (e.g. ``map_path="maps/DR_USA_Intersection_MA.osm"``).

    Raises:
        DataNotFoundError, DataFormatError: missing or malformed files.
        ZoneDerivationError: no junction found in the map or tracks.
    """
    config = config or InteractionConfig()
    if overrides:
        check_fields(InteractionConfig, overrides, "INTERACTION options", "load_interaction()")
        config = dataclasses.replace(config, **overrides)
    path = Path(path)
    maps: dict[str, LaneletMap] = {}
    scenes = []
    for group in _csv_groups(path):
        mp = Path(config.map_path) if config.map_path else find_map(group[0])
        lmap = None
        if mp is not None:
            key = str(mp)
            if key not in maps:
                maps[key] = read_lanelet_map(mp, config.lat0_deg, config.lon0_deg)
            lmap = maps[key]
        parts = []
        for f in group:
            prefix = "P" if f.stem.startswith("pedestrian") else ""
            parts.append(read_tracks_csv(f, prefix))
        by_case: dict[str | None, list[TrackRows]] = {}
        for rows in parts:
            for r in rows:
                by_case.setdefault(r.case_id, []).append(r)
        for case, rows in by_case.items():
            name = group[0].stem if case is None else f"{group[0].stem}#case{case}"
            sc = _prepare(name, tracks_from_rows(rows), lmap, config)
            if mp is None:
                log.warning("%s: no Lanelet2 map found; zones from tracks, no drivable mask", name)
            scenes.append(sc)
    return InteractionScenes(scenes, config)


__all__ = [
    "AGENT_TYPES", "InteractionConfig", "InteractionScene", "InteractionScenes", "TrackRows",
    "find_map", "load_interaction", "map_layer", "read_tracks_csv", "tracks_from_rows",
]  # fmt: skip
