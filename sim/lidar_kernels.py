"""Compiled kernels of the simulated LiDAR and the BEV projection (numba).

Each kernel does in one pass over the rays (or points) what a chain of NumPy
array operations did before, with the same float32 operations in the same order,
so scans and BEV images are bit-for-bit what the array code gave; only the
temporaries and the ``ufunc.at`` scatters are gone:

* :func:`ground_image`: the downward beams against the ground code raster, level
  by level (see :func:`sim.lidar_scene.ground_hits`);
* :func:`beam_first_hits`: the beams that hit each (piece, column) pair and the
  first object hit of every ray (the minimum packed key), as
  :func:`sim.prisms.beam_hits` followed by :func:`first_hits`;
* :func:`returns_to_points`: ground and object hits merged, then range filter,
  intensity, dropout and range noise, written as the scan's points (see
  :mod:`sim.lidar`);
* :func:`project_cells`: the BEV projection's max height, max intensity and
  point count per cell (see :func:`sim.bev.project_points`);
* :func:`raster_max` and :func:`block_max`: the static map's registration and
  crop (see :class:`sim.bev.StaticMapAccumulator`).

Compiled on first use and cached on disk (``cache=True``). Arrays are float32
unless named otherwise; images are ``(B, A)`` range images, row-major.
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True)
def ground_image(
    codes_flat, wg, hg, cx, cy, dcell, dd, active, factors, cw, sw, t_out, code_out
):  # pragma: no cover - compiled
    """Nearest ground crossing of every downward ray over the surface levels.

    Args:
        codes_flat: ``(Hg * Wg,)`` uint8 ground code raster, row-major.
        wg, hg: raster width and height (cells).
        cx, cy: float32 sensor position in raster cells.
        dcell: ``(L, G)`` float32 horizontal distance (cells) to each level's plane.
        dd: ``(L, G)`` float32 the same in metres (inf where the beam never meets it).
        active: ``(L,)`` bool, levels some beam meets.
        factors: ``(L, n_codes)`` float32 distance factors per code (see
            :func:`sim.lidar_scene._level_factors`).
        cw, sw: ``(A,)`` float32 world direction of each column.
        t_out: ``(G, A)`` float32 written: the hit distance (inf = none).
        code_out: ``(G, A)`` uint8 written: the surface code hit.
    """
    n_levels, n_g = dcell.shape
    n_a = cw.shape[0]
    first = True
    for li in range(n_levels):
        if not active[li]:
            continue
        fac = factors[li]
        for g in range(n_g):
            dc = dcell[li, g]
            dl = dd[li, g]
            for a in range(n_a):
                col = np.int32(dc * cw[a] + cx)
                row = np.int32(dc * sw[a] + cy)
                col = min(max(col, 0), wg - 1)  # beyond the raster: its void border
                row = min(max(row, 0), hg - 1)
                code = codes_flat[row * wg + col]
                t = fac[code] * dl
                if first or t < t_out[g, a]:
                    t_out[g, a] = t
                    code_out[g, a] = code
        first = False


@numba.njit(cache=True, error_model="numpy")  # x / 0 is inf or nan, as in NumPy
def column_pairs(
    obj, a_lo, n_cols, normals, num, cos_world, sin_world, out_obj, out_col, t_in, t_out, wall
):  # pragma: no cover - compiled
    """The horizontal ray/footprint test of each piece against its azimuth columns.

    The 2D Cyrus-Beck clip of :func:`sim.prisms.column_hits`, once per (piece,
    column), in float64 as :func:`sim.prisms.column_pairs_reference` does it.

    Args:
        obj: ``(K,)`` int64 pieces to test.
        a_lo, n_cols: ``(O,)`` int64 first column (unwrapped) and column count.
        normals: ``(O, 4, 2)`` float64 outward edge normals.
        num: ``(O, 4)`` float64 ``offset - n . sensor`` (inside iff all >= 0).
        cos_world, sin_world: ``(A,)`` float32 world direction of each column.
        out_obj, out_col: ``(M,)`` int64 written: piece and column of each hit pair.
        t_in, t_out, wall: ``(M,)`` float64 written: entry (>= 1e-6) and exit
            distances and the entry wall's ``|n . u|``.

    Returns:
        The number of pairs written.
    """
    n_az = cos_world.shape[0]
    den = np.empty(4)
    m = 0
    for o in obj:
        for j in range(n_cols[o]):
            c = (a_lo[o] + j) % n_az
            ux = np.float64(cos_world[c])
            uy = np.float64(sin_world[c])
            best = -np.inf
            edge_in = 0
            tout = np.inf
            miss = False
            for e in range(4):
                d = normals[o, e, 0] * ux + normals[o, e, 1] * uy
                den[e] = d
                nm = num[o, e]
                r = nm / d
                te = r if d < 0 else -np.inf
                if e == 0 or te > best:  # the first of the largest, as argmax
                    best = te
                    edge_in = e
                if d > 0 and r < tout:
                    tout = r
                if d == 0 and nm < 0:
                    miss = True
            if best <= tout and tout > 0 and not miss:
                out_obj[m] = o
                out_col[m] = c
                t_in[m] = max(best, 1e-6)
                t_out[m] = tout
                wall[m] = abs(den[edge_in])
                m += 1
    return m


@numba.njit(cache=True, error_model="numpy")  # x / 0 is inf, as in NumPy (beams at 0 deg)
def beam_first_hits(
    obj, col, t_in, t_out, z0_rel, z1_rel, tan64, tan32, first_up_beam, n_az, keys
):  # pragma: no cover - compiled
    """:func:`sim.prisms.beam_hits` and :func:`first_hits` in one pass, no hit arrays.

    Args:
        obj, col, t_in, t_out: the (piece, column) pairs of a
            :class:`sim.prisms.ColumnHits` (int64, int64, float64, float64).
        z0_rel, z1_rel: ``(O,)`` float64 bottom and top of each piece relative to
            the sensor.
        tan64, tan32: ``(B,)`` ascending tangents of the beam elevations, float64 and
            float32.
        first_up_beam: index of the first beam with a positive elevation.
        n_az: columns of the range image.
        keys: ``(B * A,)`` int64 first-hit keys, lowered in place.

    Returns:
        The number of (pair, beam) hits.
    """
    n_b = tan32.shape[0]
    one = np.float32(1.0)
    bits = np.empty(1, np.float32)
    ibits = bits.view(np.int32)
    total = 0
    for pj in range(obj.shape[0]):
        o = obj[pj]
        z0c, z1c = z0_rel[o], z1_rel[o]
        ti, to = t_in[pj], t_out[pj]
        k_lo = min(z0c / ti, z0c / to)
        k_hi = max(z1c / ti, z1c / to)
        bl = np.searchsorted(tan64, k_lo, side="left")
        bh = np.searchsorted(tan64, k_hi, side="right")
        if bh <= bl:
            continue
        z_down = np.float32(z1c)  # downward rays meet the top first, upward the bottom
        z_up = np.float32(z0c)
        tin = np.float32(ti)
        c = col[pj]
        for beam in range(bl, min(bh, n_b)):
            zz = z_up if beam >= first_up_beam else z_down
            tz = zz * (one / tan32[beam])
            face = 0
            tf = tin
            if tz > tin:  # the first face is the roof (or the bottom), not a wall
                face = 1
                tf = tz
            bits[0] = tf
            key = (np.int64(ibits[0]) << 32) | np.int64((pj << 8) | (beam << 1) | face)
            r = beam * n_az + c
            if key < keys[r]:
                keys[r] = key
            total += 1
    return total


@numba.njit(cache=True)
def first_hits(ray, key, keys):  # pragma: no cover - compiled
    """``keys[ray[i]] = min(keys[ray[i]], key[i])`` for every hit (``np.minimum.at``)."""
    for i in range(ray.shape[0]):
        r = ray[i]
        if key[i] < keys[r]:
            keys[r] = key[i]


@numba.njit(cache=True)
def returns_to_points(
    t_img,
    code_img,
    b0,
    code_refl,
    code_mat,
    t_obj,
    low,
    refl_pair,
    wall_cos,
    obj_pair,
    mat_o,
    who_o,
    sec_el,
    cos_el,
    sin_abs_el,
    tan_el,
    cos_az,
    sin_az,
    range_noise_b,
    noise_normal,
    noise_uniform,
    o1,
    o2,
    o3,
    consts,
    pts,
    mat_out,
    who_out,
):  # pragma: no cover - compiled
    """Merge ground and object hits and turn the range image into points.

    Args:
        t_img: ``(B, A)`` float32 ground hit distance (inf = none), rows ``b0 ..``
            ``b0 + len(code_img)`` from :func:`ground_image`, the others inf.
        code_img: ``(G, A)`` uint8 ground code of rows ``b0 ..``.
        code_refl, code_mat: ``(n_codes,)`` reflectivity (float32) and material.
        t_obj, low: ``(B * A,)`` first object hit distance (float32, inf = none) and
            the low word of its key (uint32 payload, see :func:`sim.prisms.beam_hits`);
            empty when no object is hit.
        refl_pair, wall_cos, obj_pair: per (piece, column) pair: reflectivity, wall
            incidence cosine (float32) and piece index.
        mat_o, who_o: per piece: material and agent index (-1 static).
        sec_el, cos_el, sin_abs_el, tan_el: ``(B,)`` float32 beam trigonometry.
        cos_az, sin_az: ``(A,)`` float32 column trigonometry (sensor frame).
        range_noise_b: ``(B,)`` float32 range noise scale per beam.
        noise_normal, noise_uniform: the scene's noise pools; o1, o2, o3 the scan's
            offsets into them (range noise, intensity noise, dropout).
        consts: ``(9,)`` float32: max range, min range, 1 - f, f, 1 / falloff,
            intensity noise, dropout, weak threshold, weak dropout.
        pts: ``(4, B * A)`` float32 written: x, y, z, intensity of the kept returns.
        mat_out, who_out: ``(B * A,)`` int8 / int32 written: their labels.

    Returns:
        The number of returns kept (the first columns of ``pts``).
    """
    n_b, n_a = t_img.shape
    n_g = code_img.shape[0]
    has_obj = t_obj.shape[0] > 0
    max_r, min_r, one_f, f, inv_fall = consts[0], consts[1], consts[2], consts[3], consts[4]
    i_noise, p_drop, weak_thr, p_weak = consts[5], consts[6], consts[7], consts[8]
    one = np.float32(1.0)
    zero = np.float32(0.0)
    n = 0
    for b in range(n_b):
        g = b - b0
        ground = 0 <= g < n_g
        for a in range(n_a):
            i = b * n_a + a
            t = t_img[b, a]
            if ground:
                code = code_img[g, a]
                refl = code_refl[code]
                cosi = sin_abs_el[b]
                mat = code_mat[code]
            else:
                refl = zero
                cosi = zero
                mat = 0
            who = -1
            if has_obj and t_obj[i] < t:
                payload = np.int64(low[i])
                pair = payload >> 8
                beam = (payload >> 1) & 0x7F
                t = t_obj[i]
                refl = refl_pair[pair]
                if payload & 1:
                    cosi = sin_abs_el[beam]
                else:
                    cosi = wall_cos[pair] * cos_el[beam]
                o = obj_pair[pair]
                mat = mat_o[o]
                who = who_o[o]
            rng_m = t * sec_el[b]
            if not (rng_m <= max_r and rng_m >= min_r):
                continue
            u = noise_uniform[o3 + i]
            if not u >= p_drop:
                continue
            inten = cosi * one_f
            inten += f
            inten *= refl
            rng_m *= inv_fall
            rng_m += one
            inten /= rng_m
            inten += noise_normal[o2 + i] * i_noise
            inten = min(max(inten, zero), one)
            if inten < weak_thr and u < p_weak:
                continue
            tn = noise_normal[o1 + i] * range_noise_b[b]
            tn += t
            pts[0, n] = tn * cos_az[a]
            pts[1, n] = tn * sin_az[a]
            pts[2, n] = tn * tan_el[b]
            pts[3, n] = inten
            mat_out[n] = mat
            who_out[n] = who
            n += 1
    return n


@numba.njit(cache=True, inline="always")
def _affine(x, y, z, c):  # pragma: no cover - compiled
    """``c[0] x + c[1] y + c[2] z + c[3]`` in float32, left to right.

    :func:`sim.bev._affine` skips the zero terms; adding ``x * 0 = +-0`` to a finite
    sum changes at most the sign of a zero, which clipping at 0 and the maxima over
    zero-initialized cells absorb, so the cells and values are the same.
    """
    return ((x * c[0] + y * c[1]) + z * c[2]) + c[3]


@numba.njit(cache=True)
def project_cells(x, y, z, inten, cu, cv, ch, inv_imax, n, out_h, out_i, count):  # pragma: no cover
    """Per padded cell: max height, max intensity and point count of a cloud.

    Args:
        x, y, z, inten: ``(N,)`` float32 point coordinates (any frame) and intensity.
        cu, cv, ch: ``(4,)`` float32 affine rows: padded column, padded row and
            normalized height of a point (see :func:`sim.bev._cells`).
        inv_imax: float32 ``1 / intensity_max``.
        n: grid cells per side (the padded grid has ``n + 2``).
        out_h, out_i: ``((n + 2) ** 2,)`` float32 maxima, updated in place.
        count: ``((n + 2) ** 2,)`` int64 point counts, updated in place.
    """
    hi = np.float32(n + 1.0)
    zero = np.float32(0.0)
    one = np.float32(1.0)
    stride = np.int32(n + 2)
    for k in range(x.shape[0]):
        xk, yk, zk = x[k], y[k], z[k]
        u = min(max(_affine(xk, yk, zk, cu), zero), hi)
        v = min(max(_affine(xk, yk, zk, cv), zero), hi)
        idx = np.int32(v) * stride + np.int32(u)
        h = min(max(_affine(xk, yk, zk, ch), zero), one)
        it = min(max(inten[k] * inv_imax, zero), one)
        out_h[idx] = max(out_h[idx], h)  # branch-free: the maxima change often
        out_i[idx] = max(out_i[idx], it)
        count[idx] += 1


@numba.njit(cache=True)
def raster_max(x, y, inten, ox, oy, inv_res, imax, raster):  # pragma: no cover - compiled
    """Max-intensity registration of points into a world raster (``StaticMapAccumulator``).

    Args:
        x, y, inten: ``(N,)`` float32 world coordinates and intensity.
        ox, oy: float32 world coordinates of the raster's corner.
        inv_res: float32 cells per metre.
        imax: float32 intensity mapped to 1 (divided by, as the array code does).
        raster: ``(H, W)`` float32, updated in place; row = y cells, column = x cells.

    Returns:
        The number of points inside the raster.
    """
    h, w = raster.shape
    zero = np.float32(0.0)
    one = np.float32(1.0)
    inside = 0
    for k in range(x.shape[0]):
        u = (x[k] - ox) * inv_res
        v = (y[k] - oy) * inv_res
        if not (u >= 0 and u < w and v >= 0 and v < h):
            continue
        val = min(max(inten[k] / imax, zero), one)
        r, c = np.int64(v), np.int64(u)
        if val > raster[r, c]:
            raster[r, c] = val
        inside += 1
    return inside


@numba.njit(cache=True)
def block_max(img, k, out):  # pragma: no cover - compiled
    """``out[i, j] = max(img[i*k:(i+1)*k, j*k:(j+1)*k])`` (``img`` is ``(n k, n k)``)."""
    n = out.shape[0]
    for i in range(n):
        for j in range(out.shape[1]):
            m = img[i * k, j * k]
            for a in range(k):
                for b in range(k):
                    v = img[i * k + a, j * k + b]
                    if v > m:
                        m = v
            out[i, j] = m
