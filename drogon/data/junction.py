"""Derive intersection zones from trajectories (or lane centrelines) when a dataset has none.

Heuristic (documented, deterministic):

1. **Centre** = the densest crossing point. Every path is drawn into a
   ``CROSSING_CELL_M`` grid; a cell scores ``(distinct paths through it) x
   (distinct 45-degree heading bins among them)``, so a cell where many paths
   cross in several directions beats a busy straight road or a queue of
   stopped cars. The score is box-smoothed over 3 x 3 cells; the centre is the
   mean position of the path points in the best cell's 3 x 3 neighbourhood.
2. **Arms**: for every path that comes within ``pass_radius_m`` of the centre,
   the bearing (from the centre) of its first and its last point farther than
   ``middle_radius_m`` are its entry and exit directions. The bearings are
   histogrammed (5-degree bins, circularly smoothed) and the arm bearings are
   the histogram peaks at least ``MIN_ARM_SEPARATION_DEG`` apart and at least
   ``MIN_PEAK_FRACTION`` of the strongest.
   With ``num_arms=4`` (HID: every intersection is four-way), missing arms are
   filled in at the 90-degree positions of the dominant axis (fitted to all
   bearings modulo 90 degrees); the four strongest are kept.
3. Zones as :mod:`scenarios.zones` defines them: the middle is a disc of
   ``middle_radius_m``; arm sectors are bounded by the bisectors; zone 1 is the
   arm nearest north (math 90 degrees), then clockwise; each arm reaches to the
   farthest path point in its sector plus ``RADIUS_MARGIN_M``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from scenarios.zones import RADIUS_MARGIN_M, Zones, clockwise_order

CROSSING_CELL_M = 2.0
"""Cell size of the crossing-density grid, metres."""

REFINE_ROUNDS = 10
"""Rounds of centre refinement."""

MIN_ARM_SEPARATION_DEG = 40.0
"""Two arms are at least this far apart in bearing."""

MIDDLE_RADIUS_M = 8.0
"""Default radius of the derived middle zone (zone 0), metres."""

MIN_PEAK_FRACTION = 0.1
"""A bearing peak weaker than this fraction of the strongest is noise, not an arm."""

MIN_ARM_RADIUS_M = 30.0
"""Arms reach at least this far from the centre, metres."""


class ZoneDerivationError(ValueError):
    """The paths do not show an intersection (too few, or from one direction only)."""


def crossing_centre(paths: Sequence[np.ndarray], cell_m: float = CROSSING_CELL_M) -> np.ndarray:
    """The densest crossing point of a set of paths (step 1 of the module heuristic).

    Args:
        paths: each ``(L, 2)`` float world positions of one agent or centreline, metres.
        cell_m: grid cell size, metres.

    Returns:
        ``(2,)`` float64 world position.

    Raises:
        ZoneDerivationError: fewer than 2 paths with movement.
    """
    pts, pid, hbin = [], [], []
    for i, p in enumerate(paths):
        p = np.asarray(p, np.float64).reshape(-1, 2)
        if len(p) < 2:
            continue
        d = np.diff(p, axis=0)
        step = np.hypot(d[:, 0], d[:, 1])
        ok = step > 1e-3
        if not ok.any():
            continue
        # Densify long segments so a path covers every cell it crosses.
        seg_pts, seg_dir = [], []
        for a, b, dd, s in zip(p[:-1][ok], p[1:][ok], d[ok], step[ok], strict=True):
            k = max(1, int(np.ceil(s / (0.5 * cell_m))))
            t = np.arange(k)[:, None] / k
            seg_pts.append(a + t * (b - a))
            seg_dir.append(np.full(k, np.arctan2(dd[1], dd[0])))
        q = np.concatenate(seg_pts)
        pts.append(q)
        pid.append(np.full(len(q), i))
        hbin.append(np.floor((np.concatenate(seg_dir) + np.pi) / (np.pi / 4)).astype(np.int64) % 8)
    if len(pts) < 2:
        raise ZoneDerivationError(
            f"need at least 2 moving paths to find a crossing, got {len(pts)}"
        )
    xy = np.concatenate(pts)
    ids = np.concatenate(pid)
    hb = np.concatenate(hbin)
    lo = xy.min(axis=0)
    cell = np.floor((xy - lo) / cell_m).astype(np.int64)
    w = int(cell[:, 0].max()) + 1
    h = int(cell[:, 1].max()) + 1
    flat = cell[:, 1] * w + cell[:, 0]
    # distinct paths per cell, and distinct (path-independent) heading bins per cell
    n_paths = np.bincount(
        np.unique(flat * (ids.max() + 1) + ids) // (ids.max() + 1), minlength=w * h
    )
    n_dirs = np.bincount(np.unique(flat * 8 + hb) // 8, minlength=w * h)
    score = (n_paths * n_dirs).reshape(h, w).astype(np.float64)
    padded = np.pad(score, 1)
    smooth = sum(
        padded[1 + dy : 1 + dy + h, 1 + dx : 1 + dx + w] for dy in (-1, 0, 1) for dx in (-1, 0, 1)
    )
    best = int(np.argmax(smooth))
    by, bx = divmod(best, w)
    near = (np.abs(cell[:, 0] - bx) <= 1) & (np.abs(cell[:, 1] - by) <= 1)
    centre = xy[near].mean(axis=0)
    # Refine: the mean of each nearby path's point closest to the estimate (exact
    # projection onto the path's segments), a few rounds.
    segs = [np.asarray(p, np.float64).reshape(-1, 2) for p in paths]
    segs = [p for p in segs if len(p) >= 2]
    for _ in range(REFINE_ROUNDS):
        closest = []
        for p in segs:
            a, b = p[:-1], p[1:]
            ab = b - a
            den = np.maximum((ab * ab).sum(axis=1), 1e-12)
            u = np.clip(((centre - a) * ab).sum(axis=1) / den, 0.0, 1.0)
            q = a + u[:, None] * ab
            d = np.hypot(*(q - centre).T)
            k = int(np.argmin(d))
            if d[k] <= 3.0 * cell_m:
                closest.append(q[k])
        if not closest:
            break
        centre = np.mean(closest, axis=0)
    return centre


def arm_bearings(
    paths: Sequence[np.ndarray],
    centre_xy_m: np.ndarray,
    num_arms: int | None = 4,
    middle_radius_m: float = MIDDLE_RADIUS_M,
    pass_radius_m: float = 25.0,
) -> np.ndarray:
    """Arm bearings (math degrees CCW from +x, in ``[0, 360)``), step 2 of the heuristic.

    Returns:
        ``(n,)`` float64 bearings, unordered.

    Raises:
        ZoneDerivationError: no path passes the centre, or (``num_arms=None``)
            fewer than 2 directions.
    """
    c = np.asarray(centre_xy_m, np.float64)
    bearings = []
    for p in paths:
        p = _densify(np.asarray(p, np.float64).reshape(-1, 2), 1.0)
        if len(p) < 2:
            continue
        r = np.hypot(*(p - c).T)
        if r.min() > pass_radius_m:
            continue
        out = np.flatnonzero(r > middle_radius_m)
        for k in {int(out[0]), int(out[-1])} if out.size else ():
            d = p[k] - c
            bearings.append(np.degrees(np.arctan2(d[1], d[0])) % 360.0)
    if not bearings:
        raise ZoneDerivationError(
            f"no path passes within {pass_radius_m} m of the crossing at {c.round(2).tolist()} "
            f"and leaves the {middle_radius_m} m middle"
        )
    b = np.asarray(bearings)
    peaks = _histogram_peaks(b)
    if num_arms is None:
        if len(peaks) < 2:
            raise ZoneDerivationError(
                f"paths leave the crossing in {len(peaks)} direction(s); need >= 2"
            )
        return np.sort(peaks)
    if len(peaks) >= num_arms:
        return np.sort(peaks[:num_arms])
    if num_arms != 4:
        raise ZoneDerivationError(f"found {len(peaks)} arm direction(s), expected {num_arms}")
    # Four-way: the dominant axis from all bearings modulo 90 degrees.
    axis = (np.degrees(np.angle(np.exp(4j * np.radians(b)).sum())) / 4.0) % 90.0
    grid = (axis + 90.0 * np.arange(4)) % 360.0
    out_b = []
    for g in grid:
        near = [p for p in peaks if _ang_dist(p, g) <= 0.5 * 90.0 - 1e-9]
        out_b.append(min(near, key=lambda p: _ang_dist(p, g)) if near else g)
    return np.sort(np.asarray(out_b))


def derive_zones(
    paths: Sequence[np.ndarray],
    num_arms: int | None = 4,
    middle_radius_m: float = MIDDLE_RADIUS_M,
    centre_xy_m: np.ndarray | None = None,
    junction_id: str = "derived",
) -> Zones:
    """Zones of the intersection the paths cross (the module heuristic).

    Args:
        paths: each ``(L, 2)`` world positions (valid points only), metres.
        num_arms: 4 for four-way intersections (missing arms filled in), or
            ``None`` to take as many arms as the paths show.
        middle_radius_m: radius of the middle zone.
        centre_xy_m: a known centre (skips step 1).
        junction_id: id recorded in the zones.

    Raises:
        ZoneDerivationError: the paths show no intersection.
    """
    centre = (
        np.asarray(centre_xy_m, np.float64) if centre_xy_m is not None else crossing_centre(paths)
    )
    bearings = list(arm_bearings(paths, centre, num_arms, middle_radius_m))
    north = int(np.argmin([_ang_dist(b, 90.0) for b in bearings]))
    order = clockwise_order(bearings, north)
    bearings = [bearings[i] for i in order]
    # Radius per arm: farthest path point within that arm's angular sector.
    allp = np.concatenate([np.asarray(p, np.float64).reshape(-1, 2) for p in paths])
    d = allp - centre
    r = np.hypot(d[:, 0], d[:, 1])
    ang = np.degrees(np.arctan2(d[:, 1], d[:, 0])) % 360.0
    nearest = np.argmin(_ang_dist(ang[None], np.asarray(bearings)[:, None]), axis=0)  # (P,)
    radii = [
        max(MIN_ARM_RADIUS_M, float(r[nearest == k].max(initial=0.0)) + RADIUS_MARGIN_M)
        for k in range(len(bearings))
    ]
    a = np.radians(np.arange(16) * 22.5)
    middle = centre + middle_radius_m * np.stack([np.cos(a), np.sin(a)], axis=1)
    n = len(bearings)
    return Zones.from_bearings(junction_id, centre, middle, bearings, radii, [()] * n, [()] * n)


def _densify(p: np.ndarray, step_m: float) -> np.ndarray:
    """Insert points so no segment of the polyline is longer than ``step_m``."""
    if len(p) < 2:
        return p
    seg = np.hypot(*np.diff(p, axis=0).T)
    k = np.maximum(1, np.ceil(seg / step_m).astype(np.int64))
    parts = [
        a + (np.arange(n)[:, None] / n) * (b - a) for a, b, n in zip(p[:-1], p[1:], k, strict=True)
    ]
    return np.concatenate(parts + [p[-1:]])


def _ang_dist(a: float | np.ndarray, b: float | np.ndarray) -> float | np.ndarray:
    return np.abs((np.asarray(a) - b + 180.0) % 360.0 - 180.0)


def _histogram_peaks(bearings_deg: np.ndarray, bin_deg: float = 5.0) -> list[float]:
    """Peaks of a circular bearing histogram, strongest first, >= MIN_ARM_SEPARATION_DEG apart."""
    n = int(round(360.0 / bin_deg))
    hist = np.bincount((bearings_deg // bin_deg).astype(np.int64) % n, minlength=n).astype(float)
    kernel = np.array([1.0, 2.0, 3.0, 2.0, 1.0])
    smooth = sum(k * np.roll(hist, s) for k, s in zip(kernel, range(-2, 3), strict=True))
    peaks: list[float] = []
    floor = MIN_PEAK_FRACTION * smooth.max()
    for i in np.argsort(-smooth, kind="stable"):
        if smooth[i] <= floor:
            break
        if smooth[i] < smooth[(i - 1) % n] or smooth[i] < smooth[(i + 1) % n]:
            continue
        # Refine: mean bearing of the raw samples within one bin-width-and-a-half.
        centre = (i + 0.5) * bin_deg
        near = bearings_deg[_ang_dist(bearings_deg, centre) <= 2.5 * bin_deg]
        ref = (
            np.degrees(np.angle(np.exp(1j * np.radians(near)).sum())) % 360.0
            if near.size
            else centre
        )
        if all(_ang_dist(ref, p) >= MIN_ARM_SEPARATION_DEG for p in peaks):
            peaks.append(float(ref))
    return peaks
