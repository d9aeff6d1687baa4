"""edge.stereo.pyramid: the block-mean down-sampling and the fine level's ranges against a
NumPy reference (narrow, wide, whole band, empty outside the target)."""

from __future__ import annotations

import numpy as np
import pytest

from edge.stereo.pyramid import (
    AGREE_PX,
    AUTO_COARSE_CELLS,
    auto_levels,
    coarse_range,
    coarse_shape,
    downsample,
    fine_ranges,
)


def _reference(coarse, s, band, rf, re, shape, target=None):
    """The module docstring's rule, pixel by pixel, in NumPy."""
    H, W = shape
    h, w = coarse.shape
    lo = np.empty(shape, np.int64)
    hi = np.empty(shape, np.int64)
    for y in range(H):
        for x in range(W):
            cy, cx = min(y // s, h - 1), min(x // s, w - 1)
            nb = coarse[max(cy - 1, 0) : cy + 2, max(cx - 1, 0) : cx + 2]
            v = nb[np.isfinite(nb)]
            if v.size == 0:
                a, b = band
            elif v.size == nb.size and v.max() - v.min() <= AGREE_PX:
                m = int(np.rint(s * coarse[cy, cx]))
                a, b = m - rf, m + rf
            else:
                a, b = int(np.floor(s * v.min())) - re, int(np.ceil(s * v.max())) + re
            a, b = max(a, band[0]), min(b, band[1])
            if target is not None and target[y, x] == 0:
                a, b = band[1] + 1, band[1]
            lo[y, x], hi[y, x] = a, b
    return lo, hi


@pytest.mark.parametrize("s", [2, 4])
def test_fine_ranges_equal_the_reference_on_random_coarse_maps(s: int) -> None:
    rng = np.random.default_rng(s)
    H, W = 8 * s + s - 1, 11 * s + 1  # rows and columns past the last whole block
    h, w = coarse_shape((H, W), s)
    # a smooth surface with a depth step, holes, and a hole-free smooth patch
    coarse = (10 + 0.1 * np.arange(w)[None, :] + np.zeros((h, 1))).astype(np.float32)
    coarse[:, w // 2 :] += 6
    coarse[rng.random((h, w)) < 0.15] = np.nan
    coarse[: h // 3, : w // 3] = np.nan  # nothing valid nearby: the whole band
    coarse[h - 3 :, 1:5] = 12.25
    target = (rng.random((H, W)) > 0.2).astype(np.uint8)
    lo = np.zeros((H, W), np.int32)
    hi = np.zeros((H, W), np.int32)
    for tgt in (None, target):
        got = fine_ranges(coarse, s, (3, 60), 2, 5, lo, hi, tgt)
        assert got[0] is lo and got[1] is hi
        ref = _reference(coarse, s, (3, 60), 2, 5, (H, W), tgt)
        np.testing.assert_array_equal(lo, ref[0])
        np.testing.assert_array_equal(hi, ref[1])
    width = hi - lo + 1
    assert (width == 5).any() and (width > 5).any() and (width == 58).any()  # all 3 cases
    assert (lo[target == 0] > hi[target == 0]).all()


def test_fine_ranges_hand_cases() -> None:
    """2x2 blocks of a 3x4 coarse map: narrow on the agreeing left, wide across the step,
    the band where nothing is valid, empty outside the target."""
    coarse = np.array(
        [[5.0, 5.2, 9.0, np.nan], [5.1, 5.0, 9.0, np.nan], [5.0, 5.0, 9.0, np.nan]], np.float32
    )
    lo = np.zeros((6, 8), np.int32)
    hi = np.zeros((6, 8), np.int32)
    fine_ranges(coarse, 2, (0, 40), 1, 3, lo, hi)
    assert (lo[0, 0], hi[0, 0]) == (9, 11)  # round(2 x 5.0) +- 1
    assert (lo[0, 2], hi[0, 2]) == (7, 21)  # neighbours 5.0 .. 9.0: 10 - 3 .. 18 + 3
    assert (lo[0, 7], hi[0, 7]) == (15, 21)  # next to invalid: 9.0 alone valid, +- 3
    coarse[:] = np.nan
    fine_ranges(coarse, 2, (4, 40), 1, 3, lo, hi)
    assert (lo == 4).all() and (hi == 40).all()  # nothing anywhere: the whole band
    coarse[:] = 30.0  # beyond the band: clipped away, empty
    fine_ranges(coarse, 2, (4, 40), 1, 3, lo, hi)
    assert (lo > hi).all()
    target = np.zeros((6, 8), np.uint8)
    target[2:4, 2:6] = 1
    coarse[:] = 10.0
    fine_ranges(coarse, 2, (0, 63), 1, 3, lo, hi, target)
    assert (lo[target == 1] == 19).all() and (hi[target == 1] == 21).all()
    assert (lo[target == 0] > hi[target == 0]).all()


def test_fine_ranges_bad_input() -> None:
    lo = np.zeros((8, 8), np.int32)
    hi = np.zeros((8, 8), np.int32)
    c = np.zeros((4, 4), np.float32)
    with pytest.raises(ValueError, match="float32"):
        fine_ranges(c.astype(np.float64), 2, (0, 9), 1, 2, lo, hi)
    with pytest.raises(ValueError, match="at 1/2"):
        fine_ranges(np.zeros((3, 4), np.float32), 2, (0, 9), 1, 2, lo, hi)
    with pytest.raises(ValueError, match="int32"):
        fine_ranges(c, 2, (0, 9), 1, 2, lo.astype(np.int64), hi)
    with pytest.raises(ValueError, match="fine_radius <= edge_radius"):
        fine_ranges(c, 2, (0, 9), 3, 2, lo, hi)
    with pytest.raises(ValueError, match="band"):
        fine_ranges(c, 2, (9, 0), 1, 2, lo, hi)
    with pytest.raises(ValueError, match="target"):
        fine_ranges(c, 2, (0, 9), 1, 2, lo, hi, np.ones((8, 8), bool))


@pytest.mark.parametrize("s", [2, 4])
def test_downsample_is_the_block_mean(s: int) -> None:
    rng = np.random.default_rng(0)
    img = rng.integers(0, 256, (6 * s + 1, 9 * s + s - 1), dtype=np.uint8)
    h, w = coarse_shape(img.shape, s)
    out = np.empty((h, w), np.uint8)
    assert downsample(img, s, out) is out
    blocks = img[: h * s, : w * s].reshape(h, s, w, s).astype(np.float64).mean(axis=(1, 3))
    assert np.abs(out.astype(np.float64) - blocks).max() <= 0.5 + 1e-9
    with pytest.raises(ValueError, match="out must be"):
        downsample(img, s, np.empty((h + 1, w), np.uint8))
    with pytest.raises(ValueError, match="uint8"):
        downsample(img.astype(np.float32), s, out)


def test_coarse_range_and_shape() -> None:
    assert coarse_range(0, 128, 2) == (0, 64)
    assert coarse_range(5, 255, 4) == (1, 64)  # x 4 covers 4 .. 256
    assert coarse_shape((481, 641), 2) == (240, 320)
    with pytest.raises(ValueError, match="scale"):
        coarse_shape((480, 640), 3)


def test_levels_by_the_frame() -> None:
    """stereo.levels = 0: two levels for the rig and the shared scenes' sizes, three where
    the coarse level at 1/2 would pass AUTO_COARSE_CELLS (1280x960x256), two again with a
    fused fine cost (stride 2)."""
    assert auto_levels((480, 640), 128) == 2
    assert auto_levels((497, 941), 160) == 2  # the largest shared scene, a wide range
    assert auto_levels((960, 1280), 256) == 3
    assert auto_levels((960, 1280), 256, fine_fused=True) == 2
    assert auto_levels((3, 640), 128) == 2  # too small for 1/4
    # the boundary: exactly AUTO_COARSE_CELLS at 1/2 stays two, one disparity more is three
    h, w = 480, 640
    d = 2 * AUTO_COARSE_CELLS // ((h // 2) * (w // 2))
    assert auto_levels((h, w), d) == 2 and auto_levels((h, w), d + 2) == 3
