"""Coarse-to-fine stereo's pure parts: the pair at 1/s of its size, and the full-size
level's per-pixel disparity ranges from the coarse disparity (issue 26).

    downsample(grey, s, out)                                   # uint8 (H//s, W//s), in place
    fine_ranges(coarse, s, band, 2, 4, lo, hi, target)         # lo, hi int32 (H, W), in place

Down-sampling is ``cv2.INTER_AREA`` (the mean of each s x s block), not ``cv2.pyrDown``:
the coarse pixel (cy, cx) is exactly the block of full-size pixels (y, x) with
y // s == cy and x // s == cx, which is how :func:`fine_ranges` reads it back (pyrDown's
5-tap Gaussian centres the coarse pixel on the block's first pixel and blurs across blocks,
so a depth edge moves by up to a full-size pixel and spreads over two coarse ones); one
pass for s = 4 (pyrDown: two); and a box mean of s^2 pixels halves the sensor noise at
s = 2 before the census compares neighbours. Rows and columns past the last whole block
(H % s, W % s) take the last coarse row / column.

The ranges (inclusive, absolute full-size disparities; empty is lo > hi): for the coarse
pixel of each full-size pixel, its 3x3 coarse neighbourhood decides

- every neighbour valid and within ``AGREE_PX`` coarse px of each other (a smooth surface,
  the match LR-consistent and unique, as the coarse level's checks leave only those):
  ``round(s d) -+ fine_radius``;
- some valid, but they disagree (a depth edge) or some are invalid (next to an occlusion,
  a bubble, a low-texture hole): ``floor(s min) - edge_radius .. ceil(s max) +
  edge_radius`` over the valid ones;
- none valid: the whole ``band``;

clipped to ``band``; empty where ``target`` (uint8 (H, W), or an empty (0, 0) array: no
target) is 0. A range that the band clips away entirely (the coarse surface lies outside
the target's band) is empty too.
"""

from __future__ import annotations

import cv2
import numpy as np
from numba import njit

# coarse neighbours "agree" when their disparities span at most this (coarse px): a
# plane's slope within the 3x3 neighbourhood stays under it on the rig's targets
AGREE_PX = 1.0
# the neighbourhood: coarse pixels within this many of the pixel's own (1: 3x3)
REACH = 1
_NO_TARGET = np.zeros((0, 0), np.uint8)


# stereo.levels = 0 (by the frame, ``auto_levels``): the fewest levels, 2 or 3, whose coarse
# level has at most this many pixel-disparities, twice the rig's (640 x 480 x 128 at 1/2 is
# 320 x 240 x 64). The rig and every shared scene (<= 941 x 497, <= 160 disparities) take two;
# 1280 x 960 x 256 takes three: at two its coarse level alone (640 x 480 x 128) is the whole
# rig's frame, 727 MB for the process, at three 497 MB (BENCHMARKS.md, issue 26)
AUTO_COARSE_CELLS = 2 * 320 * 240 * 64


