"""Post-processing kernels: small-speckle removal, colour to grey."""

from __future__ import annotations

import numpy as np
from numba import njit, prange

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
def fill_invalid(disp):  # pragma: no cover
    """In place: each run of invalid pixels in a row takes the smaller of the valid
    disparities at its two ends (the background: invalid pixels are mostly occlusions,
    which belong to the farther surface), or the one end a border run has. Rows with no
    valid pixel stay invalid. Returns the number of pixels filled."""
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
            if np.isfinite(v):
                for i in range(x, x1):
                    disp[y, i] = v
                filled[y] += x1 - x
            x = x1
    return filled.sum()
