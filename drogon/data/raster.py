"""Track rasterizers for datasets without LiDAR (ETH/UCY, INTERACTION).

They fill the same three BEV channels as :mod:`sim.bev` (max height,
max intensity, density ``log(N+1)/log(64)``, each in ``[0, 1]``) from agent
discs and boxes instead of points, so one model consumes both. Rasters follow
:class:`sim.conventions.BevGrid`: column = +x, row = -y, cell ``(r, c)`` centred
at pixel ``(c + 0.5, r + 0.5)``. A cell is filled when its centre lies inside
the shape; the cell that holds a shape's centre is always filled, so small
agents never vanish at coarse resolutions.
"""

from __future__ import annotations

import cv2
import numpy as np

from sim.bev import DEFAULT_Z_RANGE_M, DENSITY_LOG_BASE
from sim.conventions import BevGrid, transform_points


def channel_values(
    height_m: np.ndarray, intensity: np.ndarray, points_per_cell: float
) -> np.ndarray:
    """The BEV values an object leaves in its cells, normalized as :func:`sim.bev.project_points`.

    Height maps ``DEFAULT_Z_RANGE_M`` (ground = 0 m) onto [0, 1]; density is
    ``min(1, log(N + 1) / log(64))``.

    Args:
        height_m: ``(P,)`` top height of each object above the ground, metres.
        intensity: ``(P,)`` reflectivity in [0, 1].
        points_per_cell: assumed LiDAR returns per cell (density channel).

    Returns:
        ``(P, 3)`` float32 height, intensity, density, each in [0, 1].
    """
    height_m = np.asarray(height_m, dtype=np.float64)
    z0, z1 = DEFAULT_Z_RANGE_M
    h = np.clip((height_m - z0) / (z1 - z0), 0.0, 1.0)
    i = np.clip(np.broadcast_to(np.asarray(intensity, np.float64), h.shape), 0.0, 1.0)
    d = np.full_like(h, min(np.log1p(points_per_cell) / np.log(DENSITY_LOG_BASE), 1.0))
    return np.stack([h, i, d], axis=-1).astype(np.float32)


def rasterize_discs(
    xy_local_m: np.ndarray,
    valid: np.ndarray,
    values: np.ndarray,
    grid: BevGrid,
    radius_m: float,
) -> np.ndarray:
    """Draw every valid agent as a disc into per-frame BEV images.

    Args:
        xy_local_m: ``(T, P, 2)`` centres in the raster's local frame, metres.
        valid: ``(T, P)`` bool, which entries to draw.
        values: ``(P, C)`` or ``(C,)`` float32 channel values of each agent.
        grid: the BEV grid.
        radius_m: disc radius, metres.

    Returns:
        ``(T, C, H, W)`` float32; overlapping discs keep the per-channel maximum.
    """
    xy_local_m = np.asarray(xy_local_m, dtype=np.float64)
    valid = np.asarray(valid, dtype=bool)
    t_n, p_n = valid.shape
    values = np.broadcast_to(np.asarray(values, np.float32), (p_n, np.shape(values)[-1]))
    c_n, h = values.shape[1], grid.size_px
    out = np.zeros((t_n, c_n, h, h), dtype=np.float32)
    ti, pi = np.nonzero(valid)
    if ti.size == 0:
        return out
    pix = transform_points(grid.raster_from_local, xy_local_m[ti, pi])  # (M, 2) col, row
    k = int(np.ceil(radius_m / grid.res_m)) + 1
    off = np.arange(-k, k + 1)
    dc, dr = np.meshgrid(off, off)
    dc, dr = dc.ravel(), dr.ravel()  # (K,)
    base = np.floor(pix).astype(np.int64)  # (M, 2)
    cols = base[:, :1] + dc[None]  # (M, K)
    rows = base[:, 1:] + dr[None]  # (M, K)
    dist_m = np.hypot(cols + 0.5 - pix[:, :1], rows + 0.5 - pix[:, 1:]) * grid.res_m
    keep = (dist_m <= radius_m) | ((dc == 0) & (dr == 0))[None]
    keep &= (cols >= 0) & (cols < h) & (rows >= 0) & (rows < h)
    m_idx, k_idx = np.nonzero(keep)
    _scatter_max(out, ti[m_idx], rows[m_idx, k_idx], cols[m_idx, k_idx], values[pi[m_idx]])
    return out


def box_corners(
    center_xy: np.ndarray, yaw_rad: np.ndarray, length_m: np.ndarray, width_m: np.ndarray
) -> np.ndarray:
    """Corners of oriented boxes, counter-clockwise from front-left.

    Args:
        center_xy: ``(..., 2)`` centres; yaw_rad, length_m, width_m: ``(...)``.

    Returns:
        ``(..., 4, 2)`` float64 corners in the same frame as ``center_xy``.
    """
    center_xy = np.asarray(center_xy, np.float64)
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    hl, hw = 0.5 * np.asarray(length_m, np.float64), 0.5 * np.asarray(width_m, np.float64)
    sx = np.array([1.0, -1.0, -1.0, 1.0])
    sy = np.array([1.0, 1.0, -1.0, -1.0])
    lx = sx * hl[..., None]  # (..., 4)
    ly = sy * hw[..., None]
    x = center_xy[..., :1] + c[..., None] * lx - s[..., None] * ly
    y = center_xy[..., 1:] + s[..., None] * lx + c[..., None] * ly
    return np.stack([x, y], axis=-1)


