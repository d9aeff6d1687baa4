"""Census transform and Hamming costs on hand-made inputs."""

from __future__ import annotations

import numpy as np
import pytest

from edge.stereo import census_transform, hamming_cost_volume
from edge.stereo.postprocess import to_grey_into


def test_census_3x3_hand_computed() -> None:
    img = np.array([[10, 20, 30], [40, 50, 60], [70, 80, 90]], np.uint8)
    sig = census_transform(img, (3, 3))
    # centre 50: neighbours row-major 10 20 30 40 [50] 60 70 80 90 -> darker: 1 1 1 1 0 0 0 0 0
    assert sig[1, 1] == 0b111100000
    # corner (0, 0) = 10 with replicated border: nothing is darker
    assert sig[0, 0] == 0
    # corner (2, 2) = 90: every neighbour but itself (and its replicas) is darker
    # window 50 60 60 / 80 90 90 / 80 90 90: darker 1 1 1 / 1 0 0 / 1 0 0
    assert sig[2, 2] == 0b111100100


def test_census_matches_numpy_reference_9x7() -> None:
    rng = np.random.default_rng(3)
    img = rng.integers(0, 256, (23, 31)).astype(np.uint8)
    pad = np.pad(img, ((3, 3), (4, 4)), mode="edge")
    ref = np.zeros(img.shape, np.uint64)
    for dy in range(7):
        for dx in range(9):
            ref = (ref << np.uint64(1)) | (pad[dy : dy + 23, dx : dx + 31] < img).astype(np.uint64)
    np.testing.assert_array_equal(census_transform(img), ref)


def test_hamming_cost_is_popcount_of_xor_with_border_clamp() -> None:
    cl = np.array([[0b1011, 0b0000, 0b1111]], np.uint64)
    cr = np.array([[0b0001, 0b1000, 0b1110]], np.uint64)
    cost = hamming_cost_volume(cl, cr, max_disp=3)
    assert cost.shape == (1, 3, 3) and cost.dtype == np.uint8
    # x=2: d=0 -> 1111^1110 = 1 bit; d=1 -> 1111^1000 = 3; d=2 -> 1111^0001 = 3
    assert cost[0, 2].tolist() == [1, 3, 3]
    # x=0, d=1 and d=2 fall left of the image: clamped to column 0
    assert cost[0, 0].tolist() == [2, 2, 2]
    # min_disp shifts the search: d=1..2 at x=2 -> columns 1, 0
    assert hamming_cost_volume(cl, cr, 3, min_disp=1)[0, 2].tolist() == [3, 3]


def test_census_bad_input() -> None:
    with pytest.raises(ValueError, match="uint8"):
        census_transform(np.zeros((4, 4), np.float32))
    with pytest.raises(ValueError, match="odd"):
        census_transform(np.zeros((4, 4), np.uint8), (4, 3))
    with pytest.raises(ValueError, match="64"):
        census_transform(np.zeros((4, 4), np.uint8), (9, 9))
    with pytest.raises(ValueError):
        hamming_cost_volume(np.zeros((2, 2), np.uint64), np.zeros((2, 3), np.uint64), 2)


def test_grey_conversion_weights() -> None:
    rgb = np.zeros((1, 3, 3), np.uint8)
    rgb[0, 0] = (255, 0, 0)
    rgb[0, 1] = (0, 255, 0)
    rgb[0, 2] = (255, 255, 255)
    out = np.empty((1, 3), np.uint8)
    to_grey_into(rgb, out)
    assert out[0].tolist() == [77, 149, 255]
