"""Top-down (BEV) projection of point clouds, as the DROGON paper's preprocessing.

Every window of frames is transformed into the ego's local frame at the window's first
frame (``t = t0 - tau + 1``) and projected onto a :class:`sim.conventions.BevGrid`
(H = W = 160 cells of 0.5 m in the paper). Each cell holds three channels, each in
[0, 1]:

0. **max height**: ``clip((z - z_min) / (z_max - z_min), 0, 1)``, maximum over the
   cell's points. Points below ``z_min`` still count (for intensity and density) but
   contribute height 0, the same value as an empty cell; points above ``z_max`` give 1.
1. **max intensity**: ``clip(intensity / intensity_max, 0, 1)``, maximum over the points.
2. **density**: ``min(1, log(N + 1) / log(64))`` with ``N`` the cell's point count.

Empty cells are 0 in every channel; an empty cloud gives an all-zero image. Synthetic
scans (:mod:`sim.lidar`) and real clouds (arrays or ``.ply`` files via :mod:`sim.ply`)
go through the same functions.

Local frame: origin at the ego centre, +x along the ego heading, +y left, z up with
``z = 0`` on the ground under the ego (the sensor frame shifted down by its mount
height unless a ``local_from_world`` is given).

The static map ``M`` (``C_M = 1``) is the max intensity of the registered static points
(dynamic agents removed). :class:`StaticMapAccumulator` registers a whole episode once
in a world raster and crops each sample's window out of it with ``cv2.warpAffine``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from scenarios.dictio import check_fields
from sim.conventions import BevGrid

DEFAULT_Z_RANGE_M = (-1.0, 4.0)
"""Height range mapped onto [0, 1] (local frame, ground under the ego at 0)."""

PAPER_GRID = BevGrid(160, 0.5)
"""The paper's raster: 160 x 160 cells of 0.5 m."""

DENSITY_LOG_BASE = 64
"""Density = log(N + 1) / log(64), as the paper."""


@dataclass(frozen=True)
class BevConfig:
    """BEV projection settings (record them with a dataset).

    Attributes:
        size_px: cells per side (paper: 160).
        res_m: cell size (paper: 0.5 m).
        z_min_m, z_max_m: height range normalized onto [0, 1] (local frame).
        intensity_max: intensity that maps to 1 (1.0 for [0, 1] clouds, 255 for 8-bit).
    """

    size_px: int = 160
    res_m: float = 0.5
    z_min_m: float = DEFAULT_Z_RANGE_M[0]
    z_max_m: float = DEFAULT_Z_RANGE_M[1]
    intensity_max: float = 1.0

    def __post_init__(self) -> None:
        BevGrid(self.size_px, self.res_m)  # validates size and resolution
        if not self.z_max_m > self.z_min_m:
            raise ValueError(
                f"BevConfig needs z_max_m > z_min_m, got {self.z_min_m}, {self.z_max_m}"
            )
        if not self.intensity_max > 0:
            raise ValueError(f"BevConfig.intensity_max must be > 0, got {self.intensity_max}")

    @property
    def grid(self) -> BevGrid:
        return BevGrid(self.size_px, self.res_m)

    @property
    def z_range_m(self) -> tuple[float, float]:
        return (self.z_min_m, self.z_max_m)

    @staticmethod
    def from_dict(d: Mapping, where: str | None = None) -> BevConfig:
        """Build from a mapping, rejecting unknown keys by name (``where``: where ``d``
        came from, for the message)."""
        check_fields(BevConfig, d, where=where)
        return BevConfig(**d)


# --------------------------------------------------------------------------- inputs


def check_points(points: np.ndarray, name: str = "points") -> np.ndarray:
    """Validate a cloud: ``(N, 3)`` or ``(N, >=4)`` finite numbers -> ``(N, 4)`` float32.

    A cloud without intensity gets intensity 0. Raises ValueError naming the problem.
    """
    p = np.asarray(points)
    if p.ndim != 2 or p.shape[1] < 3:
        raise ValueError(
            f"{name} must have shape (N, 3) or (N, 4) [x, y, z, intensity], got {p.shape}"
        )
    if not np.issubdtype(p.dtype, np.number):
        raise ValueError(f"{name} must be numeric, got dtype {p.dtype}")
    p = p[:, :4].astype(np.float32, copy=False)
    bad = ~np.isfinite(p)
    if bad.any():
        rows = np.flatnonzero(bad.any(axis=1))
        raise ValueError(
            f"{name} has {len(rows)} point(s) with NaN or inf (first at row {rows[0]}: "
            f"{p[rows[0]].tolist()}); drop them before projecting"
        )
    if p.shape[1] == 3:
        p = np.concatenate([p, np.zeros((len(p), 1), np.float32)], axis=1)
    return p


