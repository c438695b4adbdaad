"""Drivable-area sources for real data, sampled into a sample's BEV grid.

Two sources, looked up in this order:

1. **A raster mask shipped with the data** (HID's drivable-area mask):
   ``drivable_mask.png`` (8- or 16-bit, grey or colour; any non-zero channel =
   drivable) beside ``drivable_mask.json`` holding
   ``{"world_from_pixel": [[a, b, c], [d, e, f], [0, 0, 1]]}``, the 3x3 affine
   map from pixel coordinates ``(u, v, 1)`` to world metres, where pixel
   ``(row r, column c)`` has its centre at ``(u, v) = (c + 0.5, r + 0.5)`` (the
   :class:`sim.conventions.BevGrid` rule). Both files sit in the scenario folder.
2. **A polygon file** given by the user (or ``drivable_polygons.json`` in the
   scenario folder): a JSON list of world polygons ``[[[x, y], ...], ...]``
   (or ``{"polygons": [...]}``), metres, drivable inside.

The sample's ``nondrivable`` raster is 1 outside the drivable area (and
outside the mask's extent) and 0 inside, as the paper's ``D``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from drogon.data.errors import DataFormatError, DataNotFoundError
from drogon.data.raster import rasterize_polygons
from sim.conventions import BevGrid, invert_se2, transform_points

MASK_PNG = "drivable_mask.png"
MASK_JSON = "drivable_mask.json"
POLYGONS_JSON = "drivable_polygons.json"


@dataclass(frozen=True)
class DrivableMask:
    """A raster drivable mask in the world frame.

    Attributes:
        drivable: ``(Hm, Wm)`` bool, True on the road.
        world_from_pixel: ``(3, 3)`` float64 (see module docstring).
        source: where it came from (file path).
    """

    drivable: np.ndarray
    world_from_pixel: np.ndarray
    source: str = ""

    kind = "mask"

    def nondrivable(self, world_from_local: np.ndarray, grid: BevGrid) -> np.ndarray:
        """``(1, H, W)`` float32 {0, 1} of a sample's grid (nearest pixel)."""
        world = transform_points(world_from_local, grid.cell_centres_local())  # (H, W, 2)
        pix = transform_points(invert_se2_affine(self.world_from_pixel), world)
        col = np.floor(pix[..., 0]).astype(np.int64)
        row = np.floor(pix[..., 1]).astype(np.int64)
        hm, wm = self.drivable.shape
        inside = (col >= 0) & (col < wm) & (row >= 0) & (row < hm)
        road = np.zeros(inside.shape, bool)
        road[inside] = self.drivable[row[inside], col[inside]]
        return (~road).astype(np.float32)[None]


@dataclass(frozen=True)
class DrivablePolygons:
    """Drivable area as world polygons.

    Attributes:
        polygons: each ``(P, 2)`` float64 world outline, metres.
        source: where it came from.
    """

    polygons: tuple[np.ndarray, ...]
    source: str = ""

    kind = "polygons"

    def nondrivable(self, world_from_local: np.ndarray, grid: BevGrid) -> np.ndarray:
        """``(1, H, W)`` float32 {0, 1}: 0 where a cell centre is inside a polygon."""
        local_from_world = invert_se2(world_from_local)
        local = [transform_points(local_from_world, p) for p in self.polygons]
        return (1 - rasterize_polygons(local, grid)).astype(np.float32)[None]


def invert_se2_affine(t: np.ndarray) -> np.ndarray:
    """Inverse of a general 2D affine 3x3 matrix (a pixel map may scale and flip)."""
    return np.linalg.inv(np.asarray(t, np.float64))


def read_mask(png: str | Path, meta_json: str | Path) -> DrivableMask:
    """Read ``drivable_mask.png`` and its ``world_from_pixel`` file.

    Raises:
        DataNotFoundError: a file is missing.
        DataFormatError: unreadable image, or a JSON without a valid 3x3
            invertible ``world_from_pixel``.
    """
    png, meta_json = Path(png), Path(meta_json)
    for p in (png, meta_json):
        if not p.is_file():
            raise DataNotFoundError(f"drivable mask file not found: {p}")
    img = cv2.imread(str(png), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise DataFormatError(png, "cannot decode the drivable mask image (expected a PNG)")
    drivable = img.reshape(img.shape[0], img.shape[1], -1).any(axis=-1)
    try:
        m = np.asarray(json.loads(meta_json.read_text())["world_from_pixel"], np.float64)
    except (KeyError, TypeError, ValueError) as e:
        raise DataFormatError(
            meta_json, f"expected {{'world_from_pixel': 3x3 matrix}}: {e}"
        ) from None
    if m.shape != (3, 3) or not np.all(np.isfinite(m)) or abs(np.linalg.det(m[:2, :2])) < 1e-12:
        raise DataFormatError(
            meta_json, f"world_from_pixel must be an invertible 3x3 matrix, got {m.tolist()}"
        )
    return DrivableMask(drivable, m, str(png))


def read_polygons(path: str | Path) -> DrivablePolygons:
    """Read a drivable-polygon JSON file (see module docstring).

    Raises:
        DataNotFoundError: no such file.
        DataFormatError: not a list of polygons of >= 3 finite ``[x, y]`` points.
    """
    path = Path(path)
    if not path.is_file():
        raise DataNotFoundError(f"drivable polygon file not found: {path}")
    try:
        data = json.loads(path.read_text())
    except ValueError as e:
        raise DataFormatError(path, f"not valid JSON: {e}") from None
    if isinstance(data, dict):
        data = data.get("polygons")
    if not isinstance(data, list) or not data:
        raise DataFormatError(
            path, "expected a non-empty JSON list of polygons [[[x, y], ...], ...]"
        )
    polys = []
    for i, poly in enumerate(data):
        try:
            p = np.asarray(poly, np.float64)
        except (TypeError, ValueError):
            p = np.zeros((0,))
        if p.ndim != 2 or p.shape[1] != 2 or p.shape[0] < 3 or not np.all(np.isfinite(p)):
            raise DataFormatError(
                path, f"polygon {i} must be >= 3 finite [x, y] points, got {poly!r:.80}"
            )
        polys.append(p)
    return DrivablePolygons(tuple(polys), str(path))


def find_drivable(
    scenario_dir: str | Path, polygons: str | Path | None = None
) -> DrivableMask | DrivablePolygons | None:
    """The drivable source of a scenario: its own mask, else a polygon file, else None.

    Args:
        scenario_dir: folder that may hold ``drivable_mask.png`` + ``.json`` or
            ``drivable_polygons.json``.
        polygons: a user-given polygon file (used when the folder has no mask).

    Raises:
        DataFormatError: a mask PNG without its JSON (or the reverse), or malformed files.
    """
    d = Path(scenario_dir)
    png, meta = d / MASK_PNG, d / MASK_JSON
    if png.is_file() or meta.is_file():
        if not (png.is_file() and meta.is_file()):
            have, lack = (png, meta) if png.is_file() else (meta, png)
            raise DataFormatError(have, f"drivable mask needs both files; {lack.name} is missing")
        return read_mask(png, meta)
    if polygons is not None:
        return read_polygons(polygons)
    if (d / POLYGONS_JSON).is_file():
        return read_polygons(d / POLYGONS_JSON)
    return None
