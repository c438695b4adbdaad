"""The non-drivable mask ``D`` and its agreement with what the LiDAR saw.

``D`` is 0 inside the drivable road (the union of the network's lane and junction
polygons) and 1 elsewhere, on the sample's BEV grid; the paper's penetration penalty
multiplies predicted heatmaps by it. Polygons are filled with ``cv2.fillPoly`` at
sub-pixel precision (8 fractional bits); a cell is road when its centre is inside.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from scenarios.scene import Material, StaticScene
from sim.bev import PAPER_GRID, check_points, pose4
from sim.conventions import BevGrid

ROAD_MATERIALS = (Material.ASPHALT, Material.LANE_PAINT)
"""Ground materials that are drivable road."""

GROUND_MATERIALS = (
    Material.ASPHALT,
    Material.LANE_PAINT,
    Material.SIDEWALK,
    Material.CURB,
    Material.GRASS,
)
"""Ground materials (returns off them tell road from not-road)."""

SHIFT_BITS = 8
"""Fractional bits of the polygon vertices given to ``cv2.fillPoly``."""


def road_polygons(scene: StaticScene) -> list[np.ndarray]:
    """World-frame ``(P, 2)`` outlines of the scene's road ground patches (asphalt, paint)."""
    return [
        np.asarray(g.polygon_xy_m, dtype=np.float64)
        for g in scene.ground
        if g.material in ROAD_MATERIALS
    ]


def _raster_polygon(poly_world: np.ndarray, raster_from_world: np.ndarray) -> np.ndarray:
    p = np.asarray(poly_world, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 2 or len(p) < 3:
        raise ValueError(f"a road polygon must be (P >= 3, 2), got shape {p.shape}")
    if not np.all(np.isfinite(p)):
        raise ValueError("a road polygon has NaN or inf vertices")
    pix = p @ raster_from_world[:2, :2].T + raster_from_world[:2, 2] - 0.5  # cv2: centre at i
    return np.round(pix * (1 << SHIFT_BITS)).astype(np.int32).reshape(-1, 1, 2)


def nondrivable_mask(
    road_polygons_world: Sequence[np.ndarray],
    local_from_world: np.ndarray,
    grid: BevGrid = PAPER_GRID,
) -> np.ndarray:
    """The paper's ``D`` on a sample's grid.

    Args:
        road_polygons_world: ``(P_i, 2)`` world-frame road outlines (lanes, junctions).
        local_from_world: ``(3, 3)`` SE(2) (or ``(4, 4)``) transform of the sample's frame.
        grid: the BEV raster.

    Returns:
        ``(1, H, W)`` float32: 0 where a cell centre is on the road, 1 elsewhere.
    """
    t = pose4(local_from_world)
    se2 = np.eye(3)
    se2[:2, :2], se2[:2, 2] = t[:2, :2], t[:2, 3]
    raster_from_world = grid.raster_from_local @ se2
    n = grid.size_px
    mask = np.ones((n, n), np.uint8)
    # One call per polygon: overlapping lanes and junctions must form a union.
    for poly in road_polygons_world:
        cv2.fillPoly(mask, [_raster_polygon(poly, raster_from_world)], 0, cv2.LINE_8, SHIFT_BITS)
    return mask.astype(np.float32)[None]


def lidar_road_agreement(
    points_local: np.ndarray,
    mask: np.ndarray,
    grid: BevGrid = PAPER_GRID,
    *,
    material: np.ndarray | None = None,
    ground_max_z_m: float = 0.5,
    road_max_z_m: float = 0.08,
    border_cells: int = 0,
) -> dict[str, float]:
    """How well the road the LiDAR saw matches the mask's road, over observed cells.

    A cell is *observed* if it holds ground returns, and *LiDAR road* if most of its
    ground returns are road. With ``material`` (simulated scans), ground and road come
    from the labels (:data:`GROUND_MATERIALS`, :data:`ROAD_MATERIALS`). Without it, a
    ground return is one at most ``ground_max_z_m`` high and a road return one at most
    ``road_max_z_m`` high (below the curb); then grass at road level counts as road.

    Args:
        points_local: ``(N, 4)`` cloud in the mask's local frame (z = 0 on the ground).
        mask: ``(1, H, W)`` or ``(H, W)`` non-drivable mask (0 = road).
        grid: the raster of the mask.
        material: ``(N,)`` :class:`scenarios.scene.Material` per point, or None.
        ground_max_z_m, road_max_z_m: height thresholds for the label-free criterion.
        border_cells: leave out cells within this many cells of the mask's road edge
            (cells cut by the edge hold road and kerb returns; 0 keeps all).

    Returns:
        ``iou``, ``precision`` (LiDAR road that is mask road), ``recall`` (mask road
        seen as LiDAR road), all over observed cells, and ``observed_cells``.
    """
    p = check_points(points_local, "points_local")
    m = np.asarray(mask).reshape(-1)
    n = grid.size_px
    if m.size != n * n:
        raise ValueError(f"mask has {m.size} cells, grid {n}x{n} needs {n * n}")
    if material is not None:
        mat = np.asarray(material).reshape(-1)
        if mat.shape[0] != len(p):
            raise ValueError(f"material has {mat.shape[0]} entries for {len(p)} points")
        ground = np.isin(mat, [int(x) for x in GROUND_MATERIALS])
        road = np.isin(mat, [int(x) for x in ROAD_MATERIALS])
    else:
        ground = p[:, 2] <= ground_max_z_m
        road = p[:, 2] <= road_max_z_m
    u = np.floor(p[:, 0] / grid.res_m + 0.5 * n).astype(np.int64)
    v = np.floor(0.5 * n - p[:, 1] / grid.res_m).astype(np.int64)
    inside = ground & (u >= 0) & (u < n) & (v >= 0) & (v < n)
    idx = v[inside] * n + u[inside]
    total = np.bincount(idx, minlength=n * n)
    roadn = np.bincount(idx, weights=road[inside].astype(np.float64), minlength=n * n)
    observed = total > 0
    if border_cells > 0:
        k = np.ones((2 * border_cells + 1, 2 * border_cells + 1), np.uint8)
        road8 = (m.reshape(n, n) < 0.5).astype(np.uint8)
        edge = cv2.dilate(road8, k) != cv2.erode(road8, k)
        observed &= ~edge.reshape(-1)
    lidar_road = observed & (roadn > 0.5 * total)
    mask_road = observed & (m < 0.5)
    tp = float(np.sum(lidar_road & mask_road))
    union = float(np.sum(lidar_road | mask_road))
    return {
        "iou": tp / union if union else float("nan"),
        "precision": tp / float(lidar_road.sum()) if lidar_road.any() else float("nan"),
        "recall": tp / float(mask_road.sum()) if mask_road.any() else float("nan"),
        "observed_cells": int(observed.sum()),
    }
