"""Torch heatmaps on the BEV grid: Gaussian targets and sub-cell argmax.

Grid convention (:class:`sim.conventions.BevGrid`): ``S x S`` cells of ``res_m``
centred on the local frame's origin, +x right (increasing column), +y up
(decreasing row); cell ``(r, c)`` has its centre at
``x = (c + 0.5) * res_m - S * res_m / 2`` and ``y = S * res_m / 2 - (r + 0.5) * res_m``.

Math (the same as ``sim.heatmap.gaussian_heatmaps`` / ``argmax_subcell``, tested
against them; here sigma is given in metres, there in heatmap cells):

* Gaussian heatmap of a point ``p``: ``H(r, c) = exp(-|centre(r, c) - p|^2 / (2 sigma^2))``
  evaluated at cell centres (peak 1 when ``p`` is on a centre). The training
  target is that heatmap divided by its sum, a distribution over cells; a point
  outside the grid extent gets an all-zero target (and is left out of the loss).
* Sub-cell argmax: take the arg-max cell, then fit a parabola through the
  log-values of the cell and its two neighbours, separately along columns and
  rows; the vertex offset ``0.5 * (l[-1] - l[+1]) / (l[-1] - 2 l[0] + l[+1])``
  (clamped to +-0.5 cell) is exact for a sampled Gaussian. On the grid border,
  or when the three values are not strictly concave, the offset is 0. The
  offset is differentiable in the log-values, which is what the dispersion
  and inconsistency penalties need.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F


def cell_centres_m(size_px: int, res_m: float, device: torch.device | None = None) -> torch.Tensor:
    """``(S, S, 2)`` float32 local-frame (x, y) metres of every cell centre, indexed [row, col]."""
    half = 0.5 * size_px * res_m
    idx = (torch.arange(size_px, dtype=torch.float32, device=device) + 0.5) * res_m
    xs = idx - half  # (S,) by column
    ys = half - idx  # (S,) by row
    yy, xx = torch.meshgrid(ys, xs, indexing="ij")
    return torch.stack([xx, yy], dim=-1)  # (S, S, 2)


def gaussian_heatmaps(
    xy_m: torch.Tensor, size_px: int, res_m: float, sigma_m: float
) -> torch.Tensor:
    """Unnormalised Gaussian heatmaps at points.

    Args:
        xy_m: ``(..., 2)`` local-frame points, metres.
        size_px: grid cells per side.
        res_m: cell size, metres.
        sigma_m: Gaussian standard deviation, metres.

    Returns:
        ``(..., S, S)`` float32 with values in (0, 1].
    """
    centres = cell_centres_m(size_px, res_m, xy_m.device)  # (S, S, 2)
    diff = centres - xy_m[..., None, None, :].float()  # (..., S, S, 2)
    return torch.exp(-(diff**2).sum(-1) / (2.0 * sigma_m**2))  # (..., S, S)


def target_distributions(
    xy_m: torch.Tensor, size_px: int, res_m: float, sigma_m: float
) -> tuple[torch.Tensor, torch.Tensor]:
    """Gaussian heatmaps normalised to sum 1, and which points fall on the grid.

    Returns:
        ``(target (..., S, S), inside (...))``; ``target`` is zero where the
        point is outside the grid extent (``inside`` False).
    """
    half = 0.5 * size_px * res_m
    inside = (xy_m.abs() < half).all(dim=-1)  # (...)
    heat = gaussian_heatmaps(xy_m, size_px, res_m, sigma_m)
    total = heat.sum(dim=(-2, -1), keepdim=True).clamp_min(1e-12)
    target = heat / total * inside[..., None, None]
    return target, inside


def _parabola_offset(
    centre: torch.Tensor, lo: torch.Tensor, hi: torch.Tensor, pos: torch.Tensor, size: int
) -> torch.Tensor:
    """Vertex offset (cells) of the parabola through ``(-1, lo), (0, centre), (1, hi)``."""
    denom = lo - 2.0 * centre + hi
    ok = (pos > 0) & (pos < size - 1) & (denom < -1e-6)
    safe = torch.where(ok, denom, -torch.ones_like(denom))
    off = 0.5 * (lo - hi) / safe
    return torch.where(ok, off.clamp(-0.5, 0.5), torch.zeros_like(off))


def subcell_argmax(log_heat: torch.Tensor, res_m: float) -> torch.Tensor:
    """Location of each heatmap's maximum, refined below the cell size.

    Args:
        log_heat: ``(..., S, S)`` log-heatmaps (logits or log-probabilities; an
            additive constant per map does not matter).
        res_m: cell size, metres.

    Returns:
        ``(..., 2)`` float32 local-frame (x, y) metres. Differentiable in
        ``log_heat`` through the parabola offsets.
    """
    *lead, s_rows, s_cols = log_heat.shape
    assert s_rows == s_cols, "heatmaps must be square"
    s = s_rows
    flat = log_heat.reshape(-1, s, s)  # (M, S, S)
    m = flat.shape[0]
    idx = flat.reshape(m, -1).max(dim=-1).indices  # (M,)  (max is faster than argmax on CPU)
    row, col = idx // s, idx % s  # (M,), (M,)
    ar = torch.arange(m, device=log_heat.device)

    c_lo, c_hi = (col - 1).clamp(0, s - 1), (col + 1).clamp(0, s - 1)
    r_lo, r_hi = (row - 1).clamp(0, s - 1), (row + 1).clamp(0, s - 1)
    centre = flat[ar, row, col]
    dx = _parabola_offset(centre, flat[ar, row, c_lo], flat[ar, row, c_hi], col, s)  # (M,) cells
    dy = _parabola_offset(centre, flat[ar, r_lo, col], flat[ar, r_hi, col], row, s)  # (M,) cells
    half = 0.5 * s * res_m
    x = (col.float() + 0.5 + dx) * res_m - half
    y = half - (row.float() + 0.5 + dy) * res_m
    return torch.stack([x, y], dim=-1).reshape(*lead, 2)  # (..., 2)


def subcell_argmax_phase(phase: torch.Tensor, res_m: float) -> torch.Tensor:
    """:func:`subcell_argmax` of heatmaps stored in sub-pixel *phase layout*.

    Args:
        phase: ``(..., 2, 2, h, w)`` log-heatmaps where fine cell ``(2a + i, 2b + j)``
            of the ``2h x 2w`` grid is ``phase[..., i, j, a, b]`` (the layout before
            a pixel shuffle).
        res_m: fine cell size, metres.

    Returns:
        ``(..., 2)`` the same values :func:`subcell_argmax` gives on the shuffled
        grid, without materialising it.
    """
    *lead, two_i, two_j, h, w = phase.shape
    assert two_i == two_j == 2 and h == w, "phase layout must be (..., 2, 2, h, h)"
    s = 2 * h
    flat = phase.reshape(-1, 4 * h * w)  # (M, 4hw)
    m = flat.shape[0]
    idx = flat.max(dim=-1).indices  # (M,)
    ph, rem = idx // (h * w), idx % (h * w)
    row = 2 * (rem // w) + ph // 2  # fine row
    col = 2 * (rem % w) + ph % 2  # fine col
    ar = torch.arange(m, device=phase.device)

    def at(r: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
        r, c = r.clamp(0, s - 1), c.clamp(0, s - 1)
        return flat[ar, ((r % 2) * 2 + c % 2) * (h * w) + (r // 2) * w + c // 2]

    centre = at(row, col)
    dx = _parabola_offset(centre, at(row, col - 1), at(row, col + 1), col, s)
    dy = _parabola_offset(centre, at(row - 1, col), at(row + 1, col), row, s)
    half = 0.5 * s * res_m
    x = (col.float() + 0.5 + dx) * res_m - half
    y = half - (row.float() + 0.5 + dy) * res_m
    return torch.stack([x, y], dim=-1).reshape(*lead, 2)


def subcell_argmax_linear(heat: torch.Tensor, res_m: float) -> torch.Tensor:
    """:func:`subcell_argmax` for linear-valued (non-negative) heatmaps."""
    return subcell_argmax(torch.log(heat.clamp_min(1e-30)), res_m)


def downsample_mask(mask: torch.Tensor, out_size_px: int) -> torch.Tensor:
    """Average-pool a ``(B, 1, H, W)`` mask to ``(B, 1, S, S)`` (fraction of each cell)."""
    factor = mask.shape[-1] // out_size_px
    if factor == 1:
        return mask.float()
    return F.avg_pool2d(mask.float(), kernel_size=factor, stride=factor)


# ----------------------------------------------------------------------------- offsets
#
# The offset read-out (``DrogonConfig.offset_head``): each cell carries a regressed
# offset ``(dx, dy)`` in cells from its centre (+x right, +y up, as the local frame);
# a point is the arg-max cell's centre plus that cell's offset. Offsets are trained
# on the ground-truth cell and its neighbours (:func:`offset_loss`), so a read-out
# one cell off the truth still lands on it.

OFFSET_RADIUS = 1
"""Offsets are trained on the ground-truth cell and its neighbours up to this many cells."""


def argmax_offset(logits: torch.Tensor, offsets: torch.Tensor, res_m: float) -> torch.Tensor:
    """Arg-max cell centre plus its regressed offset.

    Args:
        logits: ``(..., S, S)`` heatmap logits.
        offsets: ``(..., 2, S, S)`` per-cell offsets in cells, (dx, dy).
        res_m: cell size, metres.

    Returns:
        ``(..., 2)`` local-frame (x, y) metres; differentiable in ``offsets``.
    """
    *lead, s, _ = logits.shape
    flat = logits.reshape(-1, s * s)  # (M, S*S)
    idx = flat.max(dim=-1).indices  # (M,)
    off = offsets.reshape(-1, 2, s * s)  # (M, 2, S*S)
    picked = off.gather(2, idx[:, None, None].expand(-1, 2, 1))[..., 0]  # (M, 2)
    row, col = idx // s, idx % s
    half = 0.5 * s * res_m
    x = (col.float() + 0.5 + picked[:, 0]) * res_m - half
    y = half - (row.float() + 0.5 - picked[:, 1]) * res_m
    return torch.stack([x, y], dim=-1).reshape(*lead, 2)


def argmax_offset_phase(phase: torch.Tensor, off_phase: torch.Tensor, res_m: float) -> torch.Tensor:
    """:func:`argmax_offset` of heatmaps and offsets in sub-pixel phase layout.

    Args:
        phase: ``(..., 2, 2, h, w)`` logits (fine cell ``(2a + i, 2b + j)`` at ``[..., i, j, a, b]``).
        off_phase: ``(..., 2, 2, 2, h, w)`` offsets in cells, ``[..., d, i, j, a, b]``.
        res_m: fine cell size, metres.

    Returns:
        ``(..., 2)``: the same values as :func:`argmax_offset` on the shuffled grids.
    """
    *lead, _, _, h, w = phase.shape
    s = 2 * h
    flat = phase.reshape(-1, 4 * h * w)  # (M, 4hw)
    idx = flat.max(dim=-1).indices  # (M,) index into (i, j, a, b)
    off = off_phase.reshape(-1, 2, 4 * h * w)  # (M, 2, 4hw)
    picked = off.gather(2, idx[:, None, None].expand(-1, 2, 1))[..., 0]  # (M, 2)
    ph, rem = idx // (h * w), idx % (h * w)
    row = 2 * (rem // w) + ph // 2
    col = 2 * (rem % w) + ph % 2
    half = 0.5 * s * res_m
    x = (col.float() + 0.5 + picked[:, 0]) * res_m - half
    y = half - (row.float() + 0.5 - picked[:, 1]) * res_m
    return torch.stack([x, y], dim=-1).reshape(*lead, 2)


def offset_loss(
    offsets: torch.Tensor, xy_m: torch.Tensor, valid: torch.Tensor, res_m: float
) -> torch.Tensor:
    """Smooth-L1 offset regression at the ground-truth cell and its neighbours.

    Args:
        offsets: ``(A, T, 2, S, S)`` predicted offsets, cells.
        xy_m: ``(A, T, 2)`` ground-truth points, local frame.
        valid: ``(A, T)`` steps with a point on the grid.
        res_m: cell size, metres.

    Returns:
        ``(A,)`` mean over the agent's valid steps and in-grid neighbour cells of
        the summed (dx, dy) smooth-L1 error, in cells (0 for an agent with none).
    """
    a, t, _, s, _ = offsets.shape
    half = 0.5 * s * res_m
    col = torch.floor((xy_m[..., 0] + half) / res_m).long()  # (A, T)
    row = torch.floor((half - xy_m[..., 1]) / res_m).long()  # (A, T)
    d = torch.arange(-OFFSET_RADIUS, OFFSET_RADIUS + 1, device=offsets.device)
    rows = (row[..., None, None] + d[:, None]).expand(a, t, len(d), len(d))  # (A, T, n, n)
    cols = (col[..., None, None] + d[None, :]).expand(a, t, len(d), len(d))  # (A, T, n, n)
    ok = (rows >= 0) & (rows < s) & (cols >= 0) & (cols < s) & valid[..., None, None]
    cx = (cols.float() + 0.5) * res_m - half
    cy = half - (rows.float() + 0.5) * res_m
    tgt = torch.stack(
        [(xy_m[..., 0, None, None] - cx) / res_m, (xy_m[..., 1, None, None] - cy) / res_m], dim=2
    )  # (A, T, 2, n, n)
    idx = (rows.clamp(0, s - 1) * s + cols.clamp(0, s - 1)).flatten(2)  # (A, T, n*n)
    pred = offsets.flatten(3).gather(3, idx[:, :, None].expand(-1, -1, 2, -1))  # (A, T, 2, n*n)
    err = F.smooth_l1_loss(pred, tgt.flatten(3), reduction="none").sum(2)  # (A, T, n*n)
    w = ok.flatten(2).float()
    return (err * w).sum((1, 2)) / w.sum((1, 2)).clamp_min(1.0)
