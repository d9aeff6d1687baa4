"""Semi-global matching over strips of rows: costs, two aggregation passes, winner-take-all.

Aggregation runs in two passes over a strip, as OpenCV's MODE_HH, but keeps only one row of
path vectors per direction: the forward pass (left, top-left, top, top-right) writes its
partial sum to S, the backward pass (right, bottom-right, bottom, bottom-left) adds it to its
own sum in a one-row buffer and runs winner-take-all on the row as soon as it is complete.
Costs are recomputed per row (from census signatures, or copied from a given volume), so the
only large buffer is S: int16 (rows, W, D). Disparity index k stands for ``min_disp + k``.

Cost sources (``cost_mode``): COST_CENSUS from the census rows cl/cr; COST_VOLUME from a
uint8 (H, W, D) volume ``vol`` (tests, inspection); COST_FEATURES from learned unit feature
vectors fl/fr float32 (F, H, W), 1 - cosine scaled by ``feat_scale`` (``feature_cost``).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from edge.stereo.aggregate import agg2, agg4, reset_vectors
from edge.stereo.census import cost_row
from edge.stereo.feature_cost import feature_cost_row
from edge.stereo.wta import wta_row

COST_CENSUS = 0
COST_VOLUME = 1
COST_FEATURES = 2


@njit(cache=True, boundscheck=False, inline="always")
def _limit_row(Crow, lo_row, hi_row, min_disp, cost_out):  # pragma: no cover
    """Outside each pixel's [lo, hi] disparity range the cost is ``cost_out``."""
    W, D = Crow.shape
    for x in range(W):
        lo = lo_row[x] - min_disp
        hi = hi_row[x] - min_disp
        for k in range(D):
            if k < lo or k > hi:
                Crow[x, k] = cost_out


# fmt: off
@njit(cache=True, boundscheck=False, fastmath=True)
def sgm_strip(
    cost_mode, cl, cr, vol, fl, fr, feat_scale, grey, r0, r1, o0, o1, min_disp, paths8, p1,
    p2lut, uniq, subpixel, use_range, lo_map, hi_map, cost_out, keep_total,
    S, T, Crow, Ccache, use_cache, P, Mv, rcost, flt, frt, out_l, out_r,
):  # pragma: no cover
    """Aggregate rows r0..r1-1 and write disparities of rows o0..o1-1 (r0 <= o0 < o1 <= r1).

    S int16 (>= r1-r0, W, D); T int16 (1, W, D) one row of final costs; Crow uint8 (W, D);
    P int16 (6 (W+2) + 2, D+2) path vectors, Mv int16 their minima. Vector
    (b * 3 + r) * (W + 2) + xx holds direction r (the three non-horizontal ones) of row
    buffer b (double buffered) at column xx - 1, so columns 0 and W + 1 are "outside" and
    stay zero; the last two vectors are the horizontal path. keep_total: copy the final
    costs back into S (tests read the whole aggregated volume). frt float32 (F, W + D +
    min_disp) and flt float32 (W, F) are scratch for the feature cost;
    fl/fr are then (F, H, W). use_cache: the forward pass writes each row's costs into
    Ccache uint8 (>= r1-r0, W, D) and the backward pass reads them back instead of
    computing them again (Crow is then unused).
    """
    W = grey.shape[1]
    D = Crow.shape[1]
    nx = W + 2
    hb = 6 * nx
    p1 = np.int16(p1)
    z = p2lut[0]
    for backward in (False, True):
        reset_vectors(P, Mv, 0, hb + 2)
        for i in range(r1 - r0):
            y = r1 - 1 - i if backward else r0 + i
            yp = y + 1 if backward else y - 1  # the row the vertical paths come from
            sy = y - r0
            vp = ((i & 1) ^ 1) * 3 * nx
            vc = (i & 1) * 3 * nx
            C = Ccache[sy] if use_cache else Crow
            if not (use_cache and backward):
                if cost_mode == COST_CENSUS:
                    cost_row(cl[y], cr[y], min_disp, C)
                elif cost_mode == COST_FEATURES:
                    feature_cost_row(fl, fr, y, min_disp, feat_scale, use_range, lo_map[y],
                                     hi_map[y], C, flt, frt)
                else:
                    for x in range(W):
                        for k in range(D):
                            C[x, k] = vol[y, x, k]
                if use_range:
                    _limit_row(C, lo_map[y], hi_map[y], min_disp, cost_out)
            reset_vectors(P, Mv, hb, hb + 1)
            first = i == 0
            for j in range(W):
                x = W - 1 - j if backward else j
                xs = x + 1 if backward else x - 1  # horizontal path and diagonal a come from xs
                xe = x - 1 if backward else x + 1  # diagonal e comes from (xe, yp)
                g = np.int32(grey[y, x])
                ph = p2lut[abs(g - np.int32(grey[y, xs]))] if 0 <= xs < W else z
                ih = hb + (j & 1)
                oh = hb + ((j + 1) & 1)
                pb = z if first else p2lut[abs(g - np.int32(grey[yp, x]))]
                if paths8:
                    pa = z if first or not 0 <= xs < W else p2lut[abs(g - np.int32(grey[yp, xs]))]
                    pe = z if first or not 0 <= xe < W else p2lut[abs(g - np.int32(grey[yp, xe]))]
                    ia = vp + xs + 1
                    ib = vp + nx + x + 1
                    ie = vp + 2 * nx + xe + 1
                    oa = vc + x + 1
                    if backward:
                        agg4(C, x, P, Mv, ih, ia, ib, ie, oh, oa, oa + nx, oa + 2 * nx,
                             p1, ph, pa, pb, pe, T, 0)
                    else:
                        agg4(C, x, P, Mv, ih, ia, ib, ie, oh, oa, oa + nx, oa + 2 * nx,
                             p1, ph, pa, pb, pe, S, sy)
                elif backward:
                    agg2(C, x, P, Mv, ih, vp + nx + x + 1, oh, vc + nx + x + 1,
                         p1, ph, pb, T, 0)
                else:
                    agg2(C, x, P, Mv, ih, vp + nx + x + 1, oh, vc + nx + x + 1,
                         p1, ph, pb, S, sy)
                # forward sums go to S; backward sums to the row buffer T, then S is added:
                # S is written once and read once, and winner-take-all reads a cached row
                if backward:
                    for k in range(D):
                        T[0, x, k] = np.int16(T[0, x, k] + S[sy, x, k])
                    if keep_total:
                        for k in range(D):
                            S[sy, x, k] = T[0, x, k]
            if backward and o0 <= y < o1:
                wta_row(T[0], min_disp, uniq, lo_map[y], hi_map[y], use_range, subpixel,
                        out_l[y], rcost, out_r[y])