def load_cloud(cloud: np.ndarray | str | Path, intensity_field: str | None = "auto") -> np.ndarray:
    """An array or a ``.ply`` path -> validated ``(N, 4)`` float32 cloud."""
    if isinstance(cloud, (str, Path)):
        from sim.ply import read_points

        return check_points(read_points(cloud, intensity_field=intensity_field), str(cloud))
    return check_points(cloud)


def pose4(world_from_local: np.ndarray, z_m: float = 0.0) -> np.ndarray:
    """A 3x3 SE(2) transform plus a height -> 4x4 rigid transform (a 4x4 passes through)."""
    t = np.asarray(world_from_local, dtype=np.float64)
    if t.shape == (4, 4):
        return t
    if t.shape != (3, 3):
        raise ValueError(f"pose must be (3, 3) SE(2) or (4, 4), got shape {t.shape}")
    out = np.eye(4)
    out[:2, :2] = t[:2, :2]
    out[:2, 3] = t[:2, 2]
    out[2, 3] = z_m
    return out


def transform_cloud(points: np.ndarray, to_from: np.ndarray) -> np.ndarray:
    """Apply a 4x4 rigid transform to the xyz of an ``(N, 4)`` cloud (intensity kept)."""
    t = np.asarray(to_from, dtype=np.float64)
    m = np.eye(4, dtype=np.float32)
    m[:3, :3] = t[:3, :3]
    out = np.ascontiguousarray(points, dtype=np.float32) @ m.T  # intensity passes through
    out += np.append(t[:3, 3], 0.0).astype(np.float32)
    return out


# --------------------------------------------------------------------------- projection


def _affine(p: np.ndarray, coef: np.ndarray) -> np.ndarray:
    """``coef[0] x + coef[1] y + coef[2] z + coef[3]`` per point (float32, zero terms skipped)."""
    out = None
    for j in range(3):
        if coef[j] != 0.0:
            term = p[:, j] * np.float32(coef[j])
            out = term if out is None else np.add(out, term, out=out)
    if out is None:
        out = np.zeros(len(p), np.float32)
    out += np.float32(coef[3])
    return out


def _cells(p: np.ndarray, grid: BevGrid, local_from_points: np.ndarray | None) -> np.ndarray:
    """Flat index of each point's cell in the grid padded by one cell on every side.

    Points outside the grid land in the padding (crop it off with :func:`_crop`); the
    padding spares the inside test.
    """
    n = grid.size_px
    t = np.eye(4) if local_from_points is None else local_from_points
    inv, half = 1.0 / grid.res_m, 0.5 * n + 1.0
    cu = t[0] * inv
    cu[3] += half  # padded column = x / res + n / 2 + 1
    cv = t[1] * -inv
    cv[3] += half  # padded row = n / 2 + 1 - y / res (+y is up)
    u, v = _affine(p, cu), _affine(p, cv)
    np.clip(u, 0.0, n + 1.0, out=u)  # >= 0 first, so that truncation is the floor
    np.clip(v, 0.0, n + 1.0, out=v)
    idx = v.astype(np.int32)
    idx *= n + 2
    idx += u.astype(np.int32)
    return idx


def _crop(flat: np.ndarray, n: int) -> np.ndarray:
    """``(..., (n + 2) ** 2)`` padded cells -> ``(..., n, n)`` grid cells."""
    return flat.reshape(flat.shape[:-1] + (n + 2, n + 2))[..., 1:-1, 1:-1]


def project_points(
    points_xyz_i: np.ndarray,
    grid: BevGrid = PAPER_GRID,
    z_range_m: tuple[float, float] = DEFAULT_Z_RANGE_M,
    intensity_max: float = 1.0,
    *,
    local_from_points: np.ndarray | None = None,
) -> np.ndarray:
    """Project one cloud onto the BEV grid.

    Args:
        points_xyz_i: ``(N, 4)`` (or ``(N, 3)``, intensity 0) x, y, z, intensity in the
            **local** frame (metres), or in any frame given ``local_from_points``.
            N = 0 is valid and gives zeros.
        grid: the raster (see :class:`sim.conventions.BevGrid` for its orientation).
        z_range_m: heights mapped to 0 and 1.
        intensity_max: intensity mapped to 1.
        local_from_points: optional ``(4, 4)`` rigid transform into the local frame,
            applied on the fly (same result as :func:`transform_cloud` first).

    Returns:
        ``(3, H, W)`` float32 in [0, 1]: max height, max intensity, density.
    """
    if not z_range_m[1] > z_range_m[0]:
        raise ValueError(f"z_range_m must be (min, max) with max > min, got {z_range_m}")
    if not intensity_max > 0:
        raise ValueError(f"intensity_max must be > 0, got {intensity_max}")
    p = check_points(points_xyz_i, "points_xyz_i")
    t = None if local_from_points is None else pose4(local_from_points)
    n = grid.size_px
    out = np.zeros((2, (n + 2) ** 2), np.float32)  # padded: outside points go to the rim
    count = np.zeros((n + 2) ** 2, np.int64)
    if len(p):
        _project_into(p, grid, t, z_range_m, intensity_max, out[0], out[1], count)
    dens = np.minimum(np.log1p(count) * (1.0 / np.log(DENSITY_LOG_BASE)), 1.0)
    img = np.concatenate([out, dens.astype(np.float32)[None]])
    return np.ascontiguousarray(_crop(img, n))


