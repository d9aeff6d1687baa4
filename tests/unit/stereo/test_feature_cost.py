"""Cost from learned features: the Numba kernel against NumPy, and through the matcher."""

from __future__ import annotations

import numpy as np
import pytest

from edge.stereo import StereoMatcher
from edge.stereo.feature_cost import feature_cost_volume


def _unit(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    f = rng.normal(size=shape).astype(np.float32)
    return f / np.linalg.norm(f, axis=0, keepdims=True)


def _reference(fl: np.ndarray, fr: np.ndarray, max_disp: int, min_disp: int, scale: float):
    _, H, W = fl.shape
    D = max_disp - min_disp
    out = np.empty((H, W, D), np.uint8)
    for k in range(D):
        d = min_disp + k
        xr = np.clip(np.arange(W) - d, 0, W - 1)
        cos = (fl * fr[:, :, xr]).sum(0)
        out[:, :, k] = np.clip(np.floor((1 - cos) * scale + 0.5), 0, 255)
    return out


@pytest.mark.parametrize("min_disp", [0, 3, -2])
def test_kernel_matches_numpy(min_disp: int) -> None:
    rng = np.random.default_rng(1)
    fl, fr = _unit(rng, (8, 5, 40)), _unit(rng, (8, 5, 40))
    got = feature_cost_volume(fl, fr, min_disp + 12, min_disp, scale=32.0)
    want = _reference(fl, fr, min_disp + 12, min_disp, 32.0)
    assert np.abs(got.astype(int) - want).max() <= 1  # float rounding at .5


def test_identical_features_cost_zero_at_true_shift() -> None:
    rng = np.random.default_rng(2)
    fr = _unit(rng, (16, 6, 60))
    fl = np.zeros_like(fr)
    fl[:, :, 7:] = fr[:, :, :-7]  # left pixel x matches right x - 7
    fl[:, :, :7] = fr[:, :, :1]
    vol = feature_cost_volume(fl, fr, 16)
    assert (vol[:, 7:, 7] == 0).all()
    assert (vol[:, 20:, :].argmin(axis=2) == 7).all()


def test_matcher_recovers_shift_from_features_and_honours_range() -> None:
    rng = np.random.default_rng(3)
    H, W, F, d = 40, 96, 16, 9
    fr = _unit(rng, (F, H, W))
    fl = np.empty_like(fr)
    fl[:, :, d:] = fr[:, :, :-d]
    fl[:, :, :d] = fr[:, :, :1]
    grey = np.full((H, W), 100, np.uint8)  # images only steer P2 here
    m = StereoMatcher((H, W), 32, feature_dim=F)
    disp = m.compute(grey, grey, features=(fl, fr)).copy()
    inner = disp[:, 24:]
    assert np.isfinite(inner).mean() > 0.95
    assert np.nanmax(np.abs(inner - d)) <= 0.5
    lo = np.full((H, W), 0, np.int32)
    hi = np.full((H, W), 31, np.int32)
    hi[:, : W // 2] = 4  # the true match is outside this half's range
    lo[:, 70:] = 12
    hi[:, 70:] = 11  # empty range: no disparity
    out = m.compute(grey, grey, disp_range=(lo, hi), features=(fl, fr))
    assert np.nanmax(out[:, : W // 2]) <= 4.5
    assert np.isnan(out[:, 70:]).all()
    assert np.nanmax(np.abs(out[:, W // 2 : 70] - d)) <= 0.5


def test_matcher_rejects_bad_features() -> None:
    m = StereoMatcher((10, 40), 16, feature_dim=4)
    g = np.zeros((10, 40), np.uint8)
    f = np.zeros((4, 10, 40), np.float32)
    with pytest.raises(ValueError, match="features"):
        m.compute(g, g, features=(f, np.zeros((10, 40, 4), np.float32)))
    with pytest.raises(ValueError, match="feature_dim"):
        StereoMatcher((10, 40), 16).compute(g, g, features=(f, f))
