"""Median filter over valid disparities and the histogram median (edge.stereo.postprocess)."""

from __future__ import annotations

import numpy as np
import pytest

from edge.stereo.postprocess import MedianFilter, masked_median


def _reference_median(disp: np.ndarray, k: int) -> np.ndarray:
    """Median of the valid pixels of each valid pixel's k x k window when more than half."""
    H, W = disp.shape
    r = k // 2
    out = disp.copy()
    for y in range(H):
        for x in range(W):
            if np.isnan(disp[y, x]):
                continue
            win = disp[max(y - r, 0) : y + r + 1, max(x - r, 0) : x + r + 1]
            v = win[np.isfinite(win)]
            if v.size >= k * k // 2 + 1:
                out[y, x] = np.median(v)
    return out


@pytest.mark.parametrize("k", [3, 5])
def test_median_filter_matches_a_reference_and_keeps_holes(k: int) -> None:
    rng = np.random.default_rng(k)
    disp = (20 + rng.normal(0, 0.3, (40, 50))).astype(np.float32)
    disp[rng.random(disp.shape) < 0.2] = np.nan  # holes
    disp[10:14, 10:30] = np.nan  # a large hole
    f = MedianFilter(disp.shape, k)
    out = f(disp)
    np.testing.assert_array_equal(np.isnan(out), np.isnan(disp))  # no hole filled or made
    ref = _reference_median(disp, k)
    np.testing.assert_allclose(out[np.isfinite(out)], ref[np.isfinite(ref)], atol=1e-6)
    assert np.nanstd(out) < 0.7 * np.nanstd(disp)  # the noise goes down


def test_median_removes_an_outlier_without_invalid_pixels_mixed_in() -> None:
    disp = np.full((12, 12), 30.0, np.float32)
    disp[5, 6] = 60.0
    disp[:, :2] = np.nan  # a plain median with NaN -> 0 would pull the pixels next to it to 0
    out = MedianFilter(disp.shape, 5)(disp)
    assert out[5, 6] == 30.0
    assert np.all(out[:, 2:] == 30.0)
    with pytest.raises(ValueError, match="3 or 5"):
        MedianFilter((4, 4), 7)


def test_masked_median_from_histogram() -> None:
    rng = np.random.default_rng(1)
    disp = rng.uniform(3.0, 60.0, (30, 40)).astype(np.float32)
    disp[rng.random(disp.shape) < 0.3] = np.nan
    mask = (rng.random(disp.shape) < 0.5).astype(np.uint8)
    hist = np.zeros(16 * 65, np.int64)
    m, n = masked_median(disp, mask, True, 0.0, hist)
    sel = disp[(mask > 0) & np.isfinite(disp)]
    assert n == sel.size
    assert abs(m - np.sort(sel)[(n - 1) // 2]) <= 1 / 32  # the lower median's bin centre
    m_all, n_all = masked_median(disp, mask, False, 0.0, hist)
    assert n_all == np.count_nonzero(np.isfinite(disp))
    every = np.sort(disp[np.isfinite(disp)])
    assert abs(m_all - every[(n_all - 1) // 2]) <= 1 / 32
    empty = np.full((4, 4), np.nan, np.float32)
    m0, n0 = masked_median(empty, mask[:4, :4], False, 0.0, hist)
    assert n0 == 0 and np.isnan(m0)