def auto_levels(shape: tuple[int, int], n_disp: int, fine_fused: bool = False) -> int:
    """The levels ``stereo.levels = 0`` takes for a (H, W) frame searching ``n_disp``
    disparities: 2, or 3 where the coarse level at 1/2 would hold more than
    ``AUTO_COARSE_CELLS`` pixel-disparities (and a frame large enough for 1/4). A fused fine
    cost reads the features at stride 2: always 2."""
    H, W = int(shape[0]), int(shape[1])
    if fine_fused or H < 4 or W < 8:
        return 2
    return 2 if (H // 2) * (W // 2) * -(-int(n_disp) // 2) <= AUTO_COARSE_CELLS else 3


def coarse_shape(shape: tuple[int, int], s: int) -> tuple[int, int]:
    """(H // s, W // s): the whole s x s blocks of a (H, W) frame."""
    H, W = int(shape[0]), int(shape[1])
    if s not in (1, 2, 4) or H < s or W < 2 * s:
        raise ValueError(f"scale must be 1, 2 or 4 within a {shape} frame, got {s}")
    return H // s, W // s


def coarse_range(min_disp: int, max_disp: int, s: int) -> tuple[int, int]:
    """The coarse level's (min_disp, max_disp) of a full-size range: min_disp // s ..
    ceil(max_disp / s) (its disparities x s cover the full-size ones)."""
    return int(min_disp) // s, -(-int(max_disp) // s)


def downsample(img: np.ndarray, s: int, out: np.ndarray) -> np.ndarray:
    """uint8 (H, W) -> ``out`` uint8 (H // s, W // s), the mean of each s x s block
    (cv2.INTER_AREA; module docstring); returns ``out``."""
    if img.dtype != np.uint8 or img.ndim != 2:
        raise ValueError(f"image must be uint8 (H, W), got {img.dtype} {img.shape}")
    h, w = coarse_shape(img.shape, s)
    if out.shape != (h, w) or out.dtype != np.uint8 or not out.flags.c_contiguous:
        raise ValueError(f"out must be C-contiguous uint8 {(h, w)}, got {out.dtype} {out.shape}")
    cv2.resize(img[: h * s, : w * s], (w, h), dst=out, interpolation=cv2.INTER_AREA)
    return out


@njit(cache=True, boundscheck=False)
def _fine_ranges(
    coarse, s, b_lo, b_hi, r_fine, r_edge, agree, reach, lo, hi, target
):  # pragma: no cover
    H, W = lo.shape
    h, w = coarse.shape
    masked = target.shape[0] > 0
    for cy in range(h):
        for cx in range(w):
            n = 0
            dmin = np.inf
            dmax = -np.inf
            for yy in range(max(cy - reach, 0), min(cy + reach + 1, h)):
                for xx in range(max(cx - reach, 0), min(cx + reach + 1, w)):
                    d = coarse[yy, xx]
                    if not np.isnan(d):
                        n += 1
                        dmin = min(dmin, d)
                        dmax = max(dmax, d)
            total = (min(cy + reach + 1, h) - max(cy - reach, 0)) * (
                min(cx + reach + 1, w) - max(cx - reach, 0)
            )
            c = coarse[cy, cx]
            if n == 0:
                r_lo, r_hi = b_lo, b_hi
            elif n == total and dmax - dmin <= agree:
                m = int(np.rint(s * c))
                r_lo, r_hi = m - r_fine, m + r_fine
            else:
                r_lo = int(np.floor(s * dmin)) - r_edge
                r_hi = int(np.ceil(s * dmax)) + r_edge
            r_lo = max(r_lo, b_lo)
            r_hi = min(r_hi, b_hi)
            # the block this coarse pixel stands for; the last row / column also takes
            # the full-size rows / columns past the last whole block
            y1 = (cy + 1) * s if cy < h - 1 else H
            x1 = (cx + 1) * s if cx < w - 1 else W
            for y in range(cy * s, y1):
                for x in range(cx * s, x1):
                    if masked and target[y, x] == 0:
                        lo[y, x] = b_hi + 1
                        hi[y, x] = b_hi
                    else:
                        lo[y, x] = r_lo
                        hi[y, x] = r_hi


def fine_ranges(
    coarse: np.ndarray,
    s: int,
    band: tuple[int, int],
    fine_radius: int,
    edge_radius: int,
    lo: np.ndarray,
    hi: np.ndarray,
    target: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Coarse disparity float32 (H // s, W // s) (coarse px, NaN invalid) -> the full-size
    ranges in ``lo``, ``hi`` int32 (H, W) (module docstring). ``band``: the full-size
    disparities allowed (absolute, inclusive); radii in full-size px; ``target`` uint8
    (H, W), 0 = outside the target (an empty range), or None."""
    if coarse.dtype != np.float32 or coarse.ndim != 2:
        raise ValueError(f"coarse must be float32 (h, w), got {coarse.dtype} {coarse.shape}")
    for name, a in (("lo", lo), ("hi", hi)):
        if a.dtype != np.int32 or a.ndim != 2 or not a.flags.c_contiguous:
            raise ValueError(f"{name} must be C-contiguous int32 (H, W), got {a.dtype} {a.shape}")
    if lo.shape != hi.shape or coarse_shape(lo.shape, s) != coarse.shape:
        raise ValueError(f"lo {lo.shape}, hi {hi.shape} and coarse {coarse.shape} at 1/{s}")
    if not 0 <= fine_radius <= edge_radius:
        raise ValueError(f"need 0 <= fine_radius <= edge_radius, got {fine_radius}, {edge_radius}")
    b_lo, b_hi = int(band[0]), int(band[1])
    if b_hi < b_lo:
        raise ValueError(f"band must be (lo, hi) with lo <= hi, got {band}")
    if target is None:
        tgt = _NO_TARGET
    elif target.shape != lo.shape or target.dtype != np.uint8:
        raise ValueError(f"target must be uint8 {lo.shape}, got {target.dtype} {target.shape}")
    else:
        tgt = np.ascontiguousarray(target)
    _fine_ranges(
        np.ascontiguousarray(coarse), s, b_lo, b_hi, int(fine_radius), int(edge_radius),
        AGREE_PX, REACH, lo, hi, tgt,
    )  # fmt: skip
    return lo, hi


__all__ = [
    "AGREE_PX",
    "AUTO_COARSE_CELLS",
    "auto_levels",
    "coarse_range",
    "coarse_shape",
    "downsample",
    "fine_ranges",
]