def _project_into(p, grid, t, z_range_m, intensity_max, out_h, out_i, count) -> None:
    """Scatter a checked ``(N, 4)`` cloud into padded max-height, max-intensity and
    count rasters (one compiled pass, :func:`sim.lidar_kernels.project_cells`)."""
    from sim.lidar_kernels import project_cells

    n = grid.size_px
    t = np.eye(4) if t is None else t
    inv, half = 1.0 / grid.res_m, 0.5 * n + 1.0
    cu = t[0] * inv
    cu[3] += half  # padded column = x / res + n / 2 + 1
    cv = t[1] * -inv
    cv[3] += half  # padded row = n / 2 + 1 - y / res (+y is up)
    z0, z1 = z_range_m
    ch = t[2] / (z1 - z0)
    ch[3] -= z0 / (z1 - z0)  # (z_local - z0) / (z1 - z0)
    rows = [np.asarray(c, np.float32) for c in (cu, cv, ch)]
    project_cells(
        p[:, 0], p[:, 1], p[:, 2], p[:, 3], *rows, np.float32(1.0 / intensity_max), n,
        out_h, out_i, count,
    )  # fmt: skip


def default_local_from_world(world_from_sensor: np.ndarray, sensor_height_m: float) -> np.ndarray:
    """4x4 local_from_world: the levelled sensor frame, ``sensor_height_m`` lower.

    Roll and pitch are dropped (the local frame keeps z up); the yaw is the sensor's.
    """
    t = pose4(world_from_sensor)
    yaw = np.arctan2(t[1, 0], t[0, 0])
    c, s = np.cos(yaw), np.sin(yaw)
    world_from_local = np.array(
        [
            [c, -s, 0, t[0, 3]],
            [s, c, 0, t[1, 3]],
            [0, 0, 1, t[2, 3] - sensor_height_m],
            [0, 0, 0, 1],
        ]
    )
    return np.linalg.inv(world_from_local)


