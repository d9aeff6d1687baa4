"""SGM aggregation against a direct NumPy dynamic-programming reference."""

from __future__ import annotations

import numpy as np
import pytest

from edge.stereo import SGMParams
from edge.stereo.aggregate import aggregate_path
from edge.stereo.sgm import aggregate_volume

DIRS8 = [(0, 1), (1, 1), (1, 0), (1, -1), (0, -1), (-1, -1), (-1, 0), (-1, 1)]
DIRS4 = [(0, 1), (1, 0), (0, -1), (-1, 0)]


def numpy_path(C: np.ndarray, grey: np.ndarray, dy: int, dx: int, p1: int, lut: np.ndarray):
    """Textbook recurrence, one pixel at a time, vectorised over disparities only."""
    H, W, D = C.shape
    L = np.zeros((H, W, D), np.int64)
    ys = range(H) if dy >= 0 else range(H - 1, -1, -1)
    xs = range(W) if dx >= 0 else range(W - 1, -1, -1)
    for y in ys:
        for x in xs:
            yp, xp = y - dy, x - dx
            c = C[y, x].astype(np.int64)
            if not (0 <= yp < H and 0 <= xp < W):
                L[y, x] = c
                continue
            prev = L[yp, xp]
            m = prev.min()
            p2 = int(lut[abs(int(grey[y, x]) - int(grey[yp, xp]))])
            up = np.concatenate([prev[1:], [10**9]])
            down = np.concatenate([[10**9], prev[:-1]])
            L[y, x] = c + np.minimum.reduce([prev, up + p1, down + p1, np.full(D, m + p2)]) - m
    return L


@pytest.fixture
def volume() -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(7)
    C = rng.integers(0, 64, (9, 13, 11)).astype(np.uint8)
    grey = rng.integers(0, 256, (9, 13)).astype(np.uint8)
    return C, grey


@pytest.mark.parametrize("direction", DIRS8)
def test_one_path_equals_numpy_dp(volume, direction) -> None:
    C, grey = volume
    lut = SGMParams(p1=9, p2=90, p2_gamma=8.0).p2_lut()
    got = aggregate_path(C, grey, direction, 9, lut)
    ref = numpy_path(C, grey, *direction, 9, lut)
    np.testing.assert_array_equal(got, ref)


@pytest.mark.parametrize("paths,dirs", [(8, DIRS8), (4, DIRS4)])
def test_fused_passes_equal_sum_of_single_paths(volume, paths, dirs) -> None:
    C, grey = volume
    lut = SGMParams(p1=7, p2=100, p2_gamma=12.0).p2_lut()
    total = sum(aggregate_path(C, grey, d, 7, lut).astype(np.int64) for d in dirs)
    fused = aggregate_volume(C, grey, paths, 7, lut)
    np.testing.assert_array_equal(fused, total)


def test_p2_lut_adapts_to_intensity_step() -> None:
    lut = SGMParams(p1=10, p2=100, p2_gamma=8.0).p2_lut()
    assert lut[0] == 100
    assert lut[8] == 55  # halfway to P1 at the gamma step
    assert lut[255] == 13 and (np.diff(lut.astype(int)) <= 0).all()
    assert (SGMParams(p1=10, p2=100, p2_gamma=0).p2_lut() == 100).all()


def test_aggregate_bad_input(volume) -> None:
    C, grey = volume
    lut = SGMParams().p2_lut()
    with pytest.raises(ValueError):
        aggregate_path(C, grey, (0, 0), 7, lut)
    with pytest.raises(ValueError):
        aggregate_path(C.astype(np.int16), grey, (0, 1), 7, lut)
    with pytest.raises(ValueError):
        aggregate_volume(C, grey[:, :5], 8, 7, lut)
