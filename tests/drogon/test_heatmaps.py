from __future__ import annotations

import numpy as np
import pytest
import torch

from drogon.heatmaps import (
    cell_centres_m,
    downsample_mask,
    gaussian_heatmaps,
    subcell_argmax,
    subcell_argmax_linear,
    target_distributions,
)
from sim.conventions import BevGrid


def reference_heatmaps(
    points_xy_m: np.ndarray, size_px: int, res_m: float, sigma_m: float, normalize_sum=False
) -> np.ndarray:
    """Float64 numpy reference: Gaussian maps ``(..., S, S)`` of local points ``(..., 2)``.

    Cell ``(r, c)`` has its centre at ``x = (c + 0.5) res - S res / 2``,
    ``y = S res / 2 - (r + 0.5) res``; peak 1 on the point, or each map summing to 1.
    """
    half = 0.5 * size_px * res_m
    centres = (np.arange(size_px) + 0.5) * res_m  # (S,)
    p = np.asarray(points_xy_m, dtype=np.float64)
    gx = np.exp(-((centres - half - p[..., 0, None]) ** 2) / (2 * sigma_m**2))  # (..., S) columns
    gy = np.exp(-((half - centres - p[..., 1, None]) ** 2) / (2 * sigma_m**2))  # (..., S) rows
    h = gy[..., :, None] * gx[..., None, :]  # (..., S, S)
    return h / h.sum((-1, -2), keepdims=True) if normalize_sum else h


def reference_subcell_argmax(maps: np.ndarray, res_m: float) -> np.ndarray:
    """Float64 numpy reference: arg-max cell of ``(..., S, S)`` maps + parabola through logs.

    The vertex offset ``0.5 (l[-1] - l[+1]) / (l[-1] - 2 l[0] + l[+1])`` along columns and
    rows, clipped to +-0.5 cell; 0 on the border or where the logs are not concave.
    Returns ``(..., 2)`` local (x, y) metres. Maps must have one strict maximum each.
    """
    h = np.asarray(maps, dtype=np.float64)
    s = h.shape[-1]
    flat = h.reshape(-1, s, s)
    out = np.zeros((len(flat), 2))
    for i, m in enumerate(flat):
        r, c = np.unravel_index(m.argmax(), m.shape)
        logm = np.log(np.maximum(m / m[r, c], 1e-12))

        def offset(lm: float, l0: float, lp: float, k: int) -> float:
            den = lm - 2.0 * l0 + lp
            if k in (0, s - 1) or not den < 0:
                return 0.0
            return float(np.clip(0.5 * (lm - lp) / den, -0.5, 0.5))

        dx = offset(logm[r, max(c - 1, 0)], logm[r, c], logm[r, min(c + 1, s - 1)], c)
        dy = offset(logm[max(r - 1, 0), c], logm[r, c], logm[min(r + 1, s - 1), c], r)
        half = 0.5 * s * res_m
        out[i] = [(c + 0.5 + dx) * res_m - half, half - (r + 0.5 + dy) * res_m]
    return out.reshape(h.shape[:-2] + (2,))


def test_cell_centres_match_bevgrid():
    grid = BevGrid(size_px=8, res_m=2.0)
    ours = cell_centres_m(8, 2.0).numpy()
    np.testing.assert_allclose(ours, grid.cell_centres_local(), atol=1e-6)


def test_gaussian_peaks_at_the_point_cell():
    # (x, y) = (1, -3) with 2 m cells on 40x40: col = (1 + 40) / 2 = 20.5 -> 20, row = (40 + 3)/2 -> 21
    h = gaussian_heatmaps(torch.tensor([1.0, -3.0]), 40, 2.0, 2.0)
    r, c = divmod(int(h.argmax()), 40)
    assert (r, c) == (21, 20)
    assert float(h.max()) == pytest.approx(1.0)  # the point is a cell centre


@pytest.mark.parametrize("xy", [(0.3, -0.7), (-12.9, 5.2), (21.0, 33.3), (-0.99, 0.99)])
def test_subcell_argmax_recovers_gaussian_points(xy):
    p = torch.tensor(xy)
    h = gaussian_heatmaps(p, 40, 2.0, 2.0)
    np.testing.assert_allclose(subcell_argmax_linear(h, 2.0).numpy(), xy, atol=1e-3)
    # log-domain (logits) version, with an arbitrary additive constant
    logits = torch.log(h) + 3.0
    np.testing.assert_allclose(subcell_argmax(logits, 2.0).numpy(), xy, atol=1e-3)


