"""Vertical prisms seen by a spinning LiDAR: convex pieces and the range-image ray test.

Objects (buildings, parked cars, poles, trees, agent boxes) are vertical prisms. Each
is split into convex pieces of at most four vertices; a ray meets a piece in an
interval of horizontal distance ``[t_in, t_out]`` (a 2D Cyrus-Beck clip that depends
only on the ray's azimuth) and is inside its height range ``[z0, z1]`` for a slope
interval, so:

1. :func:`column_hits` -- per piece, the azimuth columns its footprint spans, and per
   (piece, column) the clip ``[t_in, t_out]``: the horizontal test, once per column.
2. :func:`beam_hits` -- per (piece, column), the contiguous range of beams whose
   slope ``tan(el)`` lies in ``[min(z0/t_in, z0/t_out), max(z1/t_in, z1/t_out)]``
   (exactly the beams that hit), and per hit the distance to the first face, packed
   with a payload into one sortable int64 so that ``np.minimum.at`` over the range
   image keeps the first hit of every ray and tells which piece, beam and face it was.

Heights are relative to the sensor (sensor at z = 0); azimuths are sensor-frame
columns ``a`` at angle ``-pi + a * step``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def _signed_area(p: np.ndarray) -> float:
    x, y = p[:, 0], p[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def _is_convex(p: np.ndarray) -> bool:
    d = np.roll(p, -1, axis=0) - p
    cross = d[:, 0] * np.roll(d[:, 1], -1) - d[:, 1] * np.roll(d[:, 0], -1)
    return bool(np.all(cross >= -1e-9))


def _ear_clip(p: np.ndarray) -> list[np.ndarray]:
    """Triangulate a simple CCW polygon (ear clipping, O(n^3), fine for footprints)."""
    idx = list(range(len(p)))
    tris: list[np.ndarray] = []
    guard = 0
    while len(idx) > 3 and guard < 10 * len(p) ** 2:
        guard += 1
        n = len(idx)
        for k in range(n):
            i0, i1, i2 = idx[k - 1], idx[k], idx[(k + 1) % n]
            a, b, c = p[i0], p[i1], p[i2]
            if (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]) <= 1e-12:
                continue  # reflex or degenerate corner
            others = [j for j in idx if j not in (i0, i1, i2)]
            if others:
                q = p[others]
                d1 = (b[0] - a[0]) * (q[:, 1] - a[1]) - (b[1] - a[1]) * (q[:, 0] - a[0])
                d2 = (c[0] - b[0]) * (q[:, 1] - b[1]) - (c[1] - b[1]) * (q[:, 0] - b[0])
                d3 = (a[0] - c[0]) * (q[:, 1] - c[1]) - (a[1] - c[1]) * (q[:, 0] - c[0])
                if np.any((d1 >= 0) & (d2 >= 0) & (d3 >= 0)):
                    continue
            tris.append(np.stack([a, b, c]))
            del idx[k]
            break
        else:
            break  # no ear found: self-intersecting input; keep what we have
    if len(idx) == 3:
        tris.append(p[idx])
    return tris


def convex_pieces(polygon_xy_m: np.ndarray) -> list[np.ndarray]:
    """Split a simple polygon into convex CCW pieces of 3 or 4 vertices (each ``(4, 2)``).

    Triangles repeat their last vertex; the repeated (zero-length) edge constrains nothing
    in the ray test.
    """
    p = np.asarray(polygon_xy_m, dtype=np.float64).reshape(-1, 2)
    if len(p) > 1 and np.allclose(p[0], p[-1]):
        p = p[:-1]
    keep = np.linalg.norm(p - np.roll(p, 1, axis=0), axis=1) > 1e-9
    p = p[keep]
    if len(p) < 3 or abs(_signed_area(p)) < 1e-9:
        raise ValueError(f"polygon needs >= 3 distinct vertices and an area, got {p.tolist()}")
    if _signed_area(p) < 0:
        p = p[::-1]
    if _is_convex(p):
        parts = [p[[0, i, i + 1, min(i + 2, len(p) - 1)]] for i in range(1, len(p) - 1, 2)]
    else:
        parts = [t[[0, 1, 2, 2]] for t in _ear_clip(p)]
    return parts


def edge_planes(pieces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Outward unit normals ``(O, 4, 2)`` and offsets ``(O, 4)``: inside iff n.p <= c."""
    d = np.roll(pieces, -1, axis=1) - pieces
    n = np.stack([d[..., 1], -d[..., 0]], axis=-1)
    norm = np.linalg.norm(n, axis=-1, keepdims=True)
    n = np.where(norm > 1e-12, n / np.maximum(norm, 1e-12), 0.0)
    return n, np.einsum("opk,opk->op", n, pieces)


