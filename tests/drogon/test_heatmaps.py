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
    flat = torch.zeros(4, 4)
    np.testing.assert_allclose(subcell_argmax(flat, 1.0).numpy(), [-1.5, 1.5])  # cell (0, 0)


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


def test_same_math_as_sim_heatmap():
    """The torch versions agree with the numpy ones in sim.heatmap (targets and arg-max)."""
    from sim import heatmap as np_heat

    rng = np.random.default_rng(0)
    pts = rng.uniform(-38.0, 38.0, (5, 3, 2))
    grid = BevGrid(160, 0.5)
    ref = np_heat.gaussian_heatmaps(pts, None, grid, sigma_cells=1.0, downsample=4)
    ours = gaussian_heatmaps(torch.tensor(pts, dtype=torch.float32), 40, 2.0, 2.0)
    np.testing.assert_allclose(ours.numpy(), ref, atol=1e-5)
    ref_sum = np_heat.gaussian_heatmaps(pts, None, grid, 1.0, 4, normalize="sum")
    tgt, _ = target_distributions(torch.tensor(pts, dtype=torch.float32), 40, 2.0, 2.0)
    np.testing.assert_allclose(tgt.numpy(), ref_sum, atol=1e-6)
    maps = rng.random((6, 40, 40)) ** 4 + 1e-3
    ref_xy = np_heat.raster_to_local(np_heat.argmax_subcell(maps), grid, 4)
    np.testing.assert_allclose(
        subcell_argmax_linear(torch.tensor(maps), 2.0).numpy(), ref_xy, atol=1e-4
    )
