from __future__ import annotations

import numpy as np
import pytest
import torch

from sim.conventions import BevGrid
from sim.heatmap import (
    HeatmapConfig,
    argmax_subcell,
    argmax_subcell_torch,
    gaussian_heatmaps,
    heatmap_grid,
    raster_to_local,
)

GRID = BevGrid(160, 0.5)


def test_peak_at_the_point_and_shape():
    # Cell (r, c) = (69, 100) has its centre at local (10.25, 5.25).
    pts = np.array([[[10.25, 5.25], [-3.0, 0.0]]])  # (1 agent, 2 steps, 2)
    hm = gaussian_heatmaps(pts, None, GRID, sigma_cells=2.0)
    assert hm.shape == (1, 2, 160, 160) and hm.dtype == np.float32
    assert np.unravel_index(hm[0, 0].argmax(), (160, 160)) == (69, 100)
    assert hm[0, 0, 69, 100] == pytest.approx(1.0)
    assert hm[0, 0, 69, 101] == pytest.approx(np.exp(-1 / 8), rel=1e-6)  # one cell: exp(-1/(2 s^2))
    assert hm[0, 0, 71, 100] == pytest.approx(np.exp(-4 / 8), rel=1e-6)


def test_invalid_points_give_zero_maps_and_sum_normalization():
    pts = np.zeros((3, 4, 2))
    valid = np.ones((3, 4), bool)
    valid[1, 2] = False
    hm = gaussian_heatmaps(pts, valid, GRID, sigma_cells=1.5, normalize="sum")
    assert not hm[1, 2].any()
    sums = hm.sum(axis=(-1, -2))
    np.testing.assert_allclose(sums[valid], 1.0, rtol=1e-5)
    far = gaussian_heatmaps(np.array([[1e4, 0.0]]), None, GRID, normalize="sum")
    assert not far.any()  # far outside the grid: nothing to normalize, all zero


def test_downsampled_grid():
    hg = heatmap_grid(GRID, 4)
    assert hg == BevGrid(40, 2.0)
    hm = gaussian_heatmaps(np.array([[3.0, 1.0]]), None, GRID, sigma_cells=1.0, downsample=4)
    assert hm.shape == (1, 40, 40)
    r, c = np.unravel_index(hm[0].argmax(), (40, 40))
    assert (r, c) == (19, 21)  # floor(20 - 1 / 2), floor(20 + 3 / 2)
    with pytest.raises(ValueError, match="divide the grid size 160"):
        heatmap_grid(GRID, 3)


def test_argmax_subcell_recovers_sub_cell_offsets():
    rng = np.random.default_rng(0)
    pts = rng.uniform(-30, 30, (5, 7, 2))
    for ds, sigma in ((1, 1.0), (2, 1.5), (4, 0.8)):
        hm = gaussian_heatmaps(pts, None, GRID, sigma_cells=sigma, downsample=ds)
        uv = argmax_subcell(hm)
        assert uv.shape == (5, 7, 2)
        back = raster_to_local(uv, GRID, ds)
        cell_m = GRID.res_m * ds
        err_cells = np.abs(back - pts) / cell_m
        assert err_cells.max() < 0.1
        assert np.median(err_cells) < 1e-3  # exact for an untruncated Gaussian (float32 maps)


def test_argmax_subcell_edges_and_torch_twin():
    hm = np.zeros((2, 10, 10), np.float32)
    hm[0, 0, 9] = 1.0  # a corner: no refinement possible
    hm[1, 4, 5], hm[1, 4, 6] = 1.0, 0.5
    uv = argmax_subcell(hm)
    np.testing.assert_allclose(uv[0], [9.5, 0.5])
    assert 5.5 < uv[1, 0] < 6.0 and uv[1, 1] == pytest.approx(4.5)
    rng = np.random.default_rng(1)
    maps = gaussian_heatmaps(
        rng.uniform(-35, 35, (3, 4, 2)), None, GRID, sigma_cells=1.3, downsample=2
    )
    np.testing.assert_allclose(
        argmax_subcell_torch(torch.from_numpy(maps)).numpy(), argmax_subcell(maps), atol=1e-9
    )
    np.testing.assert_allclose(argmax_subcell_torch(torch.from_numpy(hm)).numpy(), uv, atol=1e-9)


def test_bad_inputs():
    with pytest.raises(ValueError, match="shape \\(..., T, 2\\)"):
        gaussian_heatmaps(np.zeros((3, 3)), None, GRID)
    with pytest.raises(ValueError, match="valid has shape"):
        gaussian_heatmaps(np.zeros((3, 2)), np.ones(4, bool), GRID)
    with pytest.raises(ValueError, match="NaN"):
        gaussian_heatmaps(np.array([[np.nan, 0.0]]), None, GRID)
    # NaN at an invalid entry is fine (it is ignored).
    assert not gaussian_heatmaps(np.array([[np.nan, 0.0]]), np.array([False]), GRID).any()
    with pytest.raises(ValueError, match="normalize 'max'"):
        HeatmapConfig(normalize="max")
    with pytest.raises(ValueError, match="unknown HeatmapConfig keys \\['sigma'\\]"):
        HeatmapConfig.from_dict({"sigma": 1.0})
