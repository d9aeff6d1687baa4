"""edge.geometry.rectify: BandRectifier (fixed-point maps, caller buffers) and BandSelector."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from edge.core.errors import ShapeMismatchError
from edge.geometry.calibration import Band, CalibrationSet, band_edges
from edge.geometry.rectify import BandRectifier, BandSelector, band_maps

W, H = 160, 120


def rig_band(dist: float, lo: float, hi: float, k1: float) -> Band:
    k = np.array([[150.0, 0, 79.5], [0, 150.0, 59.5], [0, 0, 1]])
    d = np.array([k1, 0.0, 0.0, 0.0, 0.0])
    R, T = cv2.Rodrigues(np.array([0.0, 0.01, 0.0]))[0], np.array([[-0.1], [0.0], [0.0]])
    R1, R2, P1, P2, Q, _, _ = cv2.stereoRectify(k, d, k, d, (W, H), R, T, alpha=0)
    return Band(dist, lo, hi, k, d, k, d, R, T.ravel(), R1, R2, P1, P2, Q, 0.1, 5)


@pytest.fixture
def cal() -> CalibrationSet:
    dists = [0.5, 0.6, 0.7]
    edges = band_edges(dists)
    bands = tuple(
        rig_band(d, lo, hi, 0.05 * i)
        for i, (d, (lo, hi)) in enumerate(zip(dists, edges, strict=True))
    )
    return CalibrationSet((W, H), bands)


def test_rectify_into_buffers_matches_float_maps(cal) -> None:
    rect = BandRectifier(cal)
    assert rect.n_bands == 3 and rect.memory_bytes == 3 * 2 * W * H * 6  # int16 xy + uint16
    rng = np.random.default_rng(0)
    left = cv2.GaussianBlur(rng.integers(0, 256, (H, W), dtype=np.uint8), (0, 0), 1.5)
    right = np.roll(left, -7, axis=1)
    out_l, out_r = np.zeros_like(left), np.zeros_like(right)
    for band in range(3):
        rect.rectify(left, right, band, out_l, out_r)
        (mx, my), _ = band_maps(cal.bands[band], (W, H), fixed_point=False)
        ref = cv2.remap(left, mx, my, cv2.INTER_LINEAR)
        assert np.abs(out_l.astype(int) - ref).mean() < 0.6  # fixed point: 1/32 px steps
    # different bands give different images (the distortion differs)
    rect.rectify(left, right, 0, out_l, out_r)
    first = out_l.copy()
    rect.rectify(left, right, 2, out_l, out_r)
    assert np.abs(first.astype(int) - out_l).mean() > 1.0


def test_rectify_rgb_and_bad_input(cal) -> None:
    rect = BandRectifier(cal)
    rgb = np.zeros((H, W, 3), np.uint8)
    out = np.empty_like(rgb), np.empty_like(rgb)
    rect.rectify(rgb, rgb, 1, *out)
    with pytest.raises(ShapeMismatchError, match="left image"):
        rect.rectify(np.zeros((H, W + 1), np.uint8), np.zeros((H, W), np.uint8), 0, *out)
    with pytest.raises(ShapeMismatchError, match="out_left"):
        rect.rectify(rgb[..., 0].copy(), rgb[..., 0].copy(), 0, *out)
    with pytest.raises(IndexError, match="band 3"):
        rect.rectify(rgb, rgb, 3, *out)


def test_selector_hysteresis_hand_case(cal) -> None:
    """Bands [0, .55) [.55, .65) [.65, inf), margin 1 cm, window 3."""
    sel = BandSelector(cal, window=3, margin_m=0.01)
    assert sel.band == 1 and sel.update(None) == 1  # nothing seen: the middle band
    assert sel.update(0.555) == 1
    assert sel.update(0.545) == 1  # median 0.55: inside
    assert sel.update(0.545) == 1  # median 0.545: past the edge by only 5 mm
    assert sel.update(0.53) == 1  # median of (.545, .545, .53) = .545: still within margin
    assert sel.update(0.53) == 0  # median .53: 2 cm past the edge -> band 0
    assert sel.update(0.555) == 0  # window (.53, .53, .555): median .53
    assert sel.update(0.555) == 0  # median .555: within 1 cm of band 0's edge, stay
    assert sel.update(0.62) == 0  # median .555
    assert sel.update(0.62) == 1  # median .62: past .56 -> the band holding .62
    assert sel.update(float("nan")) == 1 and sel.update(-1.0) == 1  # ignored
    assert sel.update(0.9) == 1  # (.62, .62, .9) median .62
    assert sel.update(0.9) == 2  # median .9: straight to the far band
    assert sel.median_depth_m == pytest.approx(0.9)


def test_selector_bad_arguments(cal) -> None:
    with pytest.raises(ValueError, match="window"):
        BandSelector(cal, window=0)
    with pytest.raises(ValueError, match="initial"):
        BandSelector(cal, initial=3)
    assert BandSelector(cal, initial=0).update(None) == 0