@dataclass(frozen=True)
class ColumnHits:
    """(piece, azimuth column) pairs whose horizontal ray meets the piece's footprint.

    Attributes:
        obj: ``(M,)`` int64 piece index.
        col: ``(M,)`` int64 range-image column.
        t_in, t_out: ``(M,)`` float64 horizontal distances where the ray enters and
            leaves the footprint (``t_in > 0``).
        wall_cos: ``(M,)`` float64 ``|n . u|`` of the entry wall's normal and the ray's
            horizontal direction (the incidence cosine, before the elevation).
    """

    obj: np.ndarray
    col: np.ndarray
    t_in: np.ndarray
    t_out: np.ndarray
    wall_cos: np.ndarray


def column_hits(
    poly: np.ndarray,
    normals: np.ndarray,
    offsets: np.ndarray,
    sensor_xy: np.ndarray,
    yaw: float,
    cos_world: np.ndarray,
    sin_world: np.ndarray,
    max_range_m: float,
    z_rel: tuple[np.ndarray, np.ndarray] | None = None,
    elevations: np.ndarray | None = None,
) -> ColumnHits | None:
    """The horizontal test of every piece against the azimuth columns it spans.

    Args:
        poly: ``(O, 4, 2)`` convex CCW pieces, world frame.
        normals, offsets: their :func:`edge_planes`.
        sensor_xy: ``(2,)`` sensor position; yaw: sensor heading (column 0 is at
            ``-pi`` in the sensor frame).
        cos_world, sin_world: ``(A,)`` world direction of each column.
        max_range_m: pieces farther than this are skipped.
        z_rel, elevations: optional bottom/top heights ``(O,)`` relative to the sensor
            and the ``(B,)`` ascending beam elevations: pieces no beam can reach are
            skipped.

    Returns:
        The pairs, or None if there are none. Pieces whose footprint contains the
        sensor are skipped (invisible): that is the ego's own box.
    """
    n_az = len(cos_world)
    step = 2.0 * np.pi / n_az
    s = np.asarray(sensor_xy, dtype=np.float64)
    if len(poly) == 0:
        return None
    rel = poly - s  # (O, 4, 2) sensor at the origin
    num = offsets - normals @ s  # (O, 4): inside iff all >= 0
    inside = np.all(num >= -1e-9, axis=1)
    ang = np.arctan2(rel[..., 1], rel[..., 0])
    cen = rel.mean(axis=1)
    ang_c = np.arctan2(cen[:, 1], cen[:, 0])
    delta = (ang - ang_c[:, None] + np.pi) % (2 * np.pi) - np.pi
    lo = ang_c + delta.min(axis=1) - yaw
    hi = ang_c + delta.max(axis=1) - yaw
    a_lo = np.ceil((lo + np.pi) / step).astype(np.int64)
    a_hi = np.floor((hi + np.pi) / step).astype(np.int64)
    n_cols = a_hi - a_lo + 1
    # Horizontal distance range of the footprint (-> elevation span -> beam span).
    edge = np.roll(rel, -1, axis=1) - rel
    el2 = np.maximum((edge * edge).sum(-1), 1e-12)
    proj = np.clip(-(rel * edge).sum(-1) / el2, 0.0, 1.0)
    dmin = np.linalg.norm(rel + proj[..., None] * edge, axis=-1).min(axis=1)
    ok = (~inside) & (n_cols > 0) & (dmin <= max_range_m)
    if z_rel is not None and elevations is not None:
        z0, z1 = z_rel
        dmax = np.linalg.norm(rel, axis=-1).max(axis=1)
        el_lo = np.minimum(np.arctan2(z0, dmin), np.arctan2(z0, dmax))
        el_hi = np.maximum(np.arctan2(z1, dmin), np.arctan2(z1, dmax))
        n_b = np.searchsorted(elevations, el_hi, side="right")
        n_b -= np.searchsorted(elevations, el_lo, side="left")
        ok &= n_b > 0
    obj = np.flatnonzero(ok)
    if len(obj) == 0:
        return None
    # (piece, column) pairs: the horizontal Cyrus-Beck test, once per column, compiled.
    from sim.lidar_kernels import column_pairs

    m = int(n_cols[obj].sum())
    out_obj, out_col = np.empty(m, np.int64), np.empty(m, np.int64)
    t_in, t_out, wall = np.empty(m), np.empty(m), np.empty(m)
    k = column_pairs(
        obj, a_lo, n_cols, normals, num, cos_world, sin_world, out_obj, out_col, t_in, t_out, wall
    )
    if k == 0:
        return None
    return ColumnHits(out_obj[:k], out_col[:k], t_in[:k], t_out[:k], wall[:k])


