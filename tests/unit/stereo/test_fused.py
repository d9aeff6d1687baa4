"""The fused cost (census + CNN, AD-Census form) against its definition."""

from __future__ import annotations

import numpy as np
import pytest

from edge.stereo import SGMParams, StereoMatcher, census_transform, hamming_cost_volume
from edge.stereo.feature_cost import feature_cost_row, feature_cost_volume
from edge.stereo.fused import Q_SCALE, FusedCost
from edge.stereo.sgm import aggregate_volume


def _features(grey: np.ndarray, seed: int = 0) -> np.ndarray:
    """Unit feature vectors (8, H, W) derived from the image and its shifts (deterministic)."""
    rng = np.random.default_rng(seed)
    w = rng.standard_normal((8, 3)).astype(np.float32)
    g = grey.astype(np.float32) / 255
    f = np.tensordot(w, np.stack([g, np.roll(g, 1, 1), np.roll(g, 1, 0)]), 1)
    f /= np.linalg.norm(f, axis=0, keepdims=True) + 1e-6
    return np.ascontiguousarray(f, np.float32)


def _pair(h=40, w=80, d=5):
    import cv2

    rng = np.random.default_rng(2)
    tex = cv2.GaussianBlur(rng.uniform(0, 255, (h, w + d)).astype(np.float32), (0, 0), 1.3)
    tex = cv2.normalize(tex, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    return tex[:, :w].copy(), tex[:, d : d + w].copy()  # right[x - d] == left[x]


def test_table_is_the_ad_census_sum() -> None:
    f = FusedCost(lambda_census=10.0, lambda_cnn=0.4, weight=2.0, scale=60.0)
    t = f.table()
    assert t.shape == (65, 256) and t.dtype == np.uint8
    h, q = 17, 90
    want = 60.0 * ((1 - np.exp(-q / Q_SCALE / 0.4)) + 2.0 * (1 - np.exp(-h / 10.0))) / 3.0
    assert t[h, q] == round(want)
    assert t[0, 0] == 0 and f.max_cost <= 60
    assert np.all(np.diff(t.astype(int), axis=0) >= 0) and np.all(
        np.diff(t.astype(int), axis=1) >= 0
    )


def test_fused_row_is_the_table_of_census_and_quantised_cosine() -> None:
    left, right = _pair()
    fl, fr = _features(left), _features(right)
    D = 12
    ham = hamming_cost_volume(census_transform(left), census_transform(right), D)
    q = feature_cost_volume(fl, fr, D, scale=Q_SCALE)
    lut = FusedCost().table()
    H, W = left.shape
    flt = np.empty((W, 8), np.float32)
    frt = np.empty((8, W + D), np.float32)
    nr = np.zeros(W, np.int32)
    for y in (0, 17, H - 1):
        row = ham[y].copy()
        feature_cost_row(fl, fr, y, 0, np.float32(Q_SCALE), False, nr, nr, row, flt, frt, lut,
                         True)  # fmt: skip
        np.testing.assert_array_equal(row, lut[ham[y], q[y]])


def test_fused_matcher_is_sgm_on_the_fused_volume() -> None:
    left, right = _pair()
    fl, fr = _features(left), _features(right)
    D = 16
    fused = FusedCost(lambda_census=15.0, lambda_cnn=0.3, weight=0.5)
    # bare winner-take-all: no checks, no subpixel, so the argmin of the volume is the answer
    p = SGMParams(p1=6, p2=60, uniqueness=0, subpixel=False, lr_max_diff=-1, speckle_size=0)
    m = StereoMatcher(left.shape, D, params=p, feature_dim=8, fused=fused)
    got = m.compute(left, right, features=(fl, fr))
    ham = hamming_cost_volume(census_transform(left), census_transform(right), D)
    vol = fused.table()[ham, feature_cost_volume(fl, fr, D, scale=Q_SCALE)]
    want = aggregate_volume(vol, left, 8, 6, p.p2_lut()).argmin(axis=2)
    np.testing.assert_array_equal(got, want.astype(np.float32))
    assert np.mean(got[4:-4, 20:-4] == 5) > 0.9


def test_fused_needs_features_and_valid_constants() -> None:
    left, right = _pair()
    with pytest.raises(ValueError, match="feature_dim"):
        StereoMatcher(left.shape, 16, fused=FusedCost())
    m = StereoMatcher(left.shape, 16, feature_dim=8, fused=FusedCost())
    with pytest.raises(ValueError, match="needs features"):
        m.compute(left, right)
    with pytest.raises(ValueError, match="lambdas"):
        FusedCost(lambda_cnn=0.0)
    with pytest.raises(ValueError, match="weight"):
        FusedCost(weight=-1.0)
