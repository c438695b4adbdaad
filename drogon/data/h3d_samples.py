"""HID / H3D scenarios -> SceneSamples through the synthetic data's own pipeline.

Per scenario (:func:`drogon.data.h3d.read_scenario` gives the world tracks):

* **Zones**: ``zones.json`` in the scenario folder (the :mod:`scenarios.zones`
  schema, world frame) when present; else derived from the trajectories with
  :func:`drogon.data.junction.derive_zones` (four arms) and marked
  ``meta["zones_derived"] = True``. Where the labels carry HID's zone column it
  gives the agents' zones; the geometry gives the ego's (its approach arm is
  zone 1 of the relative labels) and that of agents without a label.
* **Windows and labels**: :func:`sim.windows.ego_windows` /
  :func:`sim.windows.window_arrays` on the ego (row 0), exactly as for
  synthetic episodes (tau, delta, stride, targets, relative zones).
  A window whose past frames lack a point cloud is skipped (counted in
  :attr:`H3DScenes.skipped`).
* **BEV**: :func:`sim.bev.bev_window` on the PLY clouds (sensor frame) with the
  odometry poses, into the ego's local frame at ``t0 - tau + 1`` with ``z = 0``
  on the ground under the ego; the same projection as synthetic scans.
* **Static map M**: every ``static_every``-th cloud, minus the points inside
  boxes labelled ``dynamic`` (:func:`sim.bev.points_in_boxes`, 0.2 m margin),
  registered in the world frame into a :class:`sim.bev.StaticMapAccumulator`
  and cropped per sample.
* **Non-drivable D**: :func:`drogon.data.masks.find_drivable` (the scenario's
  own mask, else a polygon file); all zeros where neither exists
  (``meta["nondrivable"] = "none"``, and the report says so).

Sensor height: the ground's height in the sensor frame is the mode of the
point heights within 3-20 m of the sensor over five clouds (0.05 m bins,
refined to the median within 0.1 m of the mode) unless given; it places the ego's box on the ground. Intensity scale:
``intensity_max`` (``None``: 255 when a cloud's largest value exceeds 1, else 1).
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from drogon.data.errors import DataNotFoundError
from drogon.data.h3d import H3DScenario, find_scenarios, read_scenario
from drogon.data.junction import ZoneDerivationError, derive_zones
from drogon.data.lazy import LazyScenes
from drogon.data.masks import DrivableMask, DrivablePolygons, find_drivable
from scenarios.dictio import check_fields
from scenarios.zones import Zones
from sim.bev import StaticMapAccumulator, bev_window, points_in_boxes, pose4
from sim.ply import read_points
from sim.sample import SceneSample
from sim.tracks import Tracks
from sim.windows import VEHICLE_CLASSES, Window, WindowConfig, ego_windows, window_arrays

log = logging.getLogger(__name__)

ZONES_JSON = "zones.json"
DEFAULT_SENSOR_HEIGHT_M = 1.8
"""Used when a scenario has no point cloud to measure it from."""


@dataclass(frozen=True)
class H3DConfig:
    """How H3D/HID scenarios become samples.

    Attributes:
        windows: tau, delta, stride, grid, targets (the synthetic defaults: 10 Hz).
        num_arms: arms of derived zones (HID: four-way intersections).
        middle_radius_m: radius of a derived middle zone.
        static_every: every n-th cloud is registered into the static map.
        box_margin_m: dynamic boxes are grown by this much before removing points.
        sensor_height_m: sensor height above the ground; None measures it.
        intensity_max: intensity mapped to 1; None guesses 1 or 255 per scenario.
        intensity_field: PLY field used as intensity ("auto": ``intensity`` ...
            ``radius``, see :data:`sim.ply.INTENSITY_FIELDS`).
        drivable_polygons: user polygon file for scenarios without a mask.
    """

    windows: WindowConfig = field(default_factory=WindowConfig)
    num_arms: int | None = 4
    middle_radius_m: float = 8.0
    static_every: int = 5
    box_margin_m: float = 0.2
    sensor_height_m: float | None = None
    intensity_max: float | None = None
    intensity_field: str | None = "auto"
    drivable_polygons: str | None = None


@dataclass
class PreparedScenario:
    """A scenario with zones, drivable source and windows."""

    scenario: H3DScenario
    tracks: Tracks
    zones: Zones
    zones_source: str
    drivable: DrivableMask | DrivablePolygons | None
    windows: list[Window]
    sensor_height_m: float
    intensity_max: float
    static: StaticMapAccumulator | None = None


def measure_sensor_height(
    paths: Sequence[Path], intensity_field: str | None = "auto"
) -> float | None:
    """Ground height below the sensor (positive metres) from a few clouds, or None."""
    zs = []
    for p in paths:
        pts = read_points(p, intensity_field=intensity_field)
        r = np.hypot(pts[:, 0], pts[:, 1])
        zs.append(pts[(r > 3.0) & (r < 20.0), 2])
    z = np.concatenate(zs) if zs else np.zeros(0)
    if z.size < 50:
        return None
    bins = np.floor(z / 0.05).astype(np.int64)
    vals, counts = np.unique(bins, return_counts=True)
    mode = (vals[np.argmax(counts)] + 0.5) * 0.05
    return float(-np.median(z[np.abs(z - mode) <= 0.1]))


def points_in_labelled_boxes(
    points: np.ndarray, box: np.ndarray, margin_m: float, cell_m: float = 4.0
) -> np.ndarray:
    """``(N,)`` bool: points inside any label box ``(K, 7)`` (sensor frame, ``cz`` centre).

    Each box is tested with :func:`sim.bev.points_in_boxes` against the points
    of the ``cell_m`` grid cells it touches only (a cloud has ~10^5 points).
    """
    n = len(points)
    inside = np.zeros(n, bool)
    if n == 0 or len(box) == 0:
        return inside
    cx = np.floor(points[:, 0] / cell_m).astype(np.int64)
    cy = np.floor(points[:, 1] / cell_m).astype(np.int64)
    key = cx * (1 << 32) + cy
    order = np.argsort(key, kind="stable")
    sk = key[order]
    for b in box:
        r = 0.5 * np.hypot(b[3], b[4]) + margin_m
        xs = range(int(np.floor((b[0] - r) / cell_m)), int(np.floor((b[0] + r) / cell_m)) + 1)
        ys = range(int(np.floor((b[1] - r) / cell_m)), int(np.floor((b[1] + r) / cell_m)) + 1)
        keys = np.array([ix * (1 << 32) + iy for ix in xs for iy in ys], np.int64)
        lo = np.searchsorted(sk, keys)
        hi = np.searchsorted(sk, keys + 1)
        idx = np.concatenate([order[a:e] for a, e in zip(lo, hi, strict=True)])
        if idx.size:
            bottom = np.array([[b[0], b[1], b[2] - 0.5 * b[5]]])
            inside[idx] |= points_in_boxes(points[idx], bottom, b[6:7], b[None, 3:6], margin_m)
    return inside


def _zone_geometry(scn: H3DScenario, tracks: Tracks, cfg: H3DConfig) -> tuple[Zones, str]:
    zpath = scn.files.root / ZONES_JSON
    if zpath.is_file():
        return Zones.load(zpath), ZONES_JSON
    veh = np.isin(tracks.agent_class, VEHICLE_CLASSES)
    paths = [
        tracks.xyz_m[a, tracks.valid[a], :2].astype(np.float64)
        for a in np.flatnonzero(veh)
        if tracks.valid[a].sum() >= 2
    ]
    if len(paths) < 2:  # few vehicles: let pedestrians and cyclists show the arms too
        paths = [
            tracks.xyz_m[a, tracks.valid[a], :2].astype(np.float64)
            for a in range(tracks.num_agents)
            if tracks.valid[a].sum() >= 2
        ]
    return derive_zones(paths, cfg.num_arms, cfg.middle_radius_m, junction_id=scn.name), "derived"


def assign_zones(scn: H3DScenario, tracks: Tracks, zones: Zones) -> Tracks:
    """Tracks with absolute ``zone`` (label column where given, geometry elsewhere) and
    ``dest_zone`` (the arm a track ends in after having been in the middle, else -1)."""
    geo = zones.zone_of(tracks.xyz_m[..., :2].astype(np.float64))  # (A, T)
    z = np.where(scn.label_zone >= 0, scn.label_zone, geo) if scn.report.has_zone_labels else geo
    z = np.where(tracks.valid, z, -1).astype(np.int8)
    dest = np.full(tracks.num_agents, -1, np.int8)
    for a in range(tracks.num_agents):
        za = z[a][tracks.valid[a]]
        if za.size and za[-1] >= 1 and np.any(za == 0):
            dest[a] = za[-1]
    return dataclasses.replace(tracks, zone=z, dest_zone=dest)


def prepare_scenario(scn: H3DScenario, cfg: H3DConfig) -> PreparedScenario:
    """Zones, drivable source, sensor height and windows of one read scenario."""
    clouds = [scn.cloud_path(t) for t in range(scn.frames.size)]
    have = [p for p in clouds if p is not None]
    h = cfg.sensor_height_m
    if h is None:
        h = (
            measure_sensor_height(have[:: max(1, len(have) // 5)][:5], cfg.intensity_field)
            if have
            else None
        )
        if h is None:
            scn.report.notes.append(
                f"sensor height not measurable; assumed {DEFAULT_SENSOR_HEIGHT_M} m"
            )
            h = DEFAULT_SENSOR_HEIGHT_M
    imax = cfg.intensity_max
    if imax is None:
        imax = 1.0
        if have:
            peak = float(
                read_points(have[0], intensity_field=cfg.intensity_field)[:, 3].max(initial=0.0)
            )
            imax = 255.0 if peak > 1.0 else 1.0
    tracks = scn.tracks
    xyz = tracks.xyz_m.copy()
    xyz[0, :, 2] = np.where(tracks.valid[0], scn.odom[:, 2] - h, 0.0)  # ego box on the ground
    tracks = dataclasses.replace(tracks, xyz_m=xyz)
    zones, source = _zone_geometry(scn, tracks, cfg)
    if scn.report.has_zone_labels:
        source = f"labels (+ {source} geometry for the ego)"
    tracks = assign_zones(scn, tracks, zones)
    scn.report.zones = source
    drivable = find_drivable(scn.files.root, cfg.drivable_polygons)
    scn.report.drivable = drivable.kind if drivable is not None else "none"
    wins = ego_windows(tracks, 0, cfg.windows)
    usable = [
        w
        for w in wins
        if all(clouds[t] is not None for t in range(w.start, w.start + cfg.windows.tau))
    ]
    skipped = len(wins) - len(usable)
    if skipped:
        scn.report.notes.append(f"{skipped} window(s) skipped: a past frame has no point cloud")
    return PreparedScenario(scn, tracks, zones, source, drivable, usable, float(h), float(imax))


class H3DScenes(LazyScenes):
    """All windows of some H3D/HID scenarios as SceneSamples, rendered on access.

    A scenario without ``zones.json`` whose tracks show no intersection is
    skipped with a warning and listed in :attr:`skipped` (all skipped: error).

    Args:
        scenarios: read scenarios.
        config: sample settings.
    """

    def __init__(self, scenarios: Sequence[H3DScenario], config: H3DConfig | None = None) -> None:
        self.config = config or H3DConfig()
        self.prepared: list[PreparedScenario] = []
        self.skipped: list[tuple[str, str]] = []
        for s in scenarios:
            try:
                self.prepared.append(prepare_scenario(s, self.config))
            except ZoneDerivationError as e:
                log.warning("%s skipped: no zones.json and zones cannot be derived: %s", s.name, e)
                self.skipped.append((s.name, str(e)))
        if scenarios and not self.prepared:
            raise ZoneDerivationError(
                "no scenario has zones (zones.json) or trajectories to derive them from: "
                + "; ".join(f"{n}: {why}" for n, why in self.skipped)
            )
        self.index = [(i, j) for i, p in enumerate(self.prepared) for j in range(len(p.windows))]

    @property
    def reports(self) -> list:
        return [p.scenario.report for p in self.prepared]

    def __len__(self) -> int:
        return len(self.index)

    def _item(self, i: int) -> SceneSample:
        k, j = self.index[i]
        return self.render(self.prepared[k], self.prepared[k].windows[j])

    # -- rendering ----------------------------------------------------------------------------

    def _sensor_poses(self, p: PreparedScenario, frames: range) -> np.ndarray:
        scn = p.scenario
        return np.stack([pose4(scn.world_from_sensor(t), float(scn.odom[t, 2])) for t in frames])

    def static_map_of(self, p: PreparedScenario) -> StaticMapAccumulator:
        """The scenario's registered static points (built on first use)."""
        if p.static is not None:
            return p.static
        cfg, scn = self.config, p.scenario
        xy = p.tracks.xyz_m[p.tracks.valid][:, :2]
        lo = xy.min(axis=0) - 80.0
        hi = xy.max(axis=0) + 80.0
        acc = StaticMapAccumulator(
            np.stack([lo, hi]), cfg.windows.grid, intensity_max=p.intensity_max
        )
        frames = [
            t for t in range(scn.frames.size) if scn.cloud_path(t) is not None and scn.odom_valid[t]
        ]
        for t in frames[:: cfg.static_every]:
            pts = read_points(scn.cloud_path(t), intensity_field=cfg.intensity_field)
            lab = scn.labels[t]
            if lab is not None and lab.dynamic.any():
                pts = pts[~points_in_labelled_boxes(pts, lab.box[lab.dynamic], cfg.box_margin_m)]
            pose = pose4(scn.world_from_sensor(t), float(scn.odom[t, 2]))
            world = pts.copy()
            world[:, :3] = pts[:, :3] @ pose[:3, :3].T.astype(np.float32) + pose[:3, 3].astype(
                np.float32
            )
            acc.add(world)
        p.static = acc
        return acc

    def render(self, p: PreparedScenario, w: Window) -> SceneSample:
        cfg = self.config
        wc = cfg.windows
        scn = p.scenario
        arrays = window_arrays(p.tracks, w, p.zones, wc)
        z = float(p.tracks.xyz_m[0, w.start, 2])
        local_from_world = np.linalg.inv(pose4(w.world_from_local, z))
        frames = range(w.start, w.start + wc.tau)
        clouds = [scn.cloud_path(t) for t in frames]
        bev = bev_window(
            clouds,
            self._sensor_poses(p, frames),
            wc.grid,
            local_from_world=local_from_world,
            intensity_max=p.intensity_max,
            intensity_field=cfg.intensity_field,
        )
        m = self.static_map_of(p).crop(local_from_world)
        n = wc.grid.size_px
        if p.drivable is not None:
            d = p.drivable.nondrivable(w.world_from_local, wc.grid)
        else:
            d = np.zeros((1, n, n), np.float32)
        t0 = w.start + wc.tau - 1
        meta = {
            "source": "h3d",
            "scenario": scn.name,
            "ego": "ego",
            "start": int(w.start),
            "start_frame": int(scn.frames[w.start]),
            "t0_frame": int(scn.frames[t0]),
            "t0_s": float(p.tracks.t_s[t0]),
            "agent_ids": [p.tracks.agent_ids[i] for i in w.agents],
            "tau": wc.tau,
            "delta": wc.delta,
            "dt_s": 0.1,
            "num_goals": p.zones.num_zones,
            "goal_kind": "zones",
            "zones_source": p.zones_source,
            "zones_derived": "derived" in p.zones_source,
            "nondrivable": p.drivable.kind if p.drivable is not None else "none",
        }
        return SceneSample(
            bev=bev,
            static_map=m,
            nondrivable=d,
            world_from_local=w.world_from_local,
            meta=meta,
            **arrays,
        )


