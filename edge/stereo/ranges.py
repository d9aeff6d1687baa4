"""Per-pixel disparity ranges of the ragged (tSGM) matcher: the budget, fitting, offsets.

    budget = RangeBudget(max_width=33, mean_width=12)   # the fine level's sizes
    fit_ranges(lo, hi, budget.max_width, budget.row_capacity(W))   # in place, before compute

A pixel p searches the disparities lo(p) .. hi(p) (inclusive, absolute; empty when
lo > hi), width w(p) = hi - lo + 1. A row's costs and sums are stored flat, pixel after
pixel, at offsets off[y, x] = sum of the widths left of x (``ragged_offsets``), so a row
holds at most ``row_capacity = W * mean_width`` entries and one pixel at most ``max_width``:
the matcher's workspace is sized by these, not by W x D (Rothermel et al. 2012).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit


@dataclass(frozen=True, slots=True)
class RangeBudget:
    """max_width: the widest range one pixel may have (disparities); mean_width: the mean
    width a row may have (its capacity is ``W * mean_width`` entries). 1 <= mean <= max."""

    max_width: int
    mean_width: int

    def __post_init__(self) -> None:
        if not 1 <= self.mean_width <= self.max_width:
            raise ValueError(
                f"need 1 <= mean_width <= max_width, got mean_width={self.mean_width}, "
                f"max_width={self.max_width}"
            )

    def row_capacity(self, width: int) -> int:
        """Entries of one row of costs or sums for an image ``width`` pixels wide."""
        return int(width) * self.mean_width


@njit(cache=True, boundscheck=False)
def _fit_ranges(lo, hi, max_width, cap):  # pragma: no cover - compiled
    H, W = lo.shape
    narrowed = 0
    for y in range(H):
        total = 0
        widest = 0
        for x in range(W):
            w = max(hi[y, x] - lo[y, x] + 1, 0)
            total += min(w, max_width)
            widest = max(widest, w)
        limit = min(widest, max_width)
        if total > cap:
            # the largest width c whose capped row fits: sum_x min(w(x), c) <= cap
            a = 0
            b = limit
            while a < b:
                c = (a + b + 1) // 2
                s = 0
                for x in range(W):
                    s += min(max(hi[y, x] - lo[y, x] + 1, 0), c)
                if s <= cap:
                    a = c
                else:
                    b = c - 1
            limit = a
        for x in range(W):
            w = hi[y, x] - lo[y, x] + 1
            if w > limit:
                cut = w - limit  # symmetric about the centre; the odd one off the top
                lo[y, x] += cut // 2
                hi[y, x] -= cut - cut // 2
                narrowed += 1
    return narrowed


def fit_ranges(lo: np.ndarray, hi: np.ndarray, max_width: int, row_capacity: int) -> int:
    """Narrow ranges in place so that every pixel is at most ``max_width`` wide and every
    row's widths sum to at most ``row_capacity``; returns the number of pixels narrowed.

    lo, hi: int32 (H, W) C-contiguous, inclusive absolute ranges (lo > hi is empty). A range
    is narrowed symmetrically about its centre (an odd cut takes one more off the top); an
    over-full row narrows its widest ranges to one common width, the largest that fits
    (water-filling), so the narrow ranges, the sure ones, are kept whole.
    """
    for name, a in (("lo", lo), ("hi", hi)):
        if not isinstance(a, np.ndarray) or a.dtype != np.int32 or a.ndim != 2:
            raise ValueError(f"{name} must be an int32 (H, W) ndarray")
        if not a.flags.c_contiguous or not a.flags.writeable:
            raise ValueError(f"{name} must be C-contiguous and writeable (fitted in place)")
    if lo.shape != hi.shape:
        raise ValueError(f"lo {lo.shape} and hi {hi.shape} differ in shape")
    if max_width < 1 or row_capacity < 0:
        raise ValueError(f"need max_width >= 1 and row_capacity >= 0, got {max_width}, "
                         f"{row_capacity}")  # fmt: skip
    return int(_fit_ranges(lo, hi, int(max_width), int(row_capacity)))


@njit(cache=True, boundscheck=False)
def ragged_offsets(
    lo_in, hi_in, min_disp, max_disp, max_width, cap, lo, hi, off
):  # pragma: no cover
    """Clip the ranges to [min_disp, max_disp - 1] into lo, hi int32 (H, W) and write the
    row offsets off int32 (H, W + 1) (off[y, W] the row's total).

    Returns int64 (4,): (0, 0, 0, 0) when every range fits, else the first fault found:
    (1, y, x, width) a pixel wider than ``max_width``, (2, y, total, 0) a row over ``cap``.
    """
    H, W = lo.shape
    fault = np.zeros(4, np.int64)
    for y in range(H):
        t = 0
        for x in range(W):
            a = max(np.int64(lo_in[y, x]), min_disp)
            b = min(np.int64(hi_in[y, x]), max_disp - 1)
            w = max(b - a + 1, 0)
            if w == 0:  # one empty range for every empty input
                a = max_disp
                b = max_disp - 1
            lo[y, x] = a
            hi[y, x] = b
            off[y, x] = t
            if w > max_width and fault[0] == 0:
                fault[0] = 1
                fault[1] = y
                fault[2] = x
                fault[3] = w
            t += w
        off[y, W] = min(t, 2147483647)
        if t > cap and fault[0] == 0:
            fault[0] = 2
            fault[1] = y
            fault[2] = t
    return fault
