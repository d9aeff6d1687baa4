"""The target window: where (rows, columns) and over which disparities stereo runs.

    win = plan_window(mask, band, shape, halo=10, margin=8, full=(0, 127))  # Window | None
    band = TargetBand(full=(0, 127), margin=8); band.update(disp, mask) -> (lo, hi) | None

``plan_window`` grows the bounding box of a uint8 (H, W) target mask by ``halo`` (the
context the features and the census need to equal the whole frame's) plus ``margin`` (SGM
paths start on pixels outside the target), and to the left by the band's largest disparity
(the right view's pixels the target's left pixels match must be inside the window too).
It returns None, "run the whole frame at the full range", for an unsure mask: empty, under
``min_area`` of the frame, or over ``max_area`` of it. A mask spread over the frame (false
positives far from the target) gives a window as large as the frame, still over the band.
``TargetBand`` is the per-frame feedback: the last
trusted frame's target disparities (quantiles of the valid pixels in the mask) widened by
``margin``, or None (full range) until a frame with enough valid target pixels.

Why the window equals the whole frame inside the target, bit for bit: outside the mask the
matcher's range is empty, so a path that starts at the frame's (or a strip's) edge crosses
those pixels at a constant cost and reaches the window's edge flat, exactly as a path that
starts there (a path that has crossed the target never comes back: the window is a box
around it); the features and census of the pixels that matter lie ``halo`` inside. Along
disparities, a state outside the band has the largest cost (the range's ``cost_out``) and
penalties no smaller than the band's (the guided rule leaves the right image's step out
there, ``edge.stereo.aggregate.agg4g``), so no path gains by leaving the band: the
band's states alone give the same sums. Disparities are absolute, inclusive (``d_lo`` ..
``d_hi``); rows and columns half-open.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

MARGIN_PX = 8  # the SGM margin beyond the halo, and the band's margin on each side


class Window(NamedTuple):
    """Rows y0..y1-1, columns x0..x1-1 of the frame, disparities d_lo..d_hi (inclusive)."""

    y0: int
    y1: int
    x0: int
    x1: int
    d_lo: int
    d_hi: int

    @property
    def rows(self) -> int:
        return self.y1 - self.y0

    @property
    def cols(self) -> int:
        return self.x1 - self.x0

    @property
    def n_disp(self) -> int:
        return self.d_hi - self.d_lo + 1


@njit(cache=True, boundscheck=False)
def _bbox(mask):  # pragma: no cover - compiled
    """(count, y0, y1, x0, x1) of the nonzero pixels of a uint8 (H, W) mask."""
    H, W = mask.shape
    n = 0
    y0, y1, x0, x1 = H, 0, W, 0
    for y in range(H):
        for x in range(W):
            if mask[y, x]:
                n += 1
                y0 = min(y0, y)
                y1 = max(y1, y + 1)
                x0 = min(x0, x)
                x1 = max(x1, x + 1)
    return n, y0, y1, x0, x1


def plan_window(
    mask: np.ndarray,
    band: tuple[int, int],
    *,
    halo: int,
    margin: int,
    min_area: float = 0.002,
    max_area: float = 0.6,
) -> Window | None:
    """The window of a trusted ``mask`` (uint8 (H, W), 1 = target) over ``band`` (absolute
    disparities, inclusive), or None for an unsure mask (module docstring)."""
    if mask.ndim != 2 or mask.dtype != np.uint8:
        raise ValueError(f"mask must be uint8 (H, W), got {mask.dtype} {mask.shape}")
    d_lo, d_hi = int(band[0]), int(band[1])
    if d_hi < d_lo:
        raise ValueError(f"band must be (lo, hi) with lo <= hi, got {band}")
    H, W = mask.shape
    n, y0, y1, x0, x1 = _bbox(np.ascontiguousarray(mask))
    if not min_area * H * W <= n <= max_area * H * W:
        return None
    g = halo + margin
    win = Window(
        max(0, y0 - g), min(H, y1 + g), max(0, x0 - g - max(d_hi, 0)), min(W, x1 + g), d_lo, d_hi
    )
    return win if win.cols >= 2 else None


@njit(cache=True, boundscheck=False)
def _quantiles(disp, mask, d0, hist, q_lo, q_hi, gap, min_share):  # pragma: no cover
    """(lo, hi, n): the q_lo and q_hi quantiles (1 px bins from d0) of the finite
    disparities where ``mask`` is set, within the target's cluster; hist int64 scratch, one
    bin per disparity.

    The cluster: the histogram cut where ``gap`` or more bins in a row are (nearly) empty,
    the nearest part (highest disparities) that holds ``min_share`` of the pixels; no part
    does: all of them. A mask's false positives on the background behind the target (on
    the sim rig 20-60 % of the mask, at the background's disparity) fall in a far cluster
    and so stay out of the band."""
    hist[:] = 0
    nb = hist.shape[0]
    H, W = disp.shape
    n = 0
    for y in range(H):
        for x in range(W):
            d = disp[y, x]
            if mask[y, x] and not np.isnan(d):
                b = min(max(int(d - d0), 0), nb - 1)
                hist[b] += 1
                n += 1
    if n == 0:
        return 0, 0, 0
    empty = max(1, n // 1000)  # a bin with fewer pixels than this counts as empty
    c_lo, c_hi, c_n = 0, nb - 1, n  # the chosen part: all bins, unless a near part qualifies
    b = nb - 1
    while b >= 0:  # parts from the near end (high disparities) down
        while b >= 0 and hist[b] < empty:
            b -= 1
        if b < 0:
            break
        hi_b, cnt, run = b, 0, 0
        lo_b = b
        while b >= 0 and run < gap:
            if hist[b] < empty:
                run += 1
            else:
                run = 0
                lo_b = b
            cnt += hist[b]
            b -= 1
        if cnt >= min_share * n:
            c_lo, c_hi, c_n = lo_b, hi_b, 0
            for k in range(lo_b, hi_b + 1):
                c_n += hist[k]
            break
    lo = hi = -1
    acc = 0
    for k in range(c_lo, c_hi + 1):
        acc += hist[k]
        if lo < 0 and acc > q_lo * c_n:
            lo = k
        if hi < 0 and acc >= q_hi * c_n:
            hi = k
            break
    return lo, max(hi, lo), c_n


class TargetBand:
    """The target's disparity band for the next frame, from the frames before (feedback).

    full: the configured range (absolute, inclusive); margin px added on each side of the
    measured 2..98 % quantiles of the target's cluster of disparities (``_quantiles``: parts
    of the mask's histogram ``gap`` px apart; the nearest with ``min_share`` of the valid
    pixels); a frame with fewer than ``min_pixels`` valid target pixels resets to None (the
    full range), as does ``reset``. A measured edge within 1 px of the band it was measured
    in grows by another margin (the target moves along the band)."""

    def __init__(
        self,
        full: tuple[int, int],
        margin: int = MARGIN_PX,
        min_pixels: int = 200,
        gap: int = 8,
        min_share: float = 0.25,
    ) -> None:
        self.full = (int(full[0]), int(full[1]))
        self.margin = int(margin)
        self.min_pixels = int(min_pixels)
        self.gap = int(gap)
        self.min_share = float(min_share)
        self._hist = np.zeros(self.full[1] - self.full[0] + 1, np.int64)
        self.band: tuple[int, int] | None = None

    def current(self) -> tuple[int, int]:
        return self.band if self.band is not None else self.full

    def reset(self) -> None:
        self.band = None

    def cluster(self, disp: np.ndarray, mask: np.ndarray) -> tuple[int, int, int]:
        """The target's cluster of ``mask``'s valid disparities by the band's rule (the
        nearest part with ``min_share`` of them; the background behind the target stays
        out): (lo, hi) absolute whole px, inclusive, and its pixel count (0: none). Uses
        the band's scratch (one thread, as :meth:`update`)."""
        lo, hi, n = _quantiles(
            disp, mask, self.full[0], self._hist, 0.0, 1.0, self.gap, self.min_share
        )
        return int(lo) + self.full[0], int(hi) + self.full[0], int(n)

    def update(self, disp: np.ndarray, mask: np.ndarray) -> tuple[int, int] | None:
        """disp float32 (H, W) NaN invalid, mask uint8 (H, W) -> the next band (or None)."""
        used = self.current()
        lo, hi, n = _quantiles(
            disp, mask, self.full[0], self._hist, 0.02, 0.98, self.gap, self.min_share
        )
        if n < self.min_pixels:
            self.band = None
            return None
        lo += self.full[0]
        hi += self.full[0]
        m = self.margin
        new_lo = lo - m - (m if lo <= used[0] + 1 and used[0] > self.full[0] else 0)
        new_hi = hi + m + (m if hi >= used[1] - 1 and used[1] < self.full[1] else 0)
        self.band = (max(self.full[0], new_lo), min(self.full[1], new_hi))
        return self.band


__all__ = ["MARGIN_PX", "TargetBand", "Window", "plan_window"]