def rasterize_boxes(
    center_xy_local_m: np.ndarray,
    yaw_rad: np.ndarray,
    size_lw_m: np.ndarray,
    valid: np.ndarray,
    values: np.ndarray,
    grid: BevGrid,
) -> np.ndarray:
    """Draw every valid agent as an oriented box into per-frame BEV images.

    Args:
        center_xy_local_m: ``(T, P, 2)`` box centres in the raster's local frame.
        yaw_rad: ``(T, P)`` box yaw in the same frame.
        size_lw_m: ``(P, 2)`` length and width, metres.
        valid: ``(T, P)`` bool.
        values: ``(P, C)`` float32 channel values of each agent.
        grid: the BEV grid.

    Returns:
        ``(T, C, H, W)`` float32; overlapping boxes keep the per-channel maximum.
    """
    center = np.asarray(center_xy_local_m, np.float64)
    valid = np.asarray(valid, bool)
    t_n, p_n = valid.shape
    values = np.broadcast_to(np.asarray(values, np.float32), (p_n, np.shape(values)[-1]))
    c_n, h = values.shape[1], grid.size_px
    out = np.zeros((t_n, c_n, h, h), dtype=np.float32)
    ti, pi = np.nonzero(valid)
    if ti.size == 0:
        return out
    size = np.asarray(size_lw_m, np.float64)[pi]
    corners = box_corners(center[ti, pi], np.asarray(yaw_rad)[ti, pi], size[:, 0], size[:, 1])
    pix = transform_points(grid.raster_from_local, corners)  # (M, 4, 2)
    lo = np.floor(pix.min(axis=1)).astype(np.int64)  # (M, 2)
    hi = np.floor(pix.max(axis=1)).astype(np.int64)
    span = int(max((hi - lo).max(), 0)) + 1
    off = np.arange(span)
    dc, dr = np.meshgrid(off, off)
    dc, dr = dc.ravel(), dr.ravel()  # (K,)
    cols = lo[:, :1] + dc[None]  # (M, K)
    rows = lo[:, 1:] + dr[None]
    # Cell centre inside the convex quad: same side of all four edges.
    px, py = cols + 0.5, rows + 0.5
    inside = np.ones(cols.shape, bool)
    sign = None
    for e in range(4):
        a, b = pix[:, e], pix[:, (e + 1) % 4]
        cross = (b[:, :1] - a[:, :1]) * (py - a[:, 1:]) - (b[:, 1:] - a[:, 1:]) * (px - a[:, :1])
        if sign is None:
            area = _signed_area(pix)[:, None]
            sign = np.where(area >= 0, 1.0, -1.0)
        inside &= cross * sign >= 0
    ctr = np.floor(pix.mean(axis=1)).astype(np.int64)
    inside |= (cols == ctr[:, :1]) & (rows == ctr[:, 1:])
    inside &= (
        (cols >= 0)
        & (cols < h)
        & (rows >= 0)
        & (rows < h)
        & (cols <= hi[:, :1])
        & (rows <= hi[:, 1:])
    )
    m_idx, k_idx = np.nonzero(inside)
    _scatter_max(out, ti[m_idx], rows[m_idx, k_idx], cols[m_idx, k_idx], values[pi[m_idx]])
    return out


def rasterize_polygons(polygons_local_m: list[np.ndarray], grid: BevGrid) -> np.ndarray:
    """Fill polygons into a binary mask (cells whose centre is inside, cv2 rule).

    Args:
        polygons_local_m: list of ``(P, 2)`` outlines in the raster's local frame.
        grid: the BEV grid.

    Returns:
        ``(H, W)`` uint8 mask, 1 inside any polygon.
    """
    mask = np.zeros((grid.size_px, grid.size_px), np.uint8)
    shift = 4  # cv2 sub-pixel bits
    pts = []
    for poly in polygons_local_m:
        poly = np.asarray(poly, np.float64)
        if poly.ndim != 2 or poly.shape[0] < 3:
            continue
        # cv2 integer coordinates address cell centres; pixel (c+0.5, r+0.5) -> c.
        pix = transform_points(grid.raster_from_local, poly) - 0.5
        pts.append(np.round(pix * (1 << shift)).astype(np.int32))
    if pts:
        cv2.fillPoly(mask, pts, 1, lineType=cv2.LINE_8, shift=shift)
    return mask


def _signed_area(quad: np.ndarray) -> np.ndarray:
    x, y = quad[..., 0], quad[..., 1]
    return 0.5 * (x * np.roll(y, -1, axis=-1) - np.roll(x, -1, axis=-1) * y).sum(axis=-1)


def _scatter_max(
    out: np.ndarray, t: np.ndarray, r: np.ndarray, c: np.ndarray, v: np.ndarray
) -> None:
    """``out[t, :, r, c] = max(out[t, :, r, c], v)`` with repeated indices (in place)."""
    for ch in range(out.shape[1]):
        np.maximum.at(out[:, ch], (t, r, c), v[:, ch])
