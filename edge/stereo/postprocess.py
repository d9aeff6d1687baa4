"""Post-processing kernels: small-speckle removal, median filter, fills, colour to grey."""

from __future__ import annotations

import cv2
import numpy as np
from numba import njit, prange

from edge.core.memory import commit

INVALID = np.float32(np.nan)


@njit(cache=True, boundscheck=False)
def remove_speckles(disp, max_size, max_diff, labels, queue):  # pragma: no cover
    """Invalidate 4-connected regions of at most ``max_size`` pixels (neighbours within
    ``max_diff`` px join a region), as cv2.filterSpeckles. labels int32 (H, W) and queue
    int32 (H*W,) are scratch; returns the number of pixels removed."""
    H, W = disp.shape
    for y in range(H):
        for x in range(W):
            labels[y, x] = 0
    removed = 0
    for y0 in range(H):
        for x0 in range(W):
            if labels[y0, x0] != 0 or np.isnan(disp[y0, x0]):
                continue
            head = 0
            tail = 0
            queue[tail] = y0 * W + x0
            tail += 1
            labels[y0, x0] = 1
            while head < tail:
                p = queue[head]
                head += 1
                y = p // W
                x = p - y * W
                d = disp[y, x]
                for j in range(4):
                    yy = y + (1 if j == 0 else (-1 if j == 1 else 0))
                    xx = x + (1 if j == 2 else (-1 if j == 3 else 0))
                    if yy < 0 or yy >= H or xx < 0 or xx >= W or labels[yy, xx] != 0:
                        continue
                    dn = disp[yy, xx]
                    if np.isnan(dn) or abs(dn - d) > max_diff:
                        continue
                    labels[yy, xx] = 1
                    queue[tail] = yy * W + xx
                    tail += 1
            if tail <= max_size:
                for i in range(tail):
                    p = queue[i]
                    y = p // W
                    disp[y, p - y * W] = INVALID
                removed += tail
    return removed


@njit(cache=True, parallel=True, boundscheck=False)
def to_grey_into(rgb, out):  # pragma: no cover
    """uint8 (H, W, 3) RGB -> uint8 (H, W) luma (ITU-R 601, integer weights)."""
    H, W, _ = rgb.shape
    for y in prange(H):
        for x in range(W):
            v = (
                77 * np.int32(rgb[y, x, 0])
                + 150 * np.int32(rgb[y, x, 1])
                + 29 * np.int32(rgb[y, x, 2])
            )
            out[y, x] = np.uint8((v + 128) >> 8)


@njit(cache=True, parallel=True, boundscheck=False)
def fill_invalid(disp, max_run=0):  # pragma: no cover
    """In place: each run of invalid pixels in a row takes the smaller of the valid
    disparities at its two ends (the background: invalid pixels are mostly occlusions,
    which belong to the farther surface), or the one end a border run has. Rows with no
    valid pixel stay invalid, and so do runs longer than ``max_run`` px (> 0; 0 fills every
    run): a wide hole is a region no check trusted, not a gap between two known surfaces.
    Returns the number of pixels filled."""
    H, W = disp.shape
    filled = np.zeros(H, np.int64)
    for y in prange(H):
        x = 0
        while x < W:
            if not np.isnan(disp[y, x]):
                x += 1
                continue
            x1 = x
            while x1 < W and np.isnan(disp[y, x1]):
                x1 += 1
            left = disp[y, x - 1] if x > 0 else np.float32(np.inf)
            right = disp[y, x1] if x1 < W else np.float32(np.inf)
            v = min(left, right)
            if np.isfinite(v) and (max_run <= 0 or x1 - x <= max_run):
                for i in range(x, x1):
                    disp[y, i] = v
                filled[y] += x1 - x
            x = x1
    return filled.sum()


@njit(cache=True, parallel=True, boundscheck=False)
def _zero_invalid(disp, zeroed, valid):  # pragma: no cover
    H, W = disp.shape
    for y in prange(H):
        for x in range(W):
            v = disp[y, x]
            ok = not np.isnan(v)
            valid[y, x] = 1 if ok else 0
            zeroed[y, x] = v if ok else np.float32(0.0)


