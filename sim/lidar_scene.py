"""The LiDAR's sensor model and its per-scene preparation.

:class:`LidarConfig` is the sensor (beams, resolution, range, noise, reflectivities);
:class:`LidarScene` is a :class:`scenarios.scene.StaticScene` prepared once for fast
scans: the ground patches rasterized into a fine surface-code raster (material and
height per cell, drawn in priority order with ``cv2.fillPoly`` at sub-pixel precision),
the objects split into convex pieces, per-beam and per-azimuth trigonometry, and the
noise pools. :func:`ground_hits` casts the downward beams against the ground raster.
See :mod:`sim.lidar` for the whole scan.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass

import cv2
import numpy as np

from scenarios.dictio import check_fields
from scenarios.scene import Material, StaticScene
from sim.prisms import convex_pieces, edge_planes

DEFAULT_REFLECTIVITY: dict[str, float] = {
    "ASPHALT": 0.10,
    "LANE_PAINT": 0.70,
    "SIDEWALK": 0.32,
    "CURB": 0.38,
    "GRASS": 0.24,
    "BUILDING": 0.36,
    "VEHICLE": 0.28,
    "POLE": 0.45,
    "VEGETATION": 0.20,
    "PEDESTRIAN": 0.22,
}
"""Diffuse reflectivity in [0, 1] per :class:`scenarios.scene.Material` name."""

MAX_GROUND_CELLS = 64_000_000
"""Largest ground raster (cells) built for a scene; coarsen ``ground_res_m`` beyond it."""


@dataclass(frozen=True)
class LidarConfig:
    """Sensor model. Defaults approximate a Velodyne HDL-64E at 10 Hz.

    Attributes:
        num_beams: number of lasers.
        fov_up_deg: elevation of the highest beam (degrees, up positive).
        fov_down_deg: elevation of the lowest beam (degrees).
        beam_layout: "hdl64" (upper half of the beams spread over fov_up .. -8.33 deg,
            lower half over -8.83 .. fov_down, as the HDL-64E's two laser blocks) or
            "uniform".
        azimuth_step_deg: horizontal resolution; the number of columns is
            ``round(360 / azimuth_step_deg)`` and the step is adjusted to close the circle.
        max_range_m: returns beyond this slant range are dropped.
        min_range_m: returns closer than this are dropped (the sensor's blind zone).
        mount_height_m: sensor height above the ego box's bottom (roof centre).
        range_noise_m: standard deviation of the Gaussian range noise.
        dropout_prob: probability that any return is lost.
        low_intensity_threshold: returns with intensity below this are weak ...
        low_intensity_dropout_prob: ... and are lost with this probability instead.
        intensity_noise: standard deviation of additive intensity noise.
        incidence_floor: intensity factor ``f`` at grazing incidence (1 = no falloff).
        range_falloff_m: intensity decays as ``1 / (1 + range / range_falloff_m)``.
        ground_res_m: cell size of the ground material raster.
        reflectivity: ``(material name, reflectivity)`` pairs overriding
            :data:`DEFAULT_REFLECTIVITY`.
        noise_seed: seed of the noise pools (per-scan randomness comes from ``rng``).
        noise_pool_size: length of each noise pool; must exceed ``B * A``.
    """

    num_beams: int = 64
    fov_up_deg: float = 2.0
    fov_down_deg: float = -24.9
    beam_layout: str = "hdl64"
    azimuth_step_deg: float = 0.17
    max_range_m: float = 120.0
    min_range_m: float = 1.0
    mount_height_m: float = 1.8
    range_noise_m: float = 0.02
    dropout_prob: float = 0.05
    low_intensity_threshold: float = 0.02
    low_intensity_dropout_prob: float = 0.5
    intensity_noise: float = 0.02
    incidence_floor: float = 0.35
    range_falloff_m: float = 250.0
    ground_res_m: float = 0.1
    reflectivity: tuple[tuple[str, float], ...] = ()
    noise_seed: int = 0
    noise_pool_size: int = 1 << 19

    def __post_init__(self) -> None:
        if not 1 <= self.num_beams <= 128:
            raise ValueError(f"LidarConfig.num_beams must be in 1..128, got {self.num_beams}")
        if not self.fov_down_deg < self.fov_up_deg:
            raise ValueError(
                f"LidarConfig needs fov_down_deg < fov_up_deg, got "
                f"{self.fov_down_deg} and {self.fov_up_deg}"
            )
        if self.beam_layout not in ("hdl64", "uniform"):
            raise ValueError(
                f"LidarConfig.beam_layout {self.beam_layout!r} unknown; known: 'hdl64', 'uniform'"
            )
        if not 0.01 <= self.azimuth_step_deg <= 10.0:
            raise ValueError(
                f"LidarConfig.azimuth_step_deg must be in [0.01, 10], got {self.azimuth_step_deg}"
            )
        if not 0.0 <= self.min_range_m < self.max_range_m:
            raise ValueError(
                f"LidarConfig needs 0 <= min_range_m < max_range_m, got "
                f"{self.min_range_m}, {self.max_range_m}"
            )
        for name in ("dropout_prob", "low_intensity_dropout_prob", "incidence_floor"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"LidarConfig.{name} must be in [0, 1], got {getattr(self, name)}")
        if self.ground_res_m <= 0:
            raise ValueError(f"LidarConfig.ground_res_m must be > 0, got {self.ground_res_m}")
        for name, value in self.reflectivity:
            if name not in Material.__members__:
                raise ValueError(
                    f"LidarConfig.reflectivity names unknown material {name!r}; "
                    f"known: {list(Material.__members__)}"
                )
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"reflectivity of {name} must be in [0, 1], got {value}")
        if self.noise_pool_size < 2 * self.num_beams * self.num_azimuths:
            raise ValueError(
                f"LidarConfig.noise_pool_size {self.noise_pool_size} must be at least "
                f"{2 * self.num_beams * self.num_azimuths} (2 x rays per scan)"
            )

    @staticmethod
    def from_dict(d: Mapping, where: str | None = None) -> LidarConfig:
        """Build from a mapping, rejecting unknown keys by name (``where``: where ``d``
        came from, for the message)."""
        check_fields(LidarConfig, d, where=where)
        d = dict(d)
        if "reflectivity" in d:
            items = d["reflectivity"]
            items = items.items() if isinstance(items, Mapping) else items
            d["reflectivity"] = tuple((str(k), float(v)) for k, v in items)
        return LidarConfig(**d)

    @property
    def num_azimuths(self) -> int:
        return int(round(360.0 / self.azimuth_step_deg))

    def elevations_rad(self) -> np.ndarray:
        """``(B,)`` float64 beam elevations, ascending, radians."""
        b, up, down = self.num_beams, self.fov_up_deg, self.fov_down_deg
        if self.beam_layout == "uniform" or b < 4 or not down < -8.83 < -8.33 < up:
            el = np.linspace(down, up, b)
        else:
            upper = np.linspace(-8.33, up, b - b // 2)
            lower = np.linspace(down, -8.83, b // 2)
            el = np.concatenate([lower, upper])
        return np.deg2rad(el)

    def reflectivity_by_material(self) -> np.ndarray:
        """``(len(Material),)`` float32 reflectivity indexed by material value."""
        table = dict(DEFAULT_REFLECTIVITY)
        table.update(dict(self.reflectivity))
        return np.array([table[m.name] for m in Material], dtype=np.float32)


@dataclass(frozen=True)
class RayTable:
    """Per-beam and per-azimuth trigonometry plus static-piece planes (precomputed)."""

    el: np.ndarray  # (B,) float64 ascending
    tan_el: np.ndarray  # (B,) float32
    inv_tan_el: np.ndarray  # (B,) float64 (inf at el = 0)
    inv_tan_el32: np.ndarray  # (B,) float32
    cos_el: np.ndarray  # (B,) float32
    sec_el: np.ndarray  # (B,) float32
    sin_abs_el: np.ndarray  # (B,) float32
    az: np.ndarray  # (A,) float64 sensor-frame azimuth of each column, in [-pi, pi)
    cos_az: np.ndarray  # (A,) float32
    sin_az: np.ndarray  # (A,) float32
    step_rad: float
    piece_normals: np.ndarray  # (S, 4, 2)
    piece_offsets: np.ndarray  # (S, 4)
    piece_centre: np.ndarray  # (S, 2)
    piece_radius: np.ndarray  # (S,)
    reflectivity: np.ndarray  # (len(Material),) float32
    first_up_beam: int  # index of the first beam with elevation > 0

    @staticmethod
    def build(config: LidarConfig, pieces: np.ndarray) -> RayTable:
        el = config.elevations_rad()
        n_az = config.num_azimuths
        step = 2.0 * np.pi / n_az
        az = -np.pi + step * np.arange(n_az)
        with np.errstate(divide="ignore"):
            inv_tan = 1.0 / np.tan(el)
        normals, offsets = edge_planes(pieces)
        centre = pieces.mean(axis=1) if len(pieces) else np.zeros((0, 2))
        radius = (
            np.linalg.norm(pieces - centre[:, None], axis=-1).max(axis=1)
            if len(pieces)
            else np.zeros(0)
        )
        return RayTable(
            el=el,
            tan_el=np.tan(el).astype(np.float32),
            inv_tan_el=inv_tan,
            inv_tan_el32=inv_tan.astype(np.float32),
            cos_el=np.cos(el).astype(np.float32),
            sec_el=(1.0 / np.cos(el)).astype(np.float32),
            sin_abs_el=np.abs(np.sin(el)).astype(np.float32),
            az=az,
            cos_az=np.cos(az).astype(np.float32),
            sin_az=np.sin(az).astype(np.float32),
            step_rad=step,
            piece_normals=normals,
            piece_offsets=offsets,
            piece_centre=centre,
            piece_radius=radius,
            reflectivity=config.reflectivity_by_material(),
            first_up_beam=int(np.searchsorted(el, 0.0, side="right")),
        )


def _read_only(a: np.ndarray) -> np.ndarray:
    a.flags.writeable = False
    return a


def _level_factors(code_z: np.ndarray, levels: np.ndarray, sensor_z: float) -> list[np.ndarray]:
    """Per level, ``(n_codes,)`` float32 factors turning a plane distance into a hit distance.

    A ray crossing the plane ``z = L`` at horizontal distance ``d_L`` over a surface of
    height ``z_c`` (every level is tried, highest first; the smallest distance wins):

    * ``z_c < L`` or no surface: it goes on (factor inf);
    * ``z_c = L``: it hits the surface there (factor 1);
    * ``z_c > L``: it crossed that surface's vertical face (a curb) on its way down
      from ``z_c`` to ``L``; the hit is put half-way, at ``(d_{z_c} + d_L) / 2``
      (factor ``(1 + (s - z_c) / (s - L)) / 2``, ``s`` the sensor height), which lies
      on the ray at height ``(z_c + L) / 2``.
    """
    out = []
    for level in levels:
        ratio = np.clip((sensor_z - code_z) / max(sensor_z - level, 1e-6), 0.0, 1.0)
        f = np.where(code_z > level + 1e-6, 0.5 * (1.0 + ratio), 1.0)
        f = np.where(code_z >= level - 1e-6, f, np.inf)
        f[0] = np.inf  # code 0: no surface
        out.append(f.astype(np.float32))
    return out


@dataclass(frozen=True)
class LidarScene:
    """A :class:`StaticScene` prepared for fast scans (build once per scene).

    Attributes:
        config: the sensor model.
        ground_codes: ``(Hg, Wg)`` uint8 surface code per cell (0 = nothing); row =
            ``(y - origin_y) / res``, col = ``(x - origin_x) / res``.
        ground_origin_xy_m: ``(2,)`` world coordinates of the raster's corner.
        code_z_m, code_material, code_reflectivity: ``(n_codes,)`` look-up tables.
        levels_m: ``(L,)`` distinct surface heights, descending.
        pieces_xy_m: ``(S, 4, 2)`` convex pieces of the static objects.
        pieces_z_m: ``(S, 2)`` bottom and top heights.
        pieces_material: ``(S,)`` int64 material.
        rays: per-beam / per-azimuth trigonometry and static-piece planes.
        noise_normal, noise_uniform: read-only pools of standard normals and uniforms
            (see :mod:`sim.lidar`).
    """

    config: LidarConfig
    ground_codes: np.ndarray
    ground_origin_xy_m: np.ndarray
    code_z_m: np.ndarray
    code_material: np.ndarray
    code_reflectivity: np.ndarray
    levels_m: np.ndarray
    pieces_xy_m: np.ndarray
    pieces_z_m: np.ndarray
    pieces_material: np.ndarray
    rays: RayTable = dataclasses.field(repr=False, default=None)
    noise_normal: np.ndarray = dataclasses.field(repr=False, default=None)
    noise_uniform: np.ndarray = dataclasses.field(repr=False, default=None)

    @staticmethod
    def build(scene: StaticScene, config: LidarConfig | None = None) -> LidarScene:
        """Rasterize the ground patches and split the objects into convex pieces."""
        config = config or LidarConfig()
        refl = config.reflectivity_by_material()
        pts = [np.asarray(g.polygon_xy_m).reshape(-1, 2) for g in scene.ground]
        pts += [np.asarray(o.polygon_xy_m).reshape(-1, 2) for o in scene.objects]
        bounds = np.asarray(scene.bounds_xy_m, dtype=np.float64)
        if pts and (bounds.shape != (2, 2) or not np.all(bounds[1] > bounds[0])):
            allp = np.concatenate(pts)
            bounds = np.stack([allp.min(0), allp.max(0)])
        if bounds.shape != (2, 2) or not np.all(np.isfinite(bounds)):
            raise ValueError(f"scene bounds must be finite (2, 2), got {bounds!r}")
        res = config.ground_res_m
        inner = np.ceil((bounds[1] - bounds[0]) / res).astype(int)
        # A void margin as wide as the sensor's range lets ground look-ups from inside
        # the bounds skip index clipping; scenes too large for it get a thin margin.
        margin = int(np.ceil(config.max_range_m / res)) + 2
        if (inner[0] + 2 * margin) * (inner[1] + 2 * margin) > MAX_GROUND_CELLS:
            margin = 2
        origin = bounds[0] - margin * res
        size = inner + 2 * margin
        if size[0] * size[1] > MAX_GROUND_CELLS:
            raise ValueError(
                f"ground raster of {size[0]} x {size[1]} cells at {res} m exceeds "
                f"{MAX_GROUND_CELLS}; raise LidarConfig.ground_res_m"
            )
        codes = np.zeros((int(size[1]), int(size[0])), np.uint8)
        table: dict[tuple[int, float], int] = {}
        shift = 8
        for g in sorted(scene.ground, key=lambda g: g.priority):  # stable: file order ties
            key = (int(g.material), round(float(g.z_m), 4))
            if key not in table:
                if len(table) >= 255:
                    raise ValueError("more than 255 distinct (material, height) ground surfaces")
                table[key] = len(table) + 1
            poly = (np.asarray(g.polygon_xy_m, dtype=np.float64) - origin) / res - 0.5
            pix = np.round(poly * (1 << shift)).astype(np.int32).reshape(-1, 1, 2)
            cv2.fillPoly(codes, [pix], int(table[key]), lineType=cv2.LINE_8, shift=shift)
        code_z = np.zeros(len(table) + 1, np.float64)
        code_mat = np.zeros(len(table) + 1, np.int64)
        for (mat, z), code in table.items():
            code_z[code], code_mat[code] = z, mat
        code_refl = refl[code_mat].copy()
        code_refl[0] = 0.0
        levels = np.unique(code_z[1:])[::-1].copy() if table else np.zeros(0)
        pieces, zs, mats = [], [], []
        for o in scene.objects:
            if not o.z1_m > o.z0_m:
                raise ValueError(f"object {o.kind!r} needs z1_m > z0_m, got {o.z0_m}, {o.z1_m}")
            for piece in convex_pieces(o.polygon_xy_m):
                pieces.append(piece)
                zs.append((o.z0_m, o.z1_m))
                mats.append(int(o.material))
        rng = np.random.default_rng(config.noise_seed)
        pieces_arr = np.asarray(pieces, np.float64).reshape(-1, 4, 2)
        return LidarScene(
            config=config,
            ground_codes=codes,
            ground_origin_xy_m=origin,
            code_z_m=code_z,
            code_material=code_mat,
            code_reflectivity=code_refl,
            levels_m=levels,
            pieces_xy_m=pieces_arr,
            pieces_z_m=np.asarray(zs, np.float64).reshape(-1, 2),
            pieces_material=np.asarray(mats, np.int64),
            rays=RayTable.build(config, pieces_arr),
            noise_normal=_read_only(rng.standard_normal(config.noise_pool_size, dtype=np.float32)),
            noise_uniform=_read_only(rng.random(config.noise_pool_size, dtype=np.float32)),
        )


def ground_hits(
    ls: LidarScene,
    sx: float,
    sy: float,
    sz: float,
    cw: np.ndarray,
    sw: np.ndarray,
    into: tuple[np.ndarray, np.ndarray] | None = None,
):
    """Ground hits of the downward beams: (beam indices, t (G, A), code (G, A)) or None.

    With ``into`` (two ``(B, A)`` range images, float32 and uint8) the hits are
    written into their rows of the returned beams, and t and code are views of them.

    For each surface level (highest first) the ray's crossing of the plane ``z = level``
    is looked up in the code raster; ``RayTable``-style factors (1 = surface there is at
    least that high, inf = not) turn the look-up into a distance, and the smallest
    distance over the levels is the first hit. The per-ray work is one compiled pass
    (:func:`sim.lidar_kernels.ground_image`); the per-beam set-up is done here.
    """
    from sim.lidar_kernels import ground_image

    cfg, rays = ls.config, ls.rays
    if len(ls.levels_m) == 0:
        return None
    down = np.flatnonzero(rays.el < 0)
    tan_down = np.tan(-rays.el[down])
    ring_low = (sz - ls.levels_m[-1]) / tan_down
    keep = (ring_low > 0) & (ring_low / np.cos(rays.el[down]) <= cfg.max_range_m)
    beams = down[keep]
    if len(beams) == 0:
        return None
    tan_b = tan_down[keep]
    res = cfg.ground_res_m
    hg, wg = ls.ground_codes.shape
    cx = np.float32((sx - ls.ground_origin_xy_m[0]) / res)
    cy = np.float32((sy - ls.ground_origin_xy_m[1]) / res)
    d = (sz - ls.levels_m[:, None]) / tan_b[None, :]  # (L, G) distance to each plane z = level
    active = ~np.all(d <= 0, axis=1)
    if not active.any():
        return None
    dcell = (np.maximum(d, 0.0) / res).astype(np.float32)
    dd = np.where(d > 0, d, np.inf).astype(np.float32)
    factors = np.stack(_level_factors(ls.code_z_m, ls.levels_m, sz))
    b0, b1 = beams[0], beams[-1] + 1
    assert len(beams) == b1 - b0, "downward beams are contiguous (ascending elevation)"
    if into is None:
        t_best = np.empty((len(beams), len(cw)), np.float32)
        code_best = np.empty((len(beams), len(cw)), np.uint8)
    else:
        t_best, code_best = into[0][b0:b1], into[1][b0:b1]
    ground_image(
        ls.ground_codes.reshape(-1), wg, hg, cx, cy, dcell, dd, active, factors,
        cw, sw, t_best, code_best,
    )  # fmt: skip
    return beams, t_best, code_best