def bev_window(
    clouds_sensor: Sequence[np.ndarray | str | Path],
    world_from_sensor: np.ndarray,
    grid: BevGrid = PAPER_GRID,
    *,
    start: int = 0,
    length: int | None = None,
    local_frame_index: int = 0,
    local_from_world: np.ndarray | None = None,
    sensor_height_m: float = 1.8,
    sensor_z_m: np.ndarray | float = 0.0,
    z_range_m: tuple[float, float] = DEFAULT_Z_RANGE_M,
    intensity_max: float = 1.0,
    intensity_field: str | None = "auto",
) -> np.ndarray:
    """BEV frames of a window, all in the local frame of one of its frames.

    Args:
        clouds_sensor: the episode's clouds (arrays ``(N_i, 3|4)`` or ``.ply`` paths),
            each in its sensor frame. Frames ``start .. start + length - 1`` are used.
        world_from_sensor: ``(T, 4, 4)`` sensor poses, or ``(T, 3, 3)`` SE(2) poses with
            the sensor heights in ``sensor_z_m``; one per cloud.
        grid: the BEV raster.
        start, length: the window inside the episode (``length`` None = to the end).
        local_frame_index: which frame of the window defines the local frame (the
            paper: 0, i.e. ``t0 - tau + 1``).
        local_from_world: ``(4, 4)`` (or SE(2) ``(3, 3)``, z = 0) local frame; default:
            the levelled sensor frame of that frame, ``sensor_height_m`` lower.
        sensor_height_m: sensor height above the ground (for the default local frame).
        sensor_z_m: ``(T,)`` or scalar sensor heights for ``(T, 3, 3)`` poses.
        z_range_m, intensity_max: see :func:`project_points`.
        intensity_field: ``.ply`` field read as intensity (see :func:`sim.ply.read_points`).

    Returns:
        ``(length, 3, H, W)`` float32 in [0, 1].
    """
    poses = np.asarray(world_from_sensor, dtype=np.float64)
    if poses.ndim != 3 or poses.shape[1:] not in ((4, 4), (3, 3)):
        raise ValueError(f"world_from_sensor must be (T, 4, 4) or (T, 3, 3), got {poses.shape}")
    if len(poses) != len(clouds_sensor):
        raise ValueError(
            f"{len(clouds_sensor)} clouds but {len(poses)} poses; give one pose per cloud"
        )
    num = len(clouds_sensor)
    length = num - start if length is None else length
    if length < 1 or start < 0 or start + length > num:
        raise ValueError(
            f"window of {length} frames from frame {start} does not fit an episode of "
            f"{num} frames (needs 0 <= start and start + length <= {num})"
        )
    if not 0 <= local_frame_index < length:
        raise ValueError(
            f"local_frame_index {local_frame_index} outside the window 0..{length - 1}"
        )
    if poses.shape[1] == 3:
        z = np.broadcast_to(np.asarray(sensor_z_m, dtype=np.float64), (num,))
        poses = np.stack([pose4(p, zi) for p, zi in zip(poses, z, strict=True)])
    if not np.all(np.isfinite(poses)):
        raise ValueError("world_from_sensor contains NaN or inf")
    if local_from_world is None:
        local_from_world = default_local_from_world(
            poses[start + local_frame_index], sensor_height_m
        )
    local_from_world = pose4(local_from_world)
    out = np.empty((length, 3, grid.size_px, grid.size_px), np.float32)
    for k in range(length):
        pts = load_cloud(clouds_sensor[start + k], intensity_field)
        t = local_from_world @ poses[start + k]
        out[k] = project_points(pts, grid, z_range_m, intensity_max, local_from_points=t)
    return out


# --------------------------------------------------------------------------- static map


def static_map(
    clouds_world_static: Sequence[np.ndarray],
    local_from_world: np.ndarray,
    grid: BevGrid = PAPER_GRID,
    *,
    intensity_max: float = 1.0,
) -> np.ndarray:
    """The paper's map ``M`` from world-frame static clouds, the direct way.

    Args:
        clouds_world_static: ``(N_i, 4)`` world-frame clouds with dynamic agents removed.
        local_from_world: ``(3, 3)`` SE(2) or ``(4, 4)`` transform of the sample's frame.
        grid: the BEV raster.
        intensity_max: intensity mapped to 1.

    Returns:
        ``(1, H, W)`` float32: max intensity of the static points in each cell (0 = none).
    """
    t = pose4(local_from_world)
    n = grid.size_px
    out = np.zeros((n + 2) ** 2, np.float32)  # padded: outside points go to the rim
    for i, c in enumerate(clouds_world_static):
        p = check_points(c, f"clouds_world_static[{i}]")
        if len(p) == 0:
            continue
        idx = _cells(p, grid, t)
        np.maximum.at(out, idx, np.clip(p[:, 3] / np.float32(intensity_max), 0, 1))
    return np.ascontiguousarray(_crop(out, n))[None]


