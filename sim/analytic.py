"""Analytic BEV rasterizer: the three BEV channels from scene geometry, without rays.

An option beside the LiDAR path (:mod:`sim.lidar` + :mod:`sim.bev`), which stays the
reference and the default. For every BEV cell centre it decides analytically what a
levelled spinning LiDAR at ``world_from_sensor`` would return there:

* **Visibility** by a polar horizon: for each azimuth bin, every object (static piece
  or agent box) met by the bin's horizontal ray blocks, behind its far edge ``t_out``,
  everything below the line from the sensor over its top, i.e. a point at horizontal
  distance ``r`` and height ``z`` (relative to the sensor) is hidden if ``z / r`` is
  below ``max`` over the objects ending before ``r`` of ``z_top / t_out``
  (a running maximum along the range bins).
* **Ground** cells (surface raster of :class:`sim.lidar_scene.LidarScene`) are seen
  between the nearest and farthest ground ring of the beams, unless hidden.
* **Object** cells (footprints filled with ``cv2.fillPoly``) show their top when it is
  below the sensor and crossed by a ring of the beams; the cell where the ray towards
  an object cell enters the object (its near face) shows the wall up to
  ``min(top, highest beam)``.
* **Intensity** uses the LiDAR's reflectivity, incidence and range model (a wall's
  incidence cosine is taken as :data:`WALL_COS`; a ground cell takes the brightest
  surface of its level among :data:`SUBSAMPLES` x :data:`SUBSAMPLES` samples, so thin
  lane paint shows); no noise, no dropout.
* **Density** is the expected return count per cell: the number of beam rings whose
  radius falls inside the cell's radial extent times the samples of the azimuth step
  along the cell's mean chord, times ``1 - dropout`` (walls: the beams spanning the
  wall times the samples across the cell), so the ring pattern is kept.

It is a first-order model: no noise or dropout pattern, no shadows under overhangs
(tree crowns block nothing below them), no curb faces, and the horizon is binned
(0.25 degree x 0.25 m). ``bench/bench_lidar.py --analytic`` measures it against the
LiDAR path.
"""

from __future__ import annotations

import cv2
import numpy as np

from sim.bev import DEFAULT_Z_RANGE_M, DENSITY_LOG_BASE, PAPER_GRID, pose4
from sim.conventions import BevGrid
from sim.drivable import SHIFT_BITS
from sim.lidar import AgentBoxes, LidarScene, agent_material
from sim.prisms import column_hits, edge_planes

WALL_COS = 0.7
"""Incidence cosine assumed for returns off vertical faces."""

AZ_BINS = 1440
"""Azimuth bins of the polar horizon (0.25 degrees)."""

RANGE_BIN_M = 0.25
"""Range bin of the polar horizon."""

STANDING_MAX_M = 0.3
"""Objects whose bottom is at most this high stand on the ground (and hide it)."""

SUBSAMPLES = 4
"""Ground samples per cell side for the brightest surface in a cell (lane paint)."""