def column_pairs_reference(
    obj: np.ndarray,
    a_lo: np.ndarray,
    n_cols: np.ndarray,
    normals: np.ndarray,
    num: np.ndarray,
    cos_world: np.ndarray,
    sin_world: np.ndarray,
) -> ColumnHits | None:
    """The array code of :func:`sim.lidar_kernels.column_pairs` (its test reference).

    Args:
        obj: ``(K,)`` pieces to test; a_lo, n_cols: ``(O,)`` first column and column
            count of each piece; normals, num: ``(O, 4, 2)`` edge normals and ``(O, 4)``
            ``offset - n . sensor`` (inside iff all >= 0); cos_world, sin_world: ``(A,)``.
    """
    n_az = len(cos_world)
    nc = n_cols[obj]
    cstart = np.cumsum(nc) - nc
    cobj = np.repeat(obj, nc)
    col = a_lo[cobj] + (np.arange(int(nc.sum())) - np.repeat(cstart, nc))
    col %= n_az
    ux, uy = cos_world[col].astype(np.float64), sin_world[col].astype(np.float64)
    den = normals[cobj, :, 0] * ux[:, None] + normals[cobj, :, 1] * uy[:, None]  # (Mc, 4)
    nm = num[cobj]
    with np.errstate(divide="ignore", invalid="ignore"):
        r = nm / den
    t_enter = np.where(den < 0, r, -np.inf)
    edge_in = t_enter.argmax(axis=1)
    t_in = t_enter[np.arange(len(col)), edge_in]
    t_out = np.where(den > 0, r, np.inf).min(axis=1)
    miss = np.any((den == 0) & (nm < 0), axis=1)
    hit2 = (t_in <= t_out) & (t_out > 0) & ~miss
    if not hit2.any():
        return None
    return ColumnHits(
        obj=cobj[hit2],
        col=col[hit2],
        t_in=np.maximum(t_in[hit2], 1e-6),
        t_out=t_out[hit2],
        wall_cos=np.abs(den[np.arange(len(col)), edge_in])[hit2],
    )


def beam_hits(
    ch: ColumnHits,
    z0_rel: np.ndarray,
    z1_rel: np.ndarray,
    tan_el: np.ndarray,
    first_up_beam: int,
    n_az: int,
) -> tuple[np.ndarray, np.ndarray] | None:
    """Every (pair, beam) hit as a flat range-image index and a packed int64 key.

    Args:
        ch: the pairs from :func:`column_hits`.
        z0_rel, z1_rel: ``(O,)`` bottom and top of each piece relative to the sensor.
        tan_el: ``(B,)`` ascending tangents of the beam elevations.
        first_up_beam: index of the first beam with a positive elevation.
        n_az: columns of the range image.

    Returns:
        ``ray`` ``(M,)`` int32 ``beam * A + column`` and ``key`` ``(M,)`` int64: the
        float32 bits of the distance to the first face in the high word (positive
        floats sort like their bits), ``pair << 8 | beam << 1 | horizontal_face`` in
        the low word. None if no beam hits.
    """
    n_beams = len(tan_el)
    # Beams that hit: the ray's z / t over [t_in, t_out] x [z0, z1] spans the slopes
    # [min(z0 / t_in, z0 / t_out), max(z1 / t_in, z1 / t_out)] (t > 0), a contiguous
    # range of the ascending tan(elevation).
    z0c, z1c = z0_rel[ch.obj], z1_rel[ch.obj]
    k_lo = np.minimum(z0c / ch.t_in, z0c / ch.t_out)
    k_hi = np.maximum(z1c / ch.t_in, z1c / ch.t_out)
    tan64 = tan_el.astype(np.float64)
    bl = np.searchsorted(tan64, k_lo, side="left")
    nb = np.searchsorted(tan64, k_hi, side="right") - bl
    bstart = np.cumsum(nb) - nb
    total = int(nb.sum())
    if total == 0:
        return None
    assert len(ch.col) < 1 << 23 and n_beams <= 128, "payload bits of the hit keys"
    pj = np.repeat(np.arange(len(ch.col), dtype=np.int32), nb)
    beam = np.arange(total, dtype=np.int32)
    beam += np.repeat((bl - bstart).astype(np.int32), nb)
    zidx = pj * np.int32(2)
    zidx += beam >= first_up_beam  # downward rays meet the top first, upward the bottom
    zsel = np.stack([z1c, z0c], axis=1).astype(np.float32).reshape(-1)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        inv_tan = (1.0 / tan_el).astype(np.float32)
        tz = np.take(zsel, zidx)
        tz *= np.take(inv_tan, beam)
    tin_p = np.take(ch.t_in.astype(np.float32), pj)
    face = tz > tin_p  # the first face is the roof (or the bottom), not a wall
    tf = np.fmax(tin_p, tz)
    key = tf.view(np.int32).astype(np.int64)
    key <<= 32
    payload = pj << 8
    payload |= beam << 1
    payload |= face
    key |= payload
    ray = beam * np.int32(n_az)
    ray += np.take(ch.col.astype(np.int32), pj)
    return ray, key
