"""The preview picture."""

from __future__ import annotations

import numpy as np
import pytest

from scenarios.build import build
from scenarios.presets import get_preset
from scenarios.preview import preview

pytestmark = pytest.mark.sumo


def test_preview_png(tmp_path):
    import matplotlib.image as mpimg

    files = build(get_preset("skewed-4way"), tmp_path / "s")
    png = preview(files, tmp_path / "pics" / "s.png", dpi=60)
    img = mpimg.imread(png)
    assert img.ndim == 3 and img.shape[0] > 300 and img.shape[1] > 300
    # The drivable area is drawn in asphalt grey (#5b5d61) somewhere in the picture.
    grey = np.array([0x5B, 0x5D, 0x61]) / 255.0
    assert (np.abs(img[..., :3] - grey).max(axis=-1) < 0.02).mean() > 0.01
    zoom = preview(files, tmp_path / "z.png", dpi=60, half_extent_m=30.0)
    assert zoom.is_file()