class AnalyticRasterizer:
    """Analytic BEV frames in one local frame (e.g. one sample window).

    What does not depend on the sensor pose or the agents -- cell centres in the world,
    the ground surface under each cell, the footprints of the static objects over the
    grid -- is computed once here; :meth:`frame` adds the agents and the visibility.
    Static objects outside the grid cannot hide cells in it from a sensor inside it
    (the grid is convex), so only those overlapping the grid are kept.

    Args:
        ls: the prepared scene (gives the sensor model too).
        local_from_world: ``(4, 4)`` (or SE(2) ``(3, 3)``) frame of the BEV grid.
        grid: the BEV raster.
        z_range_m, intensity_max: as :func:`sim.bev.project_points`.
    """

    def __init__(
        self,
        ls: LidarScene,
        local_from_world: np.ndarray,
        grid: BevGrid = PAPER_GRID,
        z_range_m: tuple[float, float] = DEFAULT_Z_RANGE_M,
        intensity_max: float = 1.0,
    ) -> None:
        if not z_range_m[1] > z_range_m[0] or not intensity_max > 0:
            raise ValueError(f"bad z_range_m {z_range_m} or intensity_max {intensity_max}")
        self.ls, self.grid = ls, grid
        self.z_range_m, self.intensity_max = z_range_m, intensity_max
        self.lfw = lfw = pose4(local_from_world)
        wfl = np.linalg.inv(lfw)
        n = grid.size_px
        centres = grid.cell_centres_local().reshape(-1, 2)
        self.wx = wfl[0, 0] * centres[:, 0] + wfl[0, 1] * centres[:, 1] + wfl[0, 3]
        self.wy = wfl[1, 0] * centres[:, 0] + wfl[1, 1] * centres[:, 1] + wfl[1, 3]
        res = ls.config.ground_res_m
        gh, gw = ls.ground_codes.shape
        gc = np.clip(((self.wx - ls.ground_origin_xy_m[0]) / res).astype(np.int64), 0, gw - 1)
        gr = np.clip(((self.wy - ls.ground_origin_xy_m[1]) / res).astype(np.int64), 0, gh - 1)
        self.code = ls.ground_codes[gr, gc]
        self.ground_z = ls.code_z_m[self.code]
        # Brightest surface within each cell (lane paint is thinner than a cell), from
        # SUBSAMPLES x SUBSAMPLES points per cell.
        k = SUBSAMPLES
        offs = ((np.arange(k) + 0.5) / k - 0.5) * grid.res_m
        ox, oy = np.meshgrid(offs, offs)
        lx = centres[:, 0, None] + ox.reshape(1, -1)
        ly = centres[:, 1, None] + oy.reshape(1, -1)
        sub_x = wfl[0, 0] * lx + wfl[0, 1] * ly + wfl[0, 3]
        sub_y = wfl[1, 0] * lx + wfl[1, 1] * ly + wfl[1, 3]
        sc = np.clip(((sub_x - ls.ground_origin_xy_m[0]) / res).astype(np.int64), 0, gw - 1)
        sr = np.clip(((sub_y - ls.ground_origin_xy_m[1]) / res).astype(np.int64), 0, gh - 1)
        sub = ls.ground_codes[sr, sc]
        same_z = ls.code_z_m[sub] == self.ground_z[:, None]  # the same surface level
        self.refl_max = np.where(same_z, ls.code_reflectivity[sub], 0.0).max(axis=1)
        self.raster_from_world = grid.raster_from_local @ _se2(lfw)
        # Static pieces whose bounding circle reaches the grid.
        centre_w = wfl[:2, 3]
        half_diag = grid.extent_m / np.sqrt(2.0)
        dist = np.linalg.norm(ls.rays.piece_centre - centre_w, axis=1) - ls.rays.piece_radius
        self.static = np.flatnonzero(dist <= half_diag)
        self.static_ids = np.full((n, n), -1, np.int32)
        z1 = ls.pieces_z_m[self.static, 1]
        for k in np.argsort(z1, kind="stable"):  # the tallest wins where they overlap
            self._fill(self.static_ids, ls.pieces_xy_m[self.static[k]], int(k))
        # Cells covered by objects standing on the ground (a tree crown does not hide
        # the ground under it from a sensor below the crown).
        self.static_standing = np.zeros((n, n), np.int32)
        for k in np.flatnonzero(ls.pieces_z_m[self.static, 0] <= STANDING_MAX_M):
            self._fill(self.static_standing, ls.pieces_xy_m[self.static[k]], 1)

    def _fill(self, ids: np.ndarray, poly: np.ndarray, value: int) -> None:
        m = self.raster_from_world
        pix = poly @ m[:2, :2].T + m[:2, 2] - 0.5  # cv2: pixel i's centre at i
        pts = np.round(pix * (1 << SHIFT_BITS)).astype(np.int32).reshape(-1, 1, 2)
        cv2.fillPoly(ids, [pts], value, cv2.LINE_8, SHIFT_BITS)

    def frame(
        self,
        agents: AgentBoxes | None,
        world_from_sensor: np.ndarray,
        *,
        exclude: int | None = None,
    ) -> np.ndarray:
        """``(3, H, W)`` float32 BEV frame seen from ``world_from_sensor`` (levelled)."""
        ls, grid = self.ls, self.grid
        cfg, rays = ls.config, ls.rays
        z_range_m, intensity_max = self.z_range_m, self.intensity_max
        agents = AgentBoxes.empty() if agents is None else agents
        if exclude is not None and not 0 <= exclude < len(agents):
            raise ValueError(f"exclude={exclude} is not an agent index in 0..{len(agents) - 1}")
        t = pose4(world_from_sensor)
        if abs(t[2, 0]) > 1e-3 or abs(t[2, 1]) > 1e-3:
            raise ValueError("world_from_sensor must be levelled (rotation about z only)")
        sx, sy, sz = t[:3, 3]
        lfw, n = self.lfw, grid.size_px
        wx, wy, code, ground_z = self.wx, self.wy, self.code, self.ground_z
        dx, dy = wx - sx, wy - sy
        r = np.hypot(dx, dy)
        az = np.arctan2(dy, dx)  # world azimuth
        z_local_of_world = lfw[2, 3]  # levelled: local z = world z + offset
        # Objects: the static pieces on the grid, then the agent boxes (minus the ego).
        keep = [k for k in range(len(agents)) if k != exclude]
        box = agents.corners_xy()[keep]
        bn, bc = edge_planes(box)
        st = self.static
        poly = np.concatenate([ls.pieces_xy_m[st], box])
        normals = np.concatenate([rays.piece_normals[st], bn])
        offsets = np.concatenate([rays.piece_offsets[st], bc])
        z0 = np.concatenate([ls.pieces_z_m[st, 0], agents.xyz_m[keep, 2]])
        z1 = np.concatenate([ls.pieces_z_m[st, 1], agents.xyz_m[keep, 2] + agents.size_m[keep, 2]])
        mat = np.concatenate([ls.pieces_material[st], agent_material(agents.agent_class[keep])])
        ids = self.static_ids.copy()
        standing = self.static_standing.copy()
        for j in np.argsort(z1[len(st) :], kind="stable"):
            self._fill(ids, box[j], len(st) + int(j))
            self._fill(standing, box[j], 1)
        obj_id = ids.reshape(-1)
        standing = standing.reshape(-1) > 0
        s_xy = np.array([sx, sy])
        # Polar horizon over AZ_BINS azimuths x range bins.
        r_max = min(float(r.max()) + RANGE_BIN_M, cfg.max_range_m)
        n_r = int(np.ceil(r_max / RANGE_BIN_M)) + 1
        horizon = np.full((n_r, AZ_BINS), -np.inf, np.float32)  # (range bin, azimuth bin)
        az_c = -np.pi + np.arange(AZ_BINS) * (2 * np.pi / AZ_BINS)  # the bins' rays
        ch = column_hits(
            poly, normals, offsets, s_xy, 0.0, np.cos(az_c), np.sin(az_c), cfg.max_range_m
        )
        if ch is not None:
            top = z1[ch.obj] - sz
            bottom_ok = z0[ch.obj] - sz <= 0  # floating objects (crowns) block nothing below
            slope = np.where(bottom_ok, top / ch.t_out, -np.inf)
            rbin = np.minimum(np.ceil(ch.t_out / RANGE_BIN_M).astype(np.int64), n_r - 1)
            np.maximum.at(horizon, (rbin, ch.col), slope.astype(np.float32))
            for i in range(1, n_r):  # running max along range (faster than ufunc.accumulate)
                np.maximum(horizon[i], horizon[i - 1], out=horizon[i])
        a_bin = np.round((az + np.pi) / (2 * np.pi / AZ_BINS)).astype(np.int64) % AZ_BINS
        r_bin = np.minimum((r / RANGE_BIN_M).astype(np.int64), n_r - 1)
        h_cell = horizon[r_bin, a_bin]
        el = rays.el
        tan_hi = np.tan(el[-1])
        down_tan = np.sort(np.tan(-el[el < 0]))  # ascending tan of the downward depression
        keep = 1.0 - cfg.dropout_prob
        f = cfg.incidence_floor
        step = rays.step_rad
        # Radial extent of a square cell seen from the sensor, and its mean chord.
        ul = (lfw[:2, :2] @ np.stack([dx, dy])) / np.maximum(r, 1e-6)  # radial unit, local axes
        extent = grid.res_m * (np.abs(ul[0]) + np.abs(ul[1]))
        chord = grid.res_m**2 / extent
        height = np.full(n * n, -np.inf)
        inten = np.zeros(n * n)
        density = np.zeros(n * n)

        def ring_returns(idx: np.ndarray, drop: np.ndarray) -> np.ndarray:
            """Expected returns in cells ``idx`` off a plane ``drop`` below the sensor."""
            rr, e = r[idx], extent[idx]
            lo = np.searchsorted(down_tan, drop / (rr + 0.5 * e), side="left")
            hi = np.searchsorted(down_tan, drop / np.maximum(rr - 0.5 * e, 1e-6), side="right")
            return np.maximum(hi - lo, 0) * chord[idx] / np.maximum(rr * step, 1e-6) * keep

        # Ground: under no object, inside the range, not below the horizon.
        g = np.flatnonzero((code > 0) & ~standing & (r > 0))
        drop_g = sz - ground_z[g]
        slant = np.hypot(r[g], drop_g)
        ok = (-drop_g / r[g] >= h_cell[g]) & (slant <= cfg.max_range_m) & (drop_g > 0)
        g, drop_g, slant = g[ok], drop_g[ok], slant[ok]
        n_g = ring_returns(g, drop_g)
        g_ok = n_g > 0
        g, drop_g, slant, n_g = g[g_ok], drop_g[g_ok], slant[g_ok], n_g[g_ok]
        height[g] = ground_z[g] + z_local_of_world
        inten[g] = (
            self.refl_max[g] * (f + (1 - f) * drop_g / slant) / (1 + slant / cfg.range_falloff_m)
        )
        density[g] = n_g
        # Objects: the roof when below the sensor and within the beams ...
        c = np.flatnonzero(obj_id >= 0)
        o = obj_id[c]
        rc = r[c]
        top_rel = z1[o] - sz
        scanned = np.minimum(top_rel, rc * tan_hi)  # no beam goes higher
        vis = (scanned / rc >= h_cell[c]) & (rc <= cfg.max_range_m)
        c, o, rc, top_rel = c[vis], o[vis], rc[vis], top_rel[vis]
        n_roof = np.where(top_rel < 0, ring_returns(c, np.maximum(-top_rel, 1e-6)), 0.0)
        roof = n_roof > 0
        refl = rays.reflectivity[mat[o]]
        slant_o = np.hypot(rc, top_rel)
        i_roof = refl * (f + (1 - f) * np.abs(top_rel) / slant_o)
        i_roof /= 1 + slant_o / cfg.range_falloff_m
        cr = c[roof]
        height[cr] = z1[o[roof]] + z_local_of_world
        inten[cr] = i_roof[roof]
        density[cr] = n_roof[roof]
        # ... and the near face: the cell where the ray towards an object cell enters
        # the object shows its wall up to the highest beam.
        ux, uy = dx[c] / rc, dy[c] / rc
        den = normals[o, :, 0] * ux[:, None] + normals[o, :, 1] * uy[:, None]
        num = offsets[o] - normals[o] @ s_xy
        with np.errstate(divide="ignore", invalid="ignore"):
            t_in = np.where(den < 0, num / den, -np.inf).max(axis=1)
        ex, ey = sx + t_in * ux + 1e-3 * ux, sy + t_in * uy + 1e-3 * uy  # just inside
        lx = lfw[0, 0] * ex + lfw[0, 1] * ey + lfw[0, 3]
        ly = lfw[1, 0] * ex + lfw[1, 1] * ey + lfw[1, 3]
        pc = np.floor(lx / grid.res_m + 0.5 * n).astype(np.int64)
        pr = np.floor(0.5 * n - ly / grid.res_m).astype(np.int64)
        on = (pc >= 0) & (pc < n) & (pr >= 0) & (pr < n) & np.isfinite(t_in)
        w_cell, first = np.unique((pr * n + pc)[on], return_index=True)
        ow = o[on][first]
        rw = np.maximum(r[w_cell], 1e-6)
        wall_top = np.minimum(z1[ow], sz + rw * tan_hi)
        n_wall = _beams_between(el, (z0[ow] - sz) / rw, (wall_top - sz) / rw)
        n_wall *= grid.res_m / np.maximum(rw * step, 1e-6) * keep
        ok = n_wall > 0
        w_cell, ow, rw, wall_top, n_wall = w_cell[ok], ow[ok], rw[ok], wall_top[ok], n_wall[ok]
        i_wall = rays.reflectivity[mat[ow]] * (f + (1 - f) * WALL_COS)
        i_wall /= 1 + np.hypot(rw, wall_top - sz) / cfg.range_falloff_m
        height[w_cell] = np.maximum(height[w_cell], wall_top + z_local_of_world)
        inten[w_cell] = np.maximum(inten[w_cell], i_wall)
        density[w_cell] += n_wall
        occupied = density > 0
        z0r, z1r = z_range_m
        out = np.zeros((3, n * n), np.float32)
        out[0] = np.where(occupied, np.clip((height - z0r) / (z1r - z0r), 0, 1), 0)
        out[1] = np.where(occupied, np.clip(inten / intensity_max, 0, 1), 0)
        out[2] = np.minimum(np.log1p(density) / np.log(DENSITY_LOG_BASE), 1)
        return out.reshape(3, n, n)


