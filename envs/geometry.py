"""Small planar geometry for the closed loop: oriented boxes, overlap tests, ego frames.

World frame, metres, yaw in radians CCW from +x (see :mod:`sim.conventions`).
"""

from __future__ import annotations

import numpy as np


def box_corners(
    xy_m: np.ndarray, yaw_rad: np.ndarray, length_m: np.ndarray, width_m: np.ndarray
) -> np.ndarray:
    """Corners of oriented boxes.

    Args:
        xy_m: ``(..., 2)`` centres.
        yaw_rad: ``(...)`` headings.
        length_m, width_m: ``(...)`` sizes.

    Returns:
        ``(..., 4, 2)`` corners, counter-clockwise from front-left... front-right.
    """
    xy = np.asarray(xy_m, dtype=np.float64)
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    hl, hw = 0.5 * np.asarray(length_m, np.float64), 0.5 * np.asarray(width_m, np.float64)
    fx, fy = c * hl, s * hl  # half-length along the heading
    lx, ly = -s * hw, c * hw  # half-width to the left
    off = np.stack(
        [
            np.stack([fx + lx, fy + ly], -1),
            np.stack([-fx + lx, -fy + ly], -1),
            np.stack([-fx - lx, -fy - ly], -1),
            np.stack([fx - lx, fy - ly], -1),
        ],
        axis=-2,
    )  # (..., 4, 2)
    return xy[..., None, :] + off


def boxes_overlap(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Separating-axis test between one box and many.

    Args:
        a: ``(4, 2)`` corners of one box.
        b: ``(N, 4, 2)`` corners of N boxes.

    Returns:
        ``(N,)`` bool, True where the boxes intersect (touching counts).
    """
    b = np.asarray(b, dtype=np.float64).reshape(-1, 4, 2)
    if len(b) == 0:
        return np.zeros(0, bool)
    ea = np.diff(a[[0, 1, 2]], axis=0)  # 2 edge directions of a
    eb = np.stack([b[:, 1] - b[:, 0], b[:, 2] - b[:, 1]], axis=1)  # (N, 2, 2)
    axes = np.concatenate([np.broadcast_to(ea, (len(b), 2, 2)), eb], axis=1)  # (N, 4, 2)
    axes = np.stack([-axes[..., 1], axes[..., 0]], -1)  # normals
    pa = np.einsum("nak,ck->nac", axes, a)  # (N, 4 axes, 4 corners)
    pb = np.einsum("nak,nck->nac", axes, b)
    sep = (pa.max(-1) < pb.min(-1)) | (pb.max(-1) < pa.min(-1))
    return ~sep.any(-1)


def boxes_overlap_pairs(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Separating-axis test between boxes paired by broadcasting.

    Args:
        a, b: ``(..., 4, 2)`` corners (broadcastable batch shapes).

    Returns:
        ``(...)`` bool, True where the paired boxes intersect.
    """
    a, b = np.broadcast_arrays(np.asarray(a, np.float64), np.asarray(b, np.float64))
    edges = np.stack(
        [
            a[..., 1, :] - a[..., 0, :],
            a[..., 2, :] - a[..., 1, :],
            b[..., 1, :] - b[..., 0, :],
            b[..., 2, :] - b[..., 1, :],
        ],
        axis=-2,
    )  # (..., 4, 2)
    axes = np.stack([-edges[..., 1], edges[..., 0]], -1)
    pa = np.einsum("...ak,...ck->...ac", axes, a)  # (..., 4 axes, 4 corners)
    pb = np.einsum("...ak,...ck->...ac", axes, b)
    sep = (pa.max(-1) < pb.min(-1)) | (pb.max(-1) < pa.min(-1))
    return ~sep.any(-1)


def local_from_world(x_m: float, y_m: float, yaw_rad: float) -> np.ndarray:
    """3x3 transform taking world points into the frame of a pose (x forward, y left)."""
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    return np.array(
        [[c, s, -(c * x_m + s * y_m)], [-s, c, s * x_m - c * y_m], [0.0, 0.0, 1.0]],
        dtype=np.float64,
    )


def apply(t: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Apply a 3x3 transform to ``(..., 2)`` points."""
    xy = np.asarray(xy, dtype=np.float64)
    out = xy @ t[:2, :2].T
    if out.size >= 64:  # the translation as one complex add per point: the same sums,
        out.view(np.complex128)[...] += complex(t[0, 2], t[1, 2])  # without a broadcast
        return out
    return out + t[:2, 2]


def rotate(t: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate ``(..., 2)`` vectors by a 3x3 transform's rotation (no translation)."""
    return np.asarray(v, dtype=np.float64) @ t[:2, :2].T


def clip_number(x: float, lo: float, hi: float) -> float:
    """``np.clip(x, lo, hi)`` of one number without NumPy's call overhead: the same
    value for bounds that are not NaN (a NaN ``x`` passes through; on ties the first
    argument is kept, as NumPy keeps it, which matters for the sign of a zero)."""
    return min(max(x, lo), hi)


def _point_box_d2(px, py, cx, cy, ux, uy, hl, hw):
    dx, dy = px - cx, py - cy
    lx = np.maximum(np.abs(dx * ux + dy * uy) - hl, 0.0)
    ly = np.maximum(np.abs(dy * ux - dx * uy) - hw, 0.0)
    return lx * lx + ly * ly


def box_distance2(ax, ay, aux, auy, ahl, ahw, bx, by, bux, buy, bhl, bhw) -> np.ndarray:
    """Squared distance between oriented boxes A and B (centres, unit headings, half
    lengths and half widths; arrays that broadcast), -1 where they overlap.

    Overlap is the separating-axis test on the four edge normals; boxes apart are
    nearest at a corner of one of them, so the distance is the least of the eight
    corner-to-box distances."""
    dx, dy = bx - ax, by - ay
    cc = np.abs(aux * bux + auy * buy)
    ss = np.abs(aux * buy - auy * bux)
    separated = (
        (np.abs(dx * aux + dy * auy) > ahl + bhl * cc + bhw * ss)
        | (np.abs(dy * aux - dx * auy) > ahw + bhl * ss + bhw * cc)
        | (np.abs(dx * bux + dy * buy) > bhl + ahl * cc + ahw * ss)
        | (np.abs(dy * bux - dx * buy) > bhw + ahl * ss + ahw * cc)
    )
    best = np.full(np.broadcast(dx, cc, ahl, bhl, ahw, bhw).shape, np.inf)
    for sl in (-1.0, 1.0):
        for sw in (-1.0, 1.0):
            px = ax + sl * ahl * aux - sw * ahw * auy
            py = ay + sl * ahl * auy + sw * ahw * aux
            best = np.minimum(best, _point_box_d2(px, py, bx, by, bux, buy, bhl, bhw))
            qx = bx + sl * bhl * bux - sw * bhw * buy
            qy = by + sl * bhl * buy + sw * bhw * bux
            best = np.minimum(best, _point_box_d2(qx, qy, ax, ay, aux, auy, ahl, ahw))
    return np.where(separated, best, -1.0)