def test_subcell_argmax_border_and_flat_give_cell_centre():
    logits = torch.full((4, 4), -5.0)
    logits[0, 3] = 0.0
    np.testing.assert_allclose(subcell_argmax(logits, 1.0).numpy(), [1.5, 1.5])
    # A flat map: which cell wins a tie is up to the kernel; any cell centre, no offset.
    xy = subcell_argmax(torch.zeros(4, 4), 1.0).numpy()
    assert set(xy.tolist()) <= {-1.5, -0.5, 0.5, 1.5}, xy


def test_subcell_argmax_is_differentiable():
    logits = torch.log(gaussian_heatmaps(torch.tensor([0.4, 0.2]), 10, 1.0, 1.0)).requires_grad_()
    subcell_argmax(logits, 1.0).sum().backward()
    assert logits.grad is not None and float(logits.grad.abs().sum()) > 0


def test_targets_sum_to_one_and_mark_outside():
    t, inside = target_distributions(torch.tensor([[0.0, 0.0], [45.0, 0.0]]), 40, 2.0, 2.0)
    assert inside.tolist() == [True, False]
    assert float(t[0].sum()) == pytest.approx(1.0)
    assert float(t[1].sum()) == 0.0


def test_downsample_mask_gives_cell_fractions():
    m = torch.zeros(1, 1, 8, 8)
    m[..., :4, :2] = 1.0
    d = downsample_mask(m, 2)
    np.testing.assert_allclose(d[0, 0].numpy(), [[0.5, 0.0], [0.0, 0.0]])


def test_phase_layout_argmax_equals_grid_argmax():
    import torch.nn.functional as F

    from drogon.heatmaps import subcell_argmax_phase
    from drogon.model import phase_to_grid

    torch.manual_seed(0)
    logits = torch.randn(6, 3, 4, 5, 5)  # (M, T, 4 phases, h, w) as a sub-pixel conv emits
    grid = F.pixel_shuffle(logits.reshape(6, 12, 5, 5), 2).reshape(6, 3, 10, 10)
    phase = logits.reshape(6, 3, 2, 2, 5, 5)
    assert torch.equal(phase_to_grid(phase), grid)
    torch.testing.assert_close(subcell_argmax_phase(phase, 2.0), subcell_argmax(grid, 2.0))


def test_same_math_as_the_numpy_reference():
    """The torch versions agree with the float64 numpy reference above (targets and arg-max)."""
    rng = np.random.default_rng(0)
    pts = rng.uniform(-38.0, 38.0, (5, 3, 2))
    ours = gaussian_heatmaps(torch.tensor(pts, dtype=torch.float32), 40, 2.0, 2.0)
    np.testing.assert_allclose(ours.numpy(), reference_heatmaps(pts, 40, 2.0, 2.0), atol=1e-5)
    tgt, _ = target_distributions(torch.tensor(pts, dtype=torch.float32), 40, 2.0, 2.0)
    ref_sum = reference_heatmaps(pts, 40, 2.0, 2.0, normalize_sum=True)
    np.testing.assert_allclose(tgt.numpy(), ref_sum, atol=1e-6)
    maps = rng.random((6, 40, 40)) ** 4 + 1e-3  # distinct values: no ties
    np.testing.assert_allclose(
        subcell_argmax_linear(torch.tensor(maps), 2.0).numpy(),
        reference_subcell_argmax(maps, 2.0),
        atol=1e-4,
    )


def test_numpy_reference_itself():
    """The reference: peak 1 on a cell centre, exp(-d^2 / 2 sigma^2) beside it, exact recovery."""
    h = reference_heatmaps(np.array([[1.0, -3.0]]), 40, 2.0, 2.0)[0]  # cell (21, 20)
    assert h[21, 20] == pytest.approx(1.0)
    assert h[21, 21] == pytest.approx(np.exp(-4.0 / 8.0))  # one 2 m cell, sigma 2 m
    pts = np.random.default_rng(1).uniform(-30.0, 30.0, (7, 2))
    np.testing.assert_allclose(
        reference_subcell_argmax(reference_heatmaps(pts, 40, 2.0, 2.0), 2.0), pts, atol=1e-6
    )
    corner = np.zeros((1, 4, 4))
    corner[0, 0, 3] = 1.0  # on the border: no refinement
    np.testing.assert_allclose(reference_subcell_argmax(corner, 1.0), [[1.5, 1.5]])
