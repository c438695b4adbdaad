"""Gaussian heatmaps of trajectory points, and their sub-cell maxima.

A point ``(x, y)`` (local frame, metres) becomes, on a heatmap grid of ``H' = W' =
size_px / downsample`` cells of ``res_m * downsample`` metres (same orientation as
:class:`sim.conventions.BevGrid`), the map

    h[r, c] = exp(-((c + 0.5 - u)^2 + (r + 0.5 - v)^2) / (2 sigma^2))

with ``(u, v) = raster_from_local (x, y)`` the point's continuous (column, row) on that
grid and ``sigma`` in heatmap cells. ``normalize="peak"`` leaves it as written (1 at the
point, when the point is a cell centre); ``"sum"`` divides by the map's sum so it is a
distribution over cells (a point far outside the grid gives an all-zero map). Invalid
points give all-zero maps.

The inverse, :func:`argmax_subcell`, takes each map's maximum cell ``(r, c)`` and
refines each axis with the vertex of the parabola through the logs of the maximum and
its two neighbours,

    offset = 0.5 (l[-1] - l[+1]) / (l[-1] - 2 l[0] + l[+1]),  l = log(max(h / h_max, 1e-12))

clipped to [-0.5, 0.5] (0 at the border or where the three logs are not concave). For
an untruncated Gaussian the logs are exactly quadratic, so the point is recovered
exactly. :func:`argmax_subcell_torch` does the same in torch.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from sim.conventions import BevGrid

LOG_FLOOR = 1e-12
"""Relative floor under heatmap values before taking logs in :func:`argmax_subcell`."""


@dataclass(frozen=True)
class HeatmapConfig:
    """Heatmap settings.

    Attributes:
        sigma_cells: Gaussian standard deviation in heatmap cells.
        downsample: heatmap cell = ``downsample`` BEV cells (160 -> 80 with 2).
        normalize: "peak" (1 at the point) or "sum" (each map sums to 1).
    """

    sigma_cells: float = 1.0
    downsample: int = 1
    normalize: str = "peak"

    def __post_init__(self) -> None:
        if not self.sigma_cells > 0:
            raise ValueError(f"HeatmapConfig.sigma_cells must be > 0, got {self.sigma_cells}")
        if self.downsample < 1:
            raise ValueError(f"HeatmapConfig.downsample must be >= 1, got {self.downsample}")
        if self.normalize not in ("peak", "sum"):
            raise ValueError(
                f"HeatmapConfig.normalize {self.normalize!r} unknown; known: 'peak', 'sum'"
            )

    @staticmethod
    def from_dict(d: Mapping) -> HeatmapConfig:
        """Build from a mapping, rejecting unknown keys by name."""
        known = {f.name for f in dataclasses.fields(HeatmapConfig)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f"unknown HeatmapConfig keys {unknown}; known: {sorted(known)}")
        return HeatmapConfig(**d)


def heatmap_grid(grid: BevGrid, downsample: int = 1) -> BevGrid:
    """The coarser grid of the heatmaps (same extent and orientation as ``grid``)."""
    if downsample < 1 or grid.size_px % downsample:
        raise ValueError(
            f"downsample {downsample} must be >= 1 and divide the grid size {grid.size_px}"
        )
    return BevGrid(grid.size_px // downsample, grid.res_m * downsample)


def gaussian_heatmaps(
    points_xy_m: np.ndarray,
    valid: np.ndarray | None,
    grid: BevGrid,
    sigma_cells: float = 1.0,
    downsample: int = 1,
    normalize: str = "peak",
) -> np.ndarray:
    """Heatmaps of trajectory points.

    Args:
        points_xy_m: ``(..., T, 2)`` local-frame positions, metres.
        valid: ``(..., T)`` bool, or None (all valid). Invalid points give zero maps.
        grid: the BEV grid; heatmaps use :func:`heatmap_grid` ``(grid, downsample)``.
        sigma_cells: standard deviation, heatmap cells.
        downsample: heatmap cell size in BEV cells.
        normalize: "peak" or "sum" (see the module docstring).

    Returns:
        ``(..., T, H', W')`` float32.
    """
    HeatmapConfig(sigma_cells, downsample, normalize)  # validates
    hg = heatmap_grid(grid, downsample)
    p = np.asarray(points_xy_m, dtype=np.float64)
    if p.ndim < 2 or p.shape[-1] != 2:
        raise ValueError(f"points_xy_m must have shape (..., T, 2), got {p.shape}")
    v = np.ones(p.shape[:-1], bool) if valid is None else np.asarray(valid, dtype=bool)
    if v.shape != p.shape[:-1]:
        raise ValueError(f"valid has shape {v.shape}, expected {p.shape[:-1]}")
    if not np.all(np.isfinite(p[v])):
        raise ValueError("points_xy_m has NaN or inf at valid entries")
    p = np.where(v[..., None], p, 0.0)
    m = hg.raster_from_local
    u = p[..., 0] * m[0, 0] + m[0, 2]  # (..., T) column
    w = p[..., 1] * m[1, 1] + m[1, 2]  # (..., T) row
    centres = np.arange(hg.size_px, dtype=np.float64) + 0.5
    k = -0.5 / sigma_cells**2
    gx = np.exp(k * (centres - u[..., None]) ** 2).astype(np.float32)  # (..., T, W')
    gy = np.exp(k * (centres - w[..., None]) ** 2).astype(np.float32)  # (..., T, H')
    gy *= v[..., None]
    if normalize == "sum":
        sx, sy = gx.sum(-1, keepdims=True), gy.sum(-1, keepdims=True)
        with np.errstate(invalid="ignore", divide="ignore"):
            gx = np.where(sx > 0, gx / sx, 0.0).astype(np.float32)
            gy = np.where(sy > 0, gy / sy, 0.0).astype(np.float32)
    return gy[..., :, None] * gx[..., None, :]  # (..., T, H', W')


def _parabola_offset(lm: np.ndarray, l0: np.ndarray, lp: np.ndarray) -> np.ndarray:
    den = lm - 2.0 * l0 + lp
    with np.errstate(invalid="ignore", divide="ignore"):
        off = np.where(den < 0, 0.5 * (lm - lp) / den, 0.0)
    return np.clip(np.nan_to_num(off), -0.5, 0.5)


def argmax_subcell(heatmaps: np.ndarray) -> np.ndarray:
    """Sub-cell maximum of each map.

    Args:
        heatmaps: ``(..., H, W)`` non-negative maps.

    Returns:
        ``(..., 2)`` float64 continuous raster ``(column, row)`` on the maps' grid (cell
        ``(r, c)``'s centre is ``(c + 0.5, r + 0.5)``); convert with
        :func:`raster_to_local`. An all-zero map gives its first cell's centre.
    """
    h = np.asarray(heatmaps, dtype=np.float64)
    if h.ndim < 2:
        raise ValueError(f"heatmaps must have shape (..., H, W), got {h.shape}")
    rows, cols = h.shape[-2:]
    flat = h.reshape(-1, rows * cols)
    best = flat.argmax(axis=1)
    r, c = np.divmod(best, cols)
    peak = flat[np.arange(len(flat)), best]
    scale = np.where(peak > 0, peak, 1.0)

    def logv(rr: np.ndarray, cc: np.ndarray) -> np.ndarray:
        rr, cc = np.clip(rr, 0, rows - 1), np.clip(cc, 0, cols - 1)
        val = flat[np.arange(len(flat)), rr * cols + cc] / scale
        return np.log(np.maximum(val, LOG_FLOOR))

    l0 = logv(r, c)
    dx = _parabola_offset(logv(r, c - 1), l0, logv(r, c + 1))
    dy = _parabola_offset(logv(r - 1, c), l0, logv(r + 1, c))
    dx = np.where((c > 0) & (c < cols - 1), dx, 0.0)
    dy = np.where((r > 0) & (r < rows - 1), dy, 0.0)
    out = np.stack([c + 0.5 + dx, r + 0.5 + dy], axis=-1)
    return out.reshape(h.shape[:-2] + (2,))


def raster_to_local(uv: np.ndarray, grid: BevGrid, downsample: int = 1) -> np.ndarray:
    """``(..., 2)`` heatmap raster (column, row) -> local-frame metres."""
    m = heatmap_grid(grid, downsample).local_from_raster
    uv = np.asarray(uv, dtype=np.float64)
    return uv @ m[:2, :2].T + m[:2, 2]


def argmax_subcell_torch(heatmaps):
    """:func:`argmax_subcell` for a torch tensor ``(..., H, W)`` -> ``(..., 2)`` (same math)."""
    import torch

    rows, cols = heatmaps.shape[-2:]
    flat = heatmaps.reshape(-1, rows * cols).to(torch.float64)
    peak, best = flat.max(dim=1)
    r, c = best // cols, best % cols
    scale = torch.where(peak > 0, peak, torch.ones_like(peak))
    ar = torch.arange(flat.shape[0], device=flat.device)

    def logv(rr, cc):
        rr, cc = rr.clamp(0, rows - 1), cc.clamp(0, cols - 1)
        return torch.log((flat[ar, rr * cols + cc] / scale).clamp_min(LOG_FLOOR))

    def offset(lm, l0, lp):
        den = lm - 2.0 * l0 + lp
        safe = torch.where(den < 0, den, -torch.ones_like(den))
        off = torch.where(den < 0, 0.5 * (lm - lp) / safe, torch.zeros_like(den))
        return off.clamp(-0.5, 0.5)

    l0 = logv(r, c)
    dx = offset(logv(r, c - 1), l0, logv(r, c + 1))
    dy = offset(logv(r - 1, c), l0, logv(r + 1, c))
    dx = torch.where((c > 0) & (c < cols - 1), dx, torch.zeros_like(dx))
    dy = torch.where((r > 0) & (r < rows - 1), dy, torch.zeros_like(dy))
    out = torch.stack([c + 0.5 + dx, r + 0.5 + dy], dim=-1)
    return out.reshape(*heatmaps.shape[:-2], 2)
