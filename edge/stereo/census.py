"""Census transform and Hamming matching cost.

The census signature of a pixel is one bit per neighbour in a ``win_w x win_h`` window
(default 9x7, as libSGM): bit = 1 when the neighbour is darker than the centre. 9x7 = 63
bits fit one uint64. The matching cost of a left pixel at disparity d is the Hamming
distance between its signature and that of the right pixel (x - d, y): 0..63, uint8.
Outside the image the window is clamped to the border (replicate), and a right pixel left of
column 0 is taken as column 0, the same as padding the right image by replication.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

CENSUS_MAX_BITS = 64


@njit(cache=True, inline="always")
def popcount64(v: np.uint64) -> np.uint64:  # pragma: no cover - compiled
    """Bit count of a uint64 (SWAR; LLVM turns it into ``popcnt``)."""
    v = v - ((v >> np.uint64(1)) & np.uint64(0x5555555555555555))
    v = (v & np.uint64(0x3333333333333333)) + ((v >> np.uint64(2)) & np.uint64(0x3333333333333333))
    v = (v + (v >> np.uint64(4))) & np.uint64(0x0F0F0F0F0F0F0F0F)
    return (v * np.uint64(0x0101010101010101)) >> np.uint64(56)


@njit(cache=True, parallel=True, boundscheck=False)
def _census_kernel(img, win_w, win_h, out, scratch):  # pragma: no cover - compiled
    # one window offset at a time over a whole row, so the inner loop runs along x and
    # vectorises (the per-pixel window loop did not). Bits are gathered 8 at a time in a
    # uint8 row (32 lanes per AVX2 op) and shifted into the uint64 signature once per 8
    # offsets: the same bits in the same order as one at a time, with 8x fewer widenings
    # (measured 3x faster). The border is replicated. Rows go in blocks, one scratch row
    # each (scratch uint8 (n_blocks, W), given by the caller: nothing is allocated here).
    H, W = img.shape
    rw = win_w // 2
    rh = win_h // 2
    n_bits = win_w * win_h
    n_blocks = min(H, scratch.shape[0])
    for blk in prange(n_blocks):
        acc = scratch[blk]
        for y in range(blk * H // n_blocks, (blk + 1) * H // n_blocks):
            o = out[y]
            c = img[y]
            for x in range(W):
                o[x] = 0
                acc[x] = 0
            i = 0
            for dy in range(-rh, rh + 1):
                n = img[min(max(y + dy, 0), H - 1)]
                for dx in range(-rw, rw + 1):
                    x0 = min(max(-dx, 0), W)  # first x whose neighbour x + dx is inside
                    x1 = max(min(W - dx, W), x0)  # one past the last such x
                    for x in range(0, x0):
                        acc[x] = (acc[x] << np.uint8(1)) | np.uint8(n[0] < c[x])
                    for x in range(x0, x1):
                        ux = np.uint64(x)
                        acc[ux] = (acc[ux] << np.uint8(1)) | np.uint8(n[np.uint64(x + dx)] < c[ux])
                    for x in range(x1, W):
                        acc[x] = (acc[x] << np.uint8(1)) | np.uint8(n[W - 1] < c[x])
                    i += 1
                    if i % 8 == 0 or i == n_bits:
                        sh = np.uint64(8 if i % 8 == 0 else i % 8)
                        for x in range(W):
                            o[x] = (o[x] << sh) | np.uint64(acc[x])
                            acc[x] = 0


CENSUS_BLOCKS = 64  # row blocks of the parallel census (rows of its scratch)


def census_transform(
    img: np.ndarray,
    win: tuple[int, int] = (9, 7),
    out: np.ndarray | None = None,
    scratch: np.ndarray | None = None,
) -> np.ndarray:
    """uint8 (H, W) grey image -> uint64 (H, W) census signatures over a ``(w, h)`` window.

    ``out`` (uint64 (H, W)) is filled and returned when given, so a caller can reuse it;
    ``scratch`` uint8 (CENSUS_BLOCKS, W) likewise (allocated when not given).
    """
    if img.ndim != 2 or img.dtype != np.uint8:
        raise ValueError(f"census_transform expects uint8 (H, W), got {img.dtype} {img.shape}")
    w, h = win
    if w < 1 or h < 1 or w % 2 == 0 or h % 2 == 0 or w * h > CENSUS_MAX_BITS:
        raise ValueError(f"census window must be odd-sized with w*h <= 64, got {w}x{h}")
    if out is None:
        out = np.empty(img.shape, np.uint64)
    elif out.shape != img.shape or out.dtype != np.uint64:
        raise ValueError(f"out must be uint64 {img.shape}, got {out.dtype} {out.shape}")
    W = img.shape[1]
    if scratch is None:
        scratch = np.empty((CENSUS_BLOCKS, W), np.uint8)
    elif scratch.ndim != 2 or scratch.shape[1] != W or scratch.dtype != np.uint8:
        raise ValueError(f"scratch must be uint8 (n, {W}), got {scratch.dtype} {scratch.shape}")
    _census_kernel(np.ascontiguousarray(img), w, h, out, scratch)
    return out


@njit(cache=True, boundscheck=False)
def cost_row(cl, cr, min_disp, out):  # pragma: no cover - compiled
    """One row of Hamming costs: ``out[x, d] = popcount(cl[x] ^ cr[max(x - min_disp - d, 0)])``.

    cl, cr: uint64 (W,) census rows; out: uint8 (W, D).
    """
    W = cl.shape[0]
    D = out.shape[1]
    for x in range(W):
        c = cl[x]
        base = x - min_disp
        # columns base, base-1, ... inside the image, then column 0 (or W-1) repeated;
        # unsigned indices skip Numba's wraparound test so the loop vectorises
        k0 = min(D, max(0, base - (W - 1)))  # disparities whose right column is > W-1
        k1 = min(D, max(k0, base + 1))  # ... and those whose right column is >= 0
        if k0 > 0:
            cW = np.uint8(popcount64(c ^ cr[W - 1]))
            for k in range(k0):
                out[x, k] = cW
        for k in range(k0, k1):
            out[x, np.uint64(k)] = np.uint8(popcount64(c ^ cr[np.uint64(base - k)]))
        if k1 < D:
            c0 = np.uint8(popcount64(c ^ cr[0]))
            for k in range(k1, D):
                out[x, k] = c0


def hamming_cost_volume(
    cl: np.ndarray, cr: np.ndarray, max_disp: int, min_disp: int = 0
) -> np.ndarray:
    """Census signatures uint64 (H, W) x 2 -> uint8 (H, W, D) cost volume, D = max_disp - min_disp.

    A reference for tests and for callers that want the whole volume; the matcher itself
    computes costs one row at a time and never holds this volume.
    """
    if cl.shape != cr.shape or cl.dtype != np.uint64 or cr.dtype != np.uint64 or cl.ndim != 2:
        raise ValueError("hamming_cost_volume expects two uint64 (H, W) arrays of equal shape")
    D = max_disp - min_disp
    if D < 1:
        raise ValueError(f"max_disp ({max_disp}) must exceed min_disp ({min_disp})")
    out = np.empty((*cl.shape, D), np.uint8)
    for y in range(cl.shape[0]):
        cost_row(cl[y], cr[y], min_disp, out[y])
    return out