@njit(cache=True, parallel=True, boundscheck=False)
def _merge_medians(disp, med_k, full_k, k, out):  # pragma: no cover
    """out: med_k where the k x k window is all valid; else, at a valid pixel, the median of
    the valid pixels of its window when they are more than half of it (a per-pixel sort: the
    slow path, taken only next to holes and borders); else the pixel's own value."""
    H, W = disp.shape
    r = k // 2
    need = (k * k) // 2 + 1
    for y in prange(H):
        buf = np.empty(k * k, np.float32)
        for x in range(W):
            v = disp[y, x]
            if full_k[y, x]:
                out[y, x] = med_k[y, x]
                continue
            out[y, x] = v
            if np.isnan(v):
                continue
            n = 0
            for yy in range(max(y - r, 0), min(y + r + 1, H)):
                for xx in range(max(x - r, 0), min(x + r + 1, W)):
                    u = disp[yy, xx]
                    if not np.isnan(u):
                        i = n  # insertion into the sorted buf[:n]
                        while i > 0 and buf[i - 1] > u:
                            buf[i] = buf[i - 1]
                            i -= 1
                        buf[i] = u
                        n += 1
            if n >= need:
                out[y, x] = (
                    buf[n // 2] if n % 2 else np.float32(0.5) * (buf[n // 2 - 1] + buf[n // 2])
                )


class MedianFilter:
    """k x k median of a disparity map (k = 3 or 5) that never mixes invalid pixels in.

    The post-filter of Hirschmueller's SGM (TPAMI 2008): it removes most of the matching
    noise of a smooth surface (about 0.2 px after subpixel interpolation) and isolated
    outliers. Each valid pixel takes the median of the valid pixels of its window when they
    are more than half of it, else keeps its value; invalid pixels stay invalid and no hole
    is filled. Where the whole window is valid (most pixels) OpenCV's sorting-network median
    does it; only pixels next to holes or the border are sorted one by one in Numba (that
    for every pixel measured 156 ms at 640x480 for 5x5; this ~10 ms on a map with few holes).
    Every buffer is allocated here, once.
    """

    BYTES_PER_PIXEL = 14  # float32 x 3 + uint8 x 2: what __init__ allocates

    def __init__(self, shape: tuple[int, int], k: int) -> None:
        if k not in (3, 5):
            raise ValueError(f"median window must be 3 or 5, got {k}")
        H, W = shape
        self.k = k
        self._zeroed = np.empty((H, W), np.float32)
        self._valid = np.empty((H, W), np.uint8)
        self._full = np.empty((H, W), np.uint8)
        self._med = np.empty((H, W), np.float32)
        self.out = np.empty((H, W), np.float32)
        self._kernel = np.ones((k, k), np.uint8)
        # resident now: a window filters in packed views at the front (edge.core.memory)
        commit(self._zeroed, self._valid, self._full, self._med, self.out)

    @property
    def nbytes(self) -> int:
        return sum(a.nbytes for a in (self._zeroed, self._valid, self._full, self._med, self.out))

    def __call__(self, disp: np.ndarray) -> np.ndarray:
        """float32 (H, W), NaN invalid -> the filtered map (``self.out``, reused). A smaller
        (h, w) map (a target window) is filtered in packed views of the same buffers and
        the result is an (h, w) view of ``self.out``."""
        bufs: tuple[np.ndarray, ...] = (self._zeroed, self._valid, self._full, self._med, self.out)
        shape = disp.shape
        if shape != self.out.shape:
            if len(shape) != 2 or shape[0] * shape[1] > self.out.size:
                raise ValueError(f"median: map {shape} larger than the filter's {self.out.shape}")
            bufs = tuple(a.reshape(-1)[: shape[0] * shape[1]].reshape(shape) for a in bufs)
        zeroed, valid, full, med, out = bufs
        _zero_invalid(disp, zeroed, valid)
        cv2.erode(valid, self._kernel, dst=full, borderType=cv2.BORDER_CONSTANT, borderValue=0)
        cv2.medianBlur(zeroed, self.k, dst=med)
        _merge_medians(disp, med, full, self.k, out)
        return out


@njit(cache=True, boundscheck=False)
def masked_median_in(disp, mask, d_lo, d_hi, hist):  # pragma: no cover
    """(median, count) of the finite disparities where ``mask`` is nonzero and
    ``d_lo <= d < d_hi + 1`` (whole px, inclusive: a cluster of 1 px bins), from a histogram
    of 1/16 px bins from ``d_lo`` (``hist`` int64 scratch of at least 16 (d_hi - d_lo + 1)
    bins); the lower median as its bin's centre; NaN, 0 when no pixel counts."""
    nb = 16 * (d_hi - d_lo + 1)
    hist[:nb] = 0
    H, W = disp.shape
    n = 0
    for y in range(H):
        for x in range(W):
            v = disp[y, x]
            if mask[y, x] == 0 or np.isnan(v) or v < d_lo or v >= d_hi + 1:
                continue
            hist[min(int((v - d_lo) * 16.0), nb - 1)] += 1
            n += 1
    if n == 0:
        return np.nan, 0
    half = (n + 1) // 2
    acc = 0
    for b in range(nb):
        acc += hist[b]
        if acc >= half:
            return d_lo + (b + 0.5) / 16.0, n
    return d_lo + (nb - 0.5) / 16.0, n


@njit(cache=True, boundscheck=False)
def masked_median(disp, mask, use_mask, d0, hist):  # pragma: no cover
    """(median, count) of the valid disparities (where ``mask`` is nonzero when
    ``use_mask``), from a histogram of ``hist.size`` bins of 1/16 px starting at ``d0``
    (values outside are clamped into the end bins): no copy of the selection, no sort.
    The lower median, as the centre of its bin (1/32 px at most from the exact value); NaN when
    no pixel counts."""
    hist[:] = 0
    H, W = disp.shape
    nb = hist.size
    n = 0
    for y in range(H):
        for x in range(W):
            v = disp[y, x]
            if np.isnan(v) or (use_mask and mask[y, x] == 0):
                continue
            b = int((v - d0) * 16.0)
            hist[min(max(b, 0), nb - 1)] += 1
            n += 1
    if n == 0:
        return np.nan, 0
    half = (n + 1) // 2
    acc = 0
    for b in range(nb):
        acc += hist[b]
        if acc >= half:
            return d0 + (b + 0.5) / 16.0, n
    return d0 + (nb - 0.5) / 16.0, n