class StaticMapAccumulator:
    """Max-intensity raster of an episode's static points in the world frame.

    Register every frame once with :meth:`add`, then :meth:`crop` each sample's map.
    The world raster is ``oversample`` times finer than the BEV grid; a crop samples it
    (nearest, ``cv2.warpAffine``) on a local raster ``supersample`` times finer than
    the BEV grid and max-pools ``supersample x supersample`` blocks, so a BEV cell
    holds the max over the world cells it overlaps, at any rotation. Compared with
    :func:`static_map` on the same points, a cell can differ where a world cell
    straddles its border (values up to one world cell away are included, sparse
    border points can be missed).

    Args:
        bounds_xy_m: ``(2, 2)`` [[xmin, ymin], [xmax, ymax]] world area to keep.
        grid: the BEV raster the crops are made for.
        oversample: world cells per BEV cell side (>= 1).
        supersample: crop samples per BEV cell side (>= oversample).
        intensity_max: intensity mapped to 1.
    """

    def __init__(
        self,
        bounds_xy_m: np.ndarray,
        grid: BevGrid = PAPER_GRID,
        oversample: int = 2,
        supersample: int = 4,
        intensity_max: float = 1.0,
    ) -> None:
        b = np.asarray(bounds_xy_m, dtype=np.float64)
        if b.shape != (2, 2) or not np.all(np.isfinite(b)) or not np.all(b[1] > b[0]):
            raise ValueError(
                f"bounds_xy_m must be finite [[xmin, ymin], [xmax, ymax]], got {b.tolist()}"
            )
        if oversample < 1 or supersample < oversample:
            raise ValueError(
                f"need 1 <= oversample <= supersample, got {oversample} and {supersample}"
            )
        self.grid, self.oversample, self.intensity_max = grid, int(oversample), float(intensity_max)
        self.supersample = int(supersample)
        self.res_m = grid.res_m / oversample
        self.origin_xy_m = b[0]
        w, h = np.ceil((b[1] - b[0]) / self.res_m).astype(int)
        if w * h > 100_000_000:
            raise ValueError(
                f"static map raster of {w} x {h} cells is too large; shrink bounds_xy_m"
            )
        self.raster = np.zeros((int(h), int(w)), np.float32)  # row = (y - ymin) / res
        self.num_points = 0

    def add(self, points_world: np.ndarray) -> None:
        """Register ``(N, 4)`` world-frame static points (N = 0 is fine)."""
        p = check_points(points_world, "points_world")
        if len(p) == 0:
            return
        from sim.lidar_kernels import raster_max

        self.num_points += raster_max(
            p[:, 0], p[:, 1], p[:, 3],
            np.float32(self.origin_xy_m[0]), np.float32(self.origin_xy_m[1]),
            np.float32(1.0 / self.res_m), np.float32(self.intensity_max), self.raster,
        )  # fmt: skip

    def crop(self, local_from_world: np.ndarray) -> np.ndarray:
        """``(1, H, W)`` float32 map in the frame ``local_from_world`` (3x3 or 4x4)."""
        t = pose4(local_from_world)
        world_from_local = np.linalg.inv(t)
        k, n = self.supersample, self.grid.size_px
        fine = BevGrid(n * k, self.grid.res_m / k)
        # fine local pixel (cv2 centre convention: index i at i) -> world -> world pixel
        a = np.eye(3)
        a[:2, 2] = 0.5
        local_from_pix = fine.local_from_raster @ a
        w3 = np.eye(3)
        w3[:2, :2], w3[:2, 2] = world_from_local[:2, :2], world_from_local[:2, 3]
        pix_from_world = np.array(
            [
                [1 / self.res_m, 0, -self.origin_xy_m[0] / self.res_m - 0.5],
                [0, 1 / self.res_m, -self.origin_xy_m[1] / self.res_m - 0.5],
                [0, 0, 1],
            ]
        )
        m = (pix_from_world @ w3 @ local_from_pix)[:2].astype(np.float64)
        warped = cv2.warpAffine(
            self.raster,
            m,
            (n * k, n * k),
            flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=0.0,
        )
        from sim.lidar_kernels import block_max

        out = np.empty((1, n, n), np.float32)
        block_max(warped, k, out[0])  # max over each k x k block
        return out


def points_in_boxes(
    points_xyz: np.ndarray,
    centre_xyz_m: np.ndarray,
    yaw_rad: np.ndarray,
    size_m: np.ndarray,
    margin_m: float = 0.2,
) -> np.ndarray:
    """``(N,)`` bool: points inside any of ``K`` boxes (for removing dynamic agents).

    Args:
        points_xyz: ``(N, >=3)`` points, same frame as the boxes.
        centre_xyz_m: ``(K, 3)`` box centre x, y and **bottom** z.
        yaw_rad: ``(K,)`` box headings.
        size_m: ``(K, 3)`` length, width, height.
        margin_m: boxes are grown by this much on every side.
    """
    p = np.asarray(points_xyz, dtype=np.float64)[:, :3]
    c = np.asarray(centre_xyz_m, dtype=np.float64).reshape(-1, 3)
    yaw = np.asarray(yaw_rad, dtype=np.float64).reshape(-1)
    size = np.asarray(size_m, dtype=np.float64).reshape(-1, 3)
    if not len(c) == len(yaw) == len(size):
        raise ValueError(
            f"boxes disagree in count: {len(c)} centres, {len(yaw)} yaws, {len(size)} sizes"
        )
    inside = np.zeros(len(p), bool)
    for k in range(len(c)):
        d = p - c[k]
        cs, sn = np.cos(yaw[k]), np.sin(yaw[k])
        lx = cs * d[:, 0] + sn * d[:, 1]
        ly = -sn * d[:, 0] + cs * d[:, 1]
        inside |= (
            (np.abs(lx) <= 0.5 * size[k, 0] + margin_m)
            & (np.abs(ly) <= 0.5 * size[k, 1] + margin_m)
            & (d[:, 2] >= -margin_m)
            & (d[:, 2] <= size[k, 2] + margin_m)
        )
    return inside