def load_h3d(path: str | Path, config: H3DConfig | None = None, **overrides) -> H3DScenes:
    """Open an H3D/HID folder (one scenario or a folder of ``scenario_NNN/``).

    Args:
        path: dataset root or scenario folder.
        config: sample settings; ``overrides`` replace its fields by name
            (e.g. ``drivable_polygons="roads.json"``).

    Raises:
        DataNotFoundError: no scenario found.
        DataFormatError: malformed files (with file and line).
        ZoneDerivationError: a scenario without zones whose tracks show no intersection.
    """
    config = config or H3DConfig()
    if overrides:
        check_fields(H3DConfig, overrides, "H3D options", "load_h3d()")
        config = dataclasses.replace(config, **overrides)
    scenarios = [read_scenario(d) for d in find_scenarios(path)]
    return H3DScenes(scenarios, config)


def h3d_report(path: str | Path, config: H3DConfig | None = None) -> str:
    """A plain-text report of what each scenario holds and lacks (no rendering)."""
    config = config or H3DConfig()
    try:
        dirs = find_scenarios(path)
    except DataNotFoundError as e:
        return f"{path}: {e}"
    lines = []
    for d in dirs:
        scn = read_scenario(d)
        try:
            prep = prepare_scenario(scn, config)
            scn.report.notes.append(
                f"{len(prep.windows)} window(s) of tau={config.windows.tau}, "
                f"delta={config.windows.delta}"
            )
        except ZoneDerivationError as e:
            scn.report.zones = "none"
            scn.report.notes.append(f"zones could not be derived: {e}")
        lines += scn.report.lines()
    return "\n".join(lines)
