"""Matching cost from learned features: 1 - cosine similarity, as integers for SGM.

Features are unit-length float32 vectors per pixel, channels first (F, H, W) per view, as
the multi-scale CNN writes them. The cost of disparity d at (x, y) is
``1 - <f_L(x, y), f_R(x - d, y)>`` in [0, 2], stored as ``round(scale * cost)`` clipped to
0..255 (uint8), the integer type of the census cost, so the SGM kernels are shared. A right
column left of 0 is taken as column 0 (as the census cost does). With a per-pixel range
only the disparities inside it are computed (the matcher sets the others to its
out-of-range cost), so a segmented frame costs in proportion to its target.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, boundscheck=False, fastmath=True)
def feature_cost_row(
    fl, fr, y, min_disp, scale, use_range, lo_row, hi_row, out, flt, frt, lut, fused
):  # pragma: no cover - compiled
    """Row y: fl, fr float32 (F, H, W); out uint8 (W, D); lo_row/hi_row int32 (W,)
    absolute inclusive ranges (read when use_range). fused: ``out`` holds census costs
    (0..64) on entry and each becomes ``lut[census, round(scale (1 - cos))]`` (lut uint8
    (65, 256), ``edge.stereo.fused``); else lut is unused.

    Scratch: flt float32 (W, F), frt float32 (F, W + D + |min_disp|). The right row is
    transposed and padded with column 0 on the left (and W - 1 on the right, for negative
    disparities), so for each pixel and channel the loop over disparities reads one
    contiguous (reversed) run and vectorises; the plain per-cell dot product measured 4x
    slower. The accumulator row is allocated here (D floats, once per row): a row of a
    shared (workers, D) buffer made two workers slower than one.
    """
    F = fl.shape[0]
    W = fl.shape[2]
    D = out.shape[1]
    P = D + max(min_disp, 0)  # left padding: column x - min_disp - k >= -P
    R = max(-min_disp, 0)  # right padding: column x - min_disp <= W - 1 + R
    for c in range(F):
        v0 = fr[c, y, 0]
        for i in range(P):
            frt[c, i] = v0
        for x in range(W):
            frt[c, P + x] = fr[c, y, x]
            flt[x, c] = fl[c, y, x]
        v1 = fr[c, y, W - 1]
        for i in range(R):
            frt[c, P + W + i] = v1
    acc = np.empty(D, np.float32)
    if not use_range:
        # the full range in its own loop: with range-dependent bounds in the same loop,
        # LLVM vectorised none of it (measured 5x slower)
        for x in range(W):
            _dot_row(flt, frt, x, P + x - min_disp, 0, D, scale, acc, out, lut, fused)
        return
    for x in range(W):
        k0 = max(lo_row[x] - min_disp, 0)
        k1 = min(hi_row[x] - min_disp + 1, D)
        if k1 > k0:
            _dot_row(flt, frt, x, P + x - min_disp, k0, k1, scale, acc, out, lut, fused)


@njit(cache=True, boundscheck=False, fastmath=True, inline="always")
def _dot_row(flt, frt, x, base, k0, k1, scale, acc, out, lut, fused):  # pragma: no cover
    """out[x, k] for k0 <= k < k1: cosine cost of left pixel x against right column base - k
    (fused: looked up with the census cost already in out[x, k])."""
    F = flt.shape[1]
    for k in range(k0, k1):
        acc[k] = np.float32(0.0)
    for c in range(F):
        a = flt[x, c]
        for k in range(k0, k1):
            acc[k] += a * frt[c, np.uint64(base - k)]
    if fused:
        for k in range(k0, k1):
            v = (np.float32(1.0) - acc[k]) * scale + np.float32(0.5)
            q = np.uint8(min(max(v, np.float32(0.0)), np.float32(255.0)))
            out[x, k] = lut[out[x, k], q]
        return
    for k in range(k0, k1):
        v = (np.float32(1.0) - acc[k]) * scale + np.float32(0.5)
        out[x, k] = np.uint8(min(max(v, np.float32(0.0)), np.float32(255.0)))


def feature_cost_volume(
    fl: np.ndarray, fr: np.ndarray, max_disp: int, min_disp: int = 0, scale: float = 32.0
) -> np.ndarray:
    """float32 (F, H, W) x 2 -> uint8 (H, W, D) cost volume over the full range (a
    reference and a test helper; the matcher computes one row at a time)."""
    if fl.shape != fr.shape or fl.ndim != 3 or fl.dtype != np.float32 or fr.dtype != np.float32:
        raise ValueError("features must be two float32 (F, H, W) arrays of equal shape")
    D = max_disp - min_disp
    if D < 1:
        raise ValueError(f"max_disp ({max_disp}) must exceed min_disp ({min_disp})")
    F, H, W = fl.shape
    fl, fr = np.ascontiguousarray(fl), np.ascontiguousarray(fr)
    out = np.empty((H, W, D), np.uint8)
    flt = np.empty((W, F), np.float32)
    frt = np.empty((F, W + D + abs(min_disp)), np.float32)
    nr = np.zeros(W, np.int32)
    lut = np.zeros((1, 1), np.uint8)
    for y in range(H):
        feature_cost_row(
            fl, fr, y, min_disp, np.float32(scale), False, nr, nr, out[y], flt, frt, lut, False
        )
    return out
