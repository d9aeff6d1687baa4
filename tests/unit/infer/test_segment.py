"""Mask -> disparity range, and the range's effect on the matcher."""

from __future__ import annotations

import numpy as np
import pytest

from edge.infer.segment import range_from_mask
from edge.stereo import StereoMatcher


def test_range_from_mask_inside_band_outside_empty() -> None:
    mask = np.zeros((6, 8), np.uint8)
    mask[2:4, 3:6] = 1
    lo, hi = range_from_mask(mask, 5, 20)
    assert lo.dtype == np.int32 and hi.dtype == np.int32
    assert (lo[mask == 1] == 5).all() and (hi[mask == 1] == 20).all()
    assert (lo[mask == 0] > hi[mask == 0]).all()
    buf = (np.empty((6, 8), np.int32), np.empty((6, 8), np.int32))
    out = range_from_mask(mask, 0, 3, out=buf)
    assert out[0] is buf[0] and out[1] is buf[1]
    with pytest.raises(ValueError, match="d_hi"):
        range_from_mask(mask, 4, 3)


def test_matcher_leaves_pixels_outside_the_mask_invalid() -> None:
    rng = np.random.default_rng(0)
    right = rng.integers(0, 256, (60, 120), dtype=np.uint8)
    left = np.roll(right, 6, axis=1)
    mask = np.zeros((60, 120), np.uint8)
    mask[10:50, 40:100] = 1
    lo, hi = range_from_mask(mask, 0, 15)
    disp = StereoMatcher((60, 120), 32).compute(left, right, disp_range=(lo, hi))
    assert np.isnan(disp[mask == 0]).all()
    inner = disp[15:45, 50:90]
    assert np.isfinite(inner).mean() > 0.95 and np.nanmax(np.abs(inner - 6)) <= 1.0
