"""Fills tried against ``edge.stereo.postprocess.fill_invalid`` in ``bench/fill_checks.py``
and measured worse on the training scenes (BENCHMARKS.md, issue 15 item 5): kept here so the
figures can be rerun, not shipped.

- ``BoundedFill``: row and column runs, interpolated where the two ends agree, the shorter
  run's value where row and column disagree.
- ``fill_directions`` + ``occlusion_mask``: Hirschmueller's 8-direction fill (second-lowest
  for occlusions, median for mismatches).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

INVALID = np.float32(np.nan)


@njit(cache=True, boundscheck=False)
def _fill_line(src, dst, run, n, max_run, interp):  # pragma: no cover
    """One line (a row or a column) of ``BoundedFill``: each run of invalid pixels of
    ``src`` (1-D views, length n) gets, in ``dst``, the line between its two ends where they
    are within ``interp`` px of each other, else the smaller (the background), else the one
    end a border run has; ``run`` gets the run's length (0 at valid pixels). Runs longer
    than ``max_run`` (> 0) stay invalid."""
    x = 0
    while x < n:
        v = src[x]
        if not np.isnan(v):
            dst[x] = v
            run[x] = 0
            x += 1
            continue
        x1 = x
        while x1 < n and np.isnan(src[x1]):
            x1 += 1
        length = x1 - x
        a = src[x - 1] if x > 0 else np.float32(np.nan)
        b = src[x1] if x1 < n else np.float32(np.nan)
        ok = max_run <= 0 or length <= max_run
        for i in range(x, x1):
            run[i] = length
            dst[i] = INVALID
            if not ok:
                continue
            if np.isnan(a):
                dst[i] = b
            elif np.isnan(b):
                dst[i] = a
            elif abs(a - b) <= interp:
                t = np.float32(i - x + 1) / np.float32(length + 1)
                dst[i] = a + t * (b - a)
            else:
                dst[i] = min(a, b)
        x = x1


@njit(cache=True, parallel=True, boundscheck=False)
def _fill_rows_cols(disp, hv, runs, max_run, interp):  # pragma: no cover
    H, W = disp.shape
    for y in prange(H):
        _fill_line(disp[y], hv[0, y], runs[0, y], W, max_run, interp)
    for x in prange(W):
        _fill_line(disp[:, x], hv[1, :, x], runs[1, :, x], H, max_run, interp)


@njit(cache=True, parallel=True, boundscheck=False)
def _merge_fills(disp, hv, runs, interp, out):  # pragma: no cover
    """out: disp where valid; else the row's and the column's fill, averaged where they
    agree within ``interp`` px, else the one from the shorter run (the nearer support:
    an occlusion is a narrow band beside a depth edge, a bubble a blob), the smaller on a
    tie; else whichever exists. Returns the number of pixels filled."""
    H, W = disp.shape
    filled = np.zeros(H, np.int64)
    for y in prange(H):
        for x in range(W):
            v = disp[y, x]
            if not np.isnan(v):
                out[y, x] = v
                continue
            h = hv[0, y, x]
            c = hv[1, y, x]
            if np.isnan(h):
                v = c
            elif np.isnan(c):
                v = h
            elif abs(h - c) <= interp:
                v = np.float32(0.5) * (h + c)
            elif runs[0, y, x] < runs[1, y, x]:
                v = h
            elif runs[1, y, x] < runs[0, y, x]:
                v = c
            else:
                v = min(h, c)
            out[y, x] = v
            if not np.isnan(v):
                filled[y] += 1
    return filled.sum()


class BoundedFill:
    """Fill invalid pixels from their nearest valid ones along the row and the column, up to
    a run length; leave the rest invalid.

    Each run of invalid pixels, in its row and in its column, is bridged by the line between
    its two ends where they are within ``interp`` px (a mismatch on one surface, e.g. a
    bubble), else takes the smaller end (an occlusion belongs to the farther surface, as
    ``fill_invalid``). A pixel gets the mean of its row's and column's values where they
    agree, else the value from the shorter of its two runs. Runs longer than ``max_run`` px
    (0: no bound) are not filled from, and a pixel with no bounded run stays invalid, so
    large holes (a bubble cloud, a region no check trusted) are left for the caller.
    Every buffer is allocated here, once: ``BYTES_PER_PIXEL`` per pixel.
    """

    BYTES_PER_PIXEL = 20  # float32 x 2 + int32 x 2 + float32 output

    def __init__(self, shape: tuple[int, int], max_run: int = 0, interp: float = 1.0) -> None:
        if max_run < 0:
            raise ValueError(f"max_run must be >= 0 (0: no bound), got {max_run}")
        if not interp >= 0:
            raise ValueError(f"interp must be >= 0 px, got {interp}")
        H, W = (int(shape[0]), int(shape[1]))
        if H < 1 or W < 1:
            raise ValueError(f"shape must be (H >= 1, W >= 1), got {shape}")
        self.shape = (H, W)
        self.max_run = int(max_run)
        self.interp = np.float32(interp)
        self._hv = np.empty((2, H, W), np.float32)
        self._runs = np.empty((2, H, W), np.int32)
        self.out = np.empty((H, W), np.float32)
        self.filled = 0  # pixels filled by the last call

    @property
    def nbytes(self) -> int:
        return self._hv.nbytes + self._runs.nbytes + self.out.nbytes

    def __call__(self, disp: np.ndarray) -> np.ndarray:
        """float32 (H, W), NaN invalid -> the filled map (``self.out``, reused)."""
        if not isinstance(disp, np.ndarray) or disp.dtype != np.float32:
            raise ValueError("disp must be a float32 ndarray")
        if disp.shape != self.shape:
            raise ValueError(f"disp must be {self.shape}, got {disp.shape}")
        _fill_rows_cols(disp, self._hv, self._runs, self.max_run, self.interp)
        self.filled = int(_merge_fills(disp, self._hv, self._runs, self.interp, self.out))
        return self.out


@njit(cache=True, parallel=True, boundscheck=False)
def fill_directions(disp, occluded, max_run, out):  # pragma: no cover
    """Hirschmueller's fill (TPAMI 2008, sec. 3.5), bounded: each invalid pixel of ``disp``
    looks along 8 directions for the nearest valid pixel at most ``max_run`` px away (0: to
    the border) and takes, where ``occluded`` (uint8 (H, W), nonzero: the left-right check
    found a nearer surface in its match) the second-lowest of the values found (the
    background, robust to one wrong neighbour), else their median; with one value found,
    that one; with none it stays invalid. out float32 (H, W); returns the pixels filled."""
    H, W = disp.shape
    reach = max_run if max_run > 0 else H + W
    filled = np.zeros(H, np.int64)
    for y in prange(H):
        buf = np.empty(8, np.float32)
        for x in range(W):
            v = disp[y, x]
            out[y, x] = v
            if not np.isnan(v):
                continue
            n = 0
            for j in range(8):
                dy = (-1, -1, 0, 1, 1, 1, 0, -1)[j]
                dx = (0, 1, 1, 1, 0, -1, -1, -1)[j]
                yy = y + dy
                xx = x + dx
                s = 1
                while 0 <= yy < H and 0 <= xx < W and s <= reach:
                    u = disp[yy, xx]
                    if not np.isnan(u):
                        i = n  # insertion into the sorted buf[:n]
                        while i > 0 and buf[i - 1] > u:
                            buf[i] = buf[i - 1]
                            i -= 1
                        buf[i] = u
                        n += 1
                        break
                    yy += dy
                    xx += dx
                    s += 1
            if n == 0:
                continue
            if n == 1:
                out[y, x] = buf[0]
            elif occluded[y, x]:
                out[y, x] = buf[1]
            else:
                out[y, x] = (
                    buf[n // 2] if n % 2 else np.float32(0.5) * (buf[n // 2 - 1] + buf[n // 2])
                )
            filled[y] += 1
    return filled.sum()


@njit(cache=True, parallel=True, boundscheck=False)
def occlusion_mask(disp_l, disp_r, max_diff, occluded):  # pragma: no cover
    """occluded uint8 (H, W): 1 where the left disparity's match in the right view has a
    right disparity more than ``max_diff`` px larger (a nearer surface took it: the pixel is
    occluded, not mismatched); run on the map before the left-right check."""
    H, W = disp_l.shape
    for y in prange(H):
        for x in range(W):
            occluded[y, x] = 0
            d = disp_l[y, x]
            if np.isnan(d):
                continue
            xr = x - int(np.floor(d + np.float32(0.5)))
            if 0 <= xr < W:
                dr = disp_r[y, xr]
                if not np.isnan(dr) and dr > d + max_diff:
                    occluded[y, x] = 1