def analytic_bev(
    ls: LidarScene,
    agents: AgentBoxes | None,
    world_from_sensor: np.ndarray,
    local_from_world: np.ndarray,
    grid: BevGrid = PAPER_GRID,
    *,
    exclude: int | None = None,
    z_range_m: tuple[float, float] = DEFAULT_Z_RANGE_M,
    intensity_max: float = 1.0,
) -> np.ndarray:
    """One analytic BEV frame (see :class:`AnalyticRasterizer`; same channels and
    normalization as the LiDAR path).

    Returns:
        ``(3, H, W)`` float32 in [0, 1]: max height, max intensity, density.
    """
    rast = AnalyticRasterizer(ls, local_from_world, grid, z_range_m, intensity_max)
    return rast.frame(agents, world_from_sensor, exclude=exclude)


def _se2(t4: np.ndarray) -> np.ndarray:
    out = np.eye(3)
    out[:2, :2], out[:2, 2] = t4[:2, :2], t4[:2, 3]
    return out


def _beams_between(el: np.ndarray, slope_lo: np.ndarray, slope_hi: np.ndarray) -> np.ndarray:
    """Number of beams with ``tan(el)`` in ``[slope_lo, slope_hi]`` (fractional)."""
    t = np.tan(el)
    idx = np.arange(len(el), dtype=np.float64)
    lo = np.interp(np.nan_to_num(slope_lo, nan=0.0), t, idx, left=-0.5, right=len(el) - 0.5)
    hi = np.interp(np.nan_to_num(slope_hi, nan=0.0), t, idx, left=-0.5, right=len(el) - 0.5)
    return np.maximum(hi - lo, 0.0)