@njit(cache=True, parallel=True, boundscheck=False)
def sgm_strips(
    cost_mode, cl, cr, vol, fl, fr, feat_scale, grey, strips, min_disp, paths8, p1, p2lut,
    uniq, subpixel, use_range, lo_map, hi_map, cost_out, keep_total,
    S, T, Crow, Ccache, use_cache, P, Mv, rcost, flt, frt, out_l, out_r,
):  # pragma: no cover
    """Run ``sgm_strip`` over strips in parallel, one workspace slot per worker.

    strips int64 (n, 4): rows (r0, r1, o0, o1) per strip. Worker w (0..S.shape[0]-1) takes
    strips w, w + n_workers, ...; every workspace argument has the worker as first axis.
    """
    n_workers = S.shape[0]
    n = strips.shape[0]
    for w in prange(n_workers):
        for i in range(w, n, n_workers):
            sgm_strip(
                cost_mode, cl, cr, vol, fl, fr, feat_scale, grey, strips[i, 0], strips[i, 1],
                strips[i, 2], strips[i, 3], min_disp, paths8, p1, p2lut, uniq, subpixel,
                use_range, lo_map, hi_map, cost_out, keep_total,
                S[w], T[w], Crow[w], Ccache[w], use_cache, P[w], Mv[w], rcost[w], flt[w], frt[w],
                out_l, out_r,
            )
# fmt: on


def aggregate_volume(
    cost: np.ndarray, grey: np.ndarray, paths: int, p1: int, p2lut: np.ndarray
) -> np.ndarray:
    """The whole aggregated volume: uint8 (H, W, D) costs -> int16 (H, W, D) sum over paths.

    The matcher's own kernel on one strip, with the final costs kept (it allocates the
    volume; for tests and inspection, not for the runtime).
    """
    if cost.ndim != 3 or cost.dtype != np.uint8:
        raise ValueError(f"cost must be uint8 (H, W, D), got {cost.dtype} {cost.shape}")
    H, W, D = cost.shape
    if grey.shape != (H, W) or grey.dtype != np.uint8:
        raise ValueError("grey must be uint8 (H, W) matching the cost volume")
    if paths not in (4, 8):
        raise ValueError(f"paths must be 4 or 8, got {paths}")
    S = np.empty((1, H, W, D), np.int16)
    dummy_c = np.zeros((H, W), np.uint64)
    rng = np.zeros((H, W), np.int32)
    nof = np.zeros((1, 1, 1), np.float32)
    sgm_strips(
        COST_VOLUME, dummy_c, dummy_c, np.ascontiguousarray(cost), nof, nof, np.float32(1), grey,
        np.array([[0, H, 0, H]], np.int64), 0, paths == 8, p1, np.asarray(p2lut, np.int16), 0,
        False, False, rng, rng, 0, True, S, np.empty((1, 1, W, D), np.int16),
        np.empty((1, W, D), np.uint8), np.empty((1, 1, W, D), np.uint8), False,
        np.empty((1, 6 * (W + 2) + 2, D + 2), np.int16),
        np.empty((1, 6 * (W + 2) + 2), np.int16), np.empty((1, W), np.int32),
        np.empty((1, 1, 1), np.float32), np.empty((1, 1, 1), np.float32),
        np.empty((H, W), np.float32), np.empty((H, W), np.float32),
    )  # fmt: skip
    return S[0]