STATIC_MAP_EVERY = 5
"""Frames between the ego poses whose static views make up the analytic map ``M``."""


class AnalyticRenderer:
    """BEV frames, static map and drivable mask of one episode, drawn analytically.

    The counterpart of :class:`sim.samples.LidarRenderer` (same ``render`` interface):
    the ``tau`` BEV frames come from :class:`AnalyticRasterizer`; the static map ``M``
    is the max intensity of agent-free analytic frames from the ego's poses every
    :data:`STATIC_MAP_EVERY` frames while its sensor is on the sample's grid (the
    LiDAR path registers the whole episode's scans instead); ``D`` is the same mask.

    Args:
        files: the scenario (its ``static_scene.json``).
        tracks: the episode.
        windows: gives the grid.
        lidar: overrides of :class:`sim.lidar.LidarConfig` fields (the sensor model).
    """

    def __init__(self, files, tracks, windows, lidar: dict | None = None) -> None:
        from scenarios.scene import StaticScene
        from sim.drivable import road_polygons
        from sim.lidar import LidarConfig

        self.scene = StaticScene.load(files.static_scene)
        self.config = LidarConfig.from_dict(lidar or {})
        self.lidar_scene = LidarScene.build(self.scene, self.config)
        self.road = road_polygons(self.scene)
        self.tracks = tracks
        self.grid = windows.grid

    def _pose(self, ego: int, frame: int) -> np.ndarray:
        from sim.lidar import sensor_pose

        tr = self.tracks
        xyz = tr.xyz_m[ego, frame].astype(np.float64)
        return sensor_pose(xyz, float(tr.yaw_rad[ego, frame]), self.config)

    def render(self, w, cfg) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``bev (tau, 3, H, W)``, ``static_map (1, H, W)``, ``nondrivable (1, H, W)``."""
        from sim.conventions import invert_se2
        from sim.drivable import nondrivable_mask

        tr = self.tracks
        z = float(tr.xyz_m[w.ego, w.start, 2])
        local_from_world = np.linalg.inv(pose4(w.world_from_local, z))
        rast = AnalyticRasterizer(self.lidar_scene, local_from_world, self.grid)
        bev = np.empty((cfg.tau, 3, self.grid.size_px, self.grid.size_px), np.float32)
        for k, f in enumerate(range(w.start, w.start + cfg.tau)):
            boxes = AgentBoxes.from_tracks(tr, f)
            rows = np.flatnonzero(tr.valid[:, f])
            exclude = int(np.searchsorted(rows, w.ego))
            bev[k] = rast.frame(boxes, self._pose(w.ego, f), exclude=exclude)
        m = np.zeros((1, self.grid.size_px, self.grid.size_px), np.float32)
        half = 0.5 * self.grid.extent_m
        for f in np.flatnonzero(tr.valid[w.ego])[::STATIC_MAP_EVERY]:
            pose = self._pose(w.ego, int(f))
            local = local_from_world @ pose[:, 3]
            if max(abs(local[0]), abs(local[1])) < half:
                np.maximum(m[0], rast.frame(None, pose)[1], out=m[0])
        d = nondrivable_mask(self.road, invert_se2(w.world_from_local), self.grid)
        return bev, m, d
