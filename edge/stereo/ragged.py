"""Ragged SGM (tSGM, Rothermel et al. 2012): each pixel searched only in its own range.

Pixel p searches disparities lo(p) + k, k < w(p) (``edge.stereo.ranges``). A row's costs,
the strip's partial sums S (rows, row_capacity) and the final row T are stored flat at the
row's offsets off[y, x]; the pass structure, the records and the penalty rules are
``edge.stereo.sgm``'s (same two passes, same path numbering, same ``_guide_rows``).

Path vectors. Every path vector has one fixed slot of ``3 K + 4`` entries (K the widest
range): L_q at disparity lo(q) + k is entry A + k (A = K + 2), every other entry is PAD.
The recursion at p along a path from q reads L_q at d - 1, d, d + 1 for d in p's range,
i.e. entries A + s + k - 1 .. A + s + k + 1 with the shift s = lo(p) - lo(q): the update
loop is the fused full-band loop of ``edge.stereo.aggregate`` with one read offset per
direction, and no copy. An out-of-range neighbour disparity reads PAD, so it costs P2
through min_q + P2 as the text book's recursion; a shift past either end (disjoint ranges)
is clamped to the first all-PAD position, which reads the same PADs and stays inside the
slot. A predecessor outside the strip or with an empty range restarts the path as the
image border does: it reads a zero vector ``Z`` with minimum 0, so the first value is the
raw cost. Each write fills the slot's tail after the range with PAD (K + 2 entries, a
fixed count, which vectorises), the leading A entries are PAD from the pass's reset.

With every range the whole band (lo = min_disp, w = D) the shifts are 0, the reads are the
full-band kernel's, and the result equals ``sgm_strips`` bit for bit (tests).

Costs: census (the right column clamped into the image as ``cost_row``), a dense volume
(``aggregate_ragged``), or learned features at a stride s (1 or 2): fl/fr float32
(F, ceil(H/s), ceil(W/s)) sampled nearest, fl[:, y // s, x // s] against
fr[:, y // s, xr // s] with xr = x - d clamped into the image (s = 1 is
``feature_cost_row``'s cost, bit for bit), alone or fused with census (``fuse_lut``).

Speed notes (640x480 Adirondack, census, random ranges, one thread, the fastest of 9
interleaved calls on the shared 2-core machine): the kernel takes 22 ms a frame at w = 1,
54 ms at w = 9, 68 ms at w = 33; without the update loops 20 ms at w = 9 (the per-pixel
work: four predecessor look-ups, penalties, PAD tails, costs, winner-take-all). LLVM
vectorises the update loop from 32 entries on (16 lanes x 2), so a narrow range runs it
scalar: about 2 ns per entry and direction. Tried and dropped (the same process,
interleaved, w = 9): chunks of 16 with masked lanes, a constant trip count (LLVM unrolls it
to scalar code first): 1.5x slower; a masked loop over the range rounded up to 16: 1.4x
slower; the three reads of a direction rotated through registers: no change. With the sums
also added into S in place (no row T) the chunks were 6x slower over the full band.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit, prange

from edge.stereo.aggregate import PAD
from edge.stereo.census import popcount64
from edge.stereo.sgm import (
    COST_CENSUS,
    COST_FEATURES,
    COST_FUSED,
    COST_VOLUME,
    CostSource,
    Penalties,
    Workspace,
    _guide_rows,
    no_features,
    no_fusion,
    uniform_table,
)
from edge.stereo.wta import _NONE, INVALID


class RaggedSearch(NamedTuple):
    """min_disp; paths8 (else 4); uniq percent; subpixel; lo int32 (H, W) the clipped
    absolute range starts, off int32 (H, W + 1) the row offsets (``ragged_offsets``);
    max_width K; stride of the features (1 or 2); cost_out, the largest cost (``match``'s
    unit); keep_total: copy the final sums back into S (``aggregate_ragged``)."""

    min_disp: int
    paths8: bool
    uniq: int
    subpixel: bool
    lo: np.ndarray
    off: np.ndarray
    max_width: int
    stride: int
    cost_out: int
    keep_total: bool


def slot_length(max_width: int) -> int:
    """Entries of one path vector's slot (see the module docstring)."""
    return 3 * max_width + 4


def row_length(row_capacity: int) -> int:
    """Entries of one row of costs or sums (the matcher's S, T, Crow, Ccache rows)."""
    return row_capacity


def guide_length(width: int, n_disp: int, min_disp: int) -> int:
    """Entries of a row of guided penalties (``_guide_rows``: every right column)."""
    return width + n_disp + abs(min_disp)


def feature_length(width: int, n_disp: int, min_disp: int) -> int:
    """Entries of the padded right feature row (frt, as ``feature_cost_row``'s)."""
    return width + n_disp + abs(min_disp)


def n_vectors(width: int) -> int:
    """Path vectors of one worker: 2 rows x 3 directions x (W + 2) columns, the two
    horizontal ones and the zero vector Z."""
    return 6 * (width + 2) + 3


# ----------------------------------------------------------------------------- costs


@njit(cache=True, boundscheck=False, fastmath=True)
def _cost_row_ragged(src, opt, y, C, flt, frt):  # pragma: no cover - compiled
    """Row y's costs into C uint8 (row_capacity,) at the row's offsets."""
    lo_row = opt.lo[y]
    off = opt.off[y]
    W = lo_row.shape[0]
    mode = src.mode
    md = opt.min_disp
    if mode == COST_VOLUME:
        for x in range(W):
            o = off[x]
            k0 = lo_row[x] - md
            for k in range(off[x + 1] - o):
                C[np.uint64(o + k)] = src.vol[y, x, np.uint64(k0 + k)]
        return
    if mode == COST_CENSUS or mode == COST_FUSED:
        cl = src.cl[y]
        cr = src.cr[y]
        for x in range(W):
            o = off[x]
            c = cl[x]
            b = x - lo_row[x]
            for k in range(off[x + 1] - o):
                xr = min(max(b - k, 0), W - 1)
                C[np.uint64(o + k)] = np.uint8(popcount64(c ^ cr[np.uint64(xr)]))
    if mode == COST_FEATURES or mode == COST_FUSED:
        _feature_row_ragged(src, opt, y, C, flt, frt, mode == COST_FUSED)


@njit(cache=True, boundscheck=False, fastmath=True)
def _feature_row_ragged(src, opt, y, C, flt, frt, fused):  # pragma: no cover - compiled
    """The learned (or fused) cost of row y, as ``feature_cost_row`` with the features at
    ``opt.stride`` (nearest) and each pixel's own range; frt float32 (F, W + D + |min_disp|)
    holds the right row at full resolution, padded with its end columns."""
    fl = src.fl
    fr = src.fr
    s = opt.stride
    lo_row = opt.lo[y]
    off = opt.off[y]
    W = lo_row.shape[0]
    F = fl.shape[0]
    md = opt.min_disp
    fy = y // s
    R = max(-md, 0)
    P = frt.shape[1] - W - R  # left padding: D + max(min_disp, 0)
    for c in range(F):
        v0 = fr[c, fy, 0]
        for i in range(P):
            frt[c, i] = v0
        for x in range(W):
            frt[c, P + x] = fr[c, fy, x // s]
            flt[x, c] = fl[c, fy, x // s]
        v1 = fr[c, fy, (W - 1) // s]
        for i in range(R):
            frt[c, P + W + i] = v1
    acc = np.empty(opt.max_width, np.float32)
    scale = src.feat_scale
    lut = src.fuse_lut
    for x in range(W):
        o = off[x]
        w = off[x + 1] - o
        if w == 0:
            continue
        base = P + x - lo_row[x]
        for k in range(w):
            acc[k] = np.float32(0.0)
        for c in range(F):
            a = flt[x, c]
            for k in range(w):
                acc[k] += a * frt[c, np.uint64(base - k)]
        if fused:
            for k in range(w):
                v = (np.float32(1.0) - acc[k]) * scale + np.float32(0.5)
                q = np.uint8(min(max(v, np.float32(0.0)), np.float32(255.0)))
                u = np.uint64(o + k)
                C[u] = lut[C[u], q]
        else:
            for k in range(w):
                v = (np.float32(1.0) - acc[k]) * scale + np.float32(0.5)
                C[np.uint64(o + k)] = np.uint8(min(max(v, np.float32(0.0)), np.float32(255.0)))


# ----------------------------------------------------------------------- aggregation


@njit(cache=True, boundscheck=False, fastmath=True, inline="always")
def _agg4r(C, o, w, P, A, Mv, ia, ib, ic, ie, sa, sb, sc, se, ma, mb, mc, me,
           oa, ob, oc, oe, p1, pa, pb, pc, pe, O, oy):  # pragma: no cover  # fmt: skip
    """Four uniform path updates of a pixel with costs C[o .. o + w): direction a reads
    vector ia from entry sa (its k - 1 term at k = 0; likewise b, c, e), minimum ma;
    writes vectors oa..oe from entry A, their minima, and the sum to O[oy, o + k]."""
    ta = np.int16(ma + pa)
    tb = np.int16(mb + pb)
    tc = np.int16(mc + pc)
    te = np.int16(me + pe)
    na = np.int16(32767)
    nb = np.int16(32767)
    nc = np.int16(32767)
    ne = np.int16(32767)
    for k in range(w):
        ck = np.int16(C[np.uint64(o + k)])
        a0 = np.uint64(sa + k)
        b0 = np.uint64(sb + k)
        c0 = np.uint64(sc + k)
        e0 = np.uint64(se + k)
        va = np.int16(min(P[ia, a0], P[ia, a0 + np.uint64(2)]) + p1)
        va = np.int16(min(min(P[ia, a0 + np.uint64(1)], va), ta) + ck - ma)
        vb = np.int16(min(P[ib, b0], P[ib, b0 + np.uint64(2)]) + p1)
        vb = np.int16(min(min(P[ib, b0 + np.uint64(1)], vb), tb) + ck - mb)
        vc = np.int16(min(P[ic, c0], P[ic, c0 + np.uint64(2)]) + p1)
        vc = np.int16(min(min(P[ic, c0 + np.uint64(1)], vc), tc) + ck - mc)
        ve = np.int16(min(P[ie, e0], P[ie, e0 + np.uint64(2)]) + p1)
        ve = np.int16(min(min(P[ie, e0 + np.uint64(1)], ve), te) + ck - me)
        u = np.uint64(A + k)
        P[oa, u] = va
        P[ob, u] = vb
        P[oc, u] = vc
        P[oe, u] = ve
        O[oy, np.uint64(o + k)] = np.int16(va + vb + vc + ve)
        na = min(na, va)
        nb = min(nb, vb)
        nc = min(nc, vc)
        ne = min(ne, ve)
    Mv[oa] = na
    Mv[ob] = nb
    Mv[oc] = nc
    Mv[oe] = ne


@njit(cache=True, boundscheck=False, fastmath=True, inline="always")
def _agg2r(C, o, w, P, A, Mv, ia, ic, sa, sc, ma, mc, oa, oc, p1, pa, pc,
           O, oy):  # pragma: no cover  # fmt: skip
    """Two uniform path updates (the 4-path mode); same contract as ``_agg4r``."""
    ta = np.int16(ma + pa)
    tc = np.int16(mc + pc)
    na = np.int16(32767)
    nc = np.int16(32767)
    for k in range(w):
        ck = np.int16(C[np.uint64(o + k)])
        a0 = np.uint64(sa + k)
        c0 = np.uint64(sc + k)
        va = np.int16(min(P[ia, a0], P[ia, a0 + np.uint64(2)]) + p1)
        va = np.int16(min(min(P[ia, a0 + np.uint64(1)], va), ta) + ck - ma)
        vc = np.int16(min(P[ic, c0], P[ic, c0 + np.uint64(2)]) + p1)
        vc = np.int16(min(min(P[ic, c0 + np.uint64(1)], vc), tc) + ck - mc)
        u = np.uint64(A + k)
        P[oa, u] = va
        P[oc, u] = vc
        O[oy, np.uint64(o + k)] = np.int16(va + vc)
        na = min(na, va)
        nc = min(nc, vc)
    Mv[oa] = na
    Mv[oc] = nc


@njit(cache=True, boundscheck=False, fastmath=True, inline="always")
def _agg4gr(C, o, w, P, A, Mv, ia, ib, ic, ie, sa, sb, sc, se, ma, mb, mc, me,
            oa, ob, oc, oe, G, ga, gb, gc, ge, j0, O, oy):  # pragma: no cover  # fmt: skip
    """``_agg4r`` with the guided penalties: P1 of direction a at k is G[ga, j0 + k] and P2
    G[ga + 1, j0 + k] (``agg4g``); every k is inside the pixel's range, so the right
    image's step always counts."""
    na = np.int16(32767)
    nb = np.int16(32767)
    nc = np.int16(32767)
    ne = np.int16(32767)
    for k in range(w):
        ck = np.int16(C[np.uint64(o + k)])
        j = np.uint64(j0 + k)
        a0 = np.uint64(sa + k)
        b0 = np.uint64(sb + k)
        c0 = np.uint64(sc + k)
        e0 = np.uint64(se + k)
        va = np.int16(min(P[ia, a0], P[ia, a0 + np.uint64(2)]) + G[ga, j])
        va = np.int16(min(min(P[ia, a0 + np.uint64(1)], va), np.int16(ma + G[ga + 1, j]))
                      + ck - ma)  # fmt: skip
        vb = np.int16(min(P[ib, b0], P[ib, b0 + np.uint64(2)]) + G[gb, j])
        vb = np.int16(min(min(P[ib, b0 + np.uint64(1)], vb), np.int16(mb + G[gb + 1, j]))
                      + ck - mb)  # fmt: skip
        vc = np.int16(min(P[ic, c0], P[ic, c0 + np.uint64(2)]) + G[gc, j])
        vc = np.int16(min(min(P[ic, c0 + np.uint64(1)], vc), np.int16(mc + G[gc + 1, j]))
                      + ck - mc)  # fmt: skip
        ve = np.int16(min(P[ie, e0], P[ie, e0 + np.uint64(2)]) + G[ge, j])
        ve = np.int16(min(min(P[ie, e0 + np.uint64(1)], ve), np.int16(me + G[ge + 1, j]))
                      + ck - me)  # fmt: skip
        u = np.uint64(A + k)
        P[oa, u] = va
        P[ob, u] = vb
        P[oc, u] = vc
        P[oe, u] = ve
        O[oy, np.uint64(o + k)] = np.int16(va + vb + vc + ve)
        na = min(na, va)
        nb = min(nb, vb)
        nc = min(nc, vc)
        ne = min(ne, ve)
    Mv[oa] = na
    Mv[ob] = nb
    Mv[oc] = nc
    Mv[oe] = ne


@njit(cache=True, boundscheck=False, fastmath=True, inline="always")
def _agg2gr(C, o, w, P, A, Mv, ia, ic, sa, sc, ma, mc, oa, oc, G, ga, gc, j0,
            O, oy):  # pragma: no cover  # fmt: skip
    """Two guided path updates (the 4-path mode); same contract as ``_agg4gr``."""
    na = np.int16(32767)
    nc = np.int16(32767)
    for k in range(w):
        ck = np.int16(C[np.uint64(o + k)])
        j = np.uint64(j0 + k)
        a0 = np.uint64(sa + k)
        c0 = np.uint64(sc + k)
        va = np.int16(min(P[ia, a0], P[ia, a0 + np.uint64(2)]) + G[ga, j])
        va = np.int16(min(min(P[ia, a0 + np.uint64(1)], va), np.int16(ma + G[ga + 1, j]))
                      + ck - ma)  # fmt: skip
        vc = np.int16(min(P[ic, c0], P[ic, c0 + np.uint64(2)]) + G[gc, j])
        vc = np.int16(min(min(P[ic, c0 + np.uint64(1)], vc), np.int16(mc + G[gc + 1, j]))
                      + ck - mc)  # fmt: skip
        u = np.uint64(A + k)
        P[oa, u] = va
        P[oc, u] = vc
        O[oy, np.uint64(o + k)] = np.int16(va + vc)
        na = min(na, va)
        nc = min(nc, vc)
    Mv[oa] = na
    Mv[oc] = nc


@njit(cache=True, boundscheck=False, inline="always")
def _pad_tail(P, i, start, n):  # pragma: no cover - compiled
    """PAD into entries start .. start + n - 1 of vector i."""
    for k in range(n):
        P[i, np.uint64(start + k)] = PAD


@njit(cache=True, boundscheck=False, inline="always")
def _source(P, Mv, i, lo_p, w_p, lo_q, w_q, restart, Z, A):  # pragma: no cover - compiled
    """(vector, first entry read, minimum) of predecessor vector i for a pixel with range
    (lo_p, w_p): the zero vector Z from A - 1 for a restart, else i from A - 1 + s with the
    shift s = lo_p - lo_q clamped to the all-PAD positions past either end."""
    if restart or w_q == 0:
        return Z, A - 1, np.int16(0)
    s = min(max(lo_p - lo_q, -w_p - 1), w_q + 1)
    return i, A - 1 + s, Mv[i]


@njit(cache=True, boundscheck=False)
def reset_slots(P, Mv, A, Z, K):  # pragma: no cover - compiled
    """A pass starts: every vector's leading A entries PAD, Z zeros over its first
    K + 2 read entries (A - 1 .. A + K), minimum 0."""
    n, L = P.shape
    for i in range(n):
        for k in range(A):
            P[i, k] = PAD
    for k in range(L):
        P[Z, k] = PAD
    for k in range(A, A + K + 1):
        P[Z, k] = 0
    Mv[Z] = 0


# fmt: off
@njit(cache=True, boundscheck=False, fastmath=True)
def ragged_strip(src, pen, opt, ws, r0, r1, o0, o1, out_l, out_r, out_c):  # pragma: no cover
    """``sgm_strip`` over per-pixel ranges: aggregate rows r0..r1-1, write disparities of
    rows o0..o1-1 into out_l / out_r float32 (H, W), confidences into out_c (2, H, W).

    ws: S int16 (>= rows, cap), T int16 (1, cap), Crow uint8 (cap,), Ccache uint8
    (>= rows, cap) with use_cache, P int16 (n_vectors(W), slot_length(K)), Mv int16
    (n_vectors(W),), rcost int32 (W,), flt/frt and G as ``sgm_strip``'s. Vector
    (b * 3 + r) * (W + 2) + xx of P is direction r of row buffer b at column xx - 1 (as
    ``sgm_strip``); hb, hb + 1 the horizontal path; Z = hb + 2 the zero vector.
    """
    grey = pen.grey
    W = grey.shape[1]
    nx = W + 2
    hb = 6 * nx
    Z = hb + 2
    K = opt.max_width
    A = K + 2
    tail = K + 2  # PAD entries after a vector's range: its readers stop before A + w + K + 2
    min_disp = opt.min_disp
    p1 = pen.p1
    p2lut = pen.p2lut
    z = p2lut[0]
    guided = pen.guided
    th = pen.thresh
    r0g = max(-min_disp, 0)
    P = ws.P
    Mv = ws.Mv
    S = ws.S
    T = ws.T
    G = ws.G
    LO = opt.lo
    OFF = opt.off
    use_cache = ws.use_cache
    for backward in (False, True):
        reset_slots(P, Mv, A, Z, K)
        for i in range(r1 - r0):
            y = r1 - 1 - i if backward else r0 + i
            first = i == 0
            yp = y + 1 if backward else y - 1  # the row the vertical paths come from
            sy = y - r0
            vp = ((i & 1) ^ 1) * 3 * nx
            vc = (i & 1) * 3 * nx
            C = ws.Ccache[sy] if use_cache else ws.Crow
            if not (use_cache and backward):
                _cost_row_ragged(src, opt, y, C, ws.flt, ws.frt)
            if guided:
                _guide_rows(pen, y, y if first else yp, backward, min_disp, G)
            lo_y = LO[y]
            off_y = OFF[y]
            lo_n = LO[y] if first else LO[yp]
            off_n = OFF[y] if first else OFF[yp]
            for j in range(W):
                x = W - 1 - j if backward else j
                o = off_y[x]
                w = off_y[x + 1] - o
                if w == 0:
                    continue  # nothing written: a reader of this pixel restarts its path
                lp = lo_y[x]
                xs = x + 1 if backward else x - 1  # horizontal path and diagonal a come from xs
                xe = x - 1 if backward else x + 1  # diagonal e comes from (xe, yp)
                ins = 0 <= xs < W
                ine = 0 <= xe < W
                g = np.int32(grey[y, x])
                ih = hb + (j & 1)
                oh = hb + ((j + 1) & 1)
                oa = vc + x + 1
                # predecessors: (vector, first entry, minimum) of each direction
                if ins:
                    qh, sh, mh = _source(P, Mv, ih, lp, w, lo_y[xs], off_y[xs + 1] - off_y[xs],
                                         False, Z, A)
                else:
                    qh, sh, mh = Z, A - 1, np.int16(0)
                qb, sb, mb = _source(P, Mv, vp + nx + x + 1, lp, w, lo_n[x],
                                     off_n[x + 1] - off_n[x], first, Z, A)
                if ins:
                    qa, sa, ma = _source(P, Mv, vp + xs + 1, lp, w, lo_n[xs],
                                         off_n[xs + 1] - off_n[xs], first, Z, A)
                else:
                    qa, sa, ma = Z, A - 1, np.int16(0)
                if ine:
                    qe, se, me = _source(P, Mv, vp + 2 * nx + xe + 1, lp, w, lo_n[xe],
                                         off_n[xe + 1] - off_n[xe], first, Z, A)
                else:
                    qe, se, me = Z, A - 1, np.int16(0)
                O = T if backward else S
                oy = 0 if backward else sy
                if guided:
                    jx = W - 1 + r0g - x + lp  # G's entry of k = 0 (``_guide_rows``)
                    gh = 2 if not ins or abs(g - np.int32(grey[y, xs])) > th else 0
                    gb = 10 if first or abs(g - np.int32(grey[yp, x])) > th else 8
                    if opt.paths8:
                        ga = 6 if first or not ins or abs(g - np.int32(grey[yp, xs])) > th else 4
                        ge = 14 if first or not ine or abs(g - np.int32(grey[yp, xe])) > th else 12
                        _agg4gr(C, o, w, P, A, Mv, qh, qa, qb, qe, sh, sa, sb, se, mh, ma, mb, me,
                                oh, oa, oa + nx, oa + 2 * nx, G, gh, ga, gb, ge, jx, O, oy)
                    else:
                        _agg2gr(C, o, w, P, A, Mv, qh, qb, sh, sb, mh, mb, oh, oa + nx,
                                G, gh, gb, jx, O, oy)
                else:
                    ph = p2lut[abs(g - np.int32(grey[y, xs]))] if ins else z
                    pb = z if first else p2lut[abs(g - np.int32(grey[yp, x]))]
                    if opt.paths8:
                        pa = z if first or not ins else p2lut[abs(g - np.int32(grey[yp, xs]))]
                        pe = z if first or not ine else p2lut[abs(g - np.int32(grey[yp, xe]))]
                        _agg4r(C, o, w, P, A, Mv, qh, qa, qb, qe, sh, sa, sb, se, mh, ma, mb, me,
                               oh, oa, oa + nx, oa + 2 * nx, p1, ph, pa, pb, pe, O, oy)
                    else:
                        _agg2r(C, o, w, P, A, Mv, qh, qb, sh, sb, mh, mb, oh, oa + nx,
                               p1, ph, pb, O, oy)
                _pad_tail(P, oh, A + w, tail)
                _pad_tail(P, oa + nx, A + w, tail)
                if opt.paths8:
                    _pad_tail(P, oa, A + w, tail)
                    _pad_tail(P, oa + 2 * nx, A + w, tail)
                if backward:
                    for k in range(w):
                        u = np.uint64(o + k)
                        T[0, u] = np.int16(T[0, u] + S[sy, u])
                    if opt.keep_total:
                        for k in range(w):
                            u = np.uint64(o + k)
                            S[sy, u] = T[0, u]
            if backward and o0 <= y < o1:
                wta_ragged_row(T[0], C, opt.cost_out, min_disp, opt.uniq, lo_y, off_y,
                               opt.subpixel, out_l[y], ws.rcost, out_r[y], out_c[0, y],
                               out_c[1, y])


@njit(cache=True, parallel=True, boundscheck=False)
def ragged_strips(src, pen, opt, ws, strips, out_l, out_r, out_c):  # pragma: no cover
    """``sgm_strips`` for ``ragged_strip``: strips int64 (n, 4) of (r0, r1, o0, o1), worker
    w takes strips w, w + n_workers, ...; every array of ``ws`` has the worker first."""
    n_workers = ws.S.shape[0]
    n = strips.shape[0]
    for w in prange(n_workers):
        mine = Workspace(ws.S[w], ws.T[w], ws.Crow[w], ws.Ccache[w], ws.use_cache, ws.P[w],
                         ws.Mv[w], ws.rcost[w], ws.flt[w], ws.frt[w], ws.G[w])
        for i in range(w, n, n_workers):
            ragged_strip(src, pen, opt, mine, strips[i, 0], strips[i, 1], strips[i, 2],
                         strips[i, 3], out_l, out_r, out_c)
# fmt: on


# ------------------------------------------------------------------------------- WTA


@njit(cache=True, boundscheck=False, fastmath=True)
def wta_ragged_row(T, C, cost_max, min_disp, uniq, lo_row, off_row, subpixel, out_l, rcost,
                   out_r, margin, match):  # pragma: no cover  # fmt: skip
    """``wta_row`` over per-pixel ranges: T int16 (cap,) the row's final sums and C uint8
    (cap,) its costs at the offsets off_row int32 (W + 1,), ranges starting at lo_row int32
    (W,). Same outputs, rules and ties (a right pixel's candidates packed with
    d - min_disp, so the first best is the smallest disparity, as ``wta_row``)."""
    W = lo_row.shape[0]
    inv_max = np.float32(1.0) / np.float32(max(cost_max, 1))
    for x in range(W):
        rcost[x] = _NONE
    for x in range(W):
        o = off_row[x]
        w = off_row[x + 1] - o
        if w == 0:
            out_l[x] = INVALID
            margin[x] = INVALID
            match[x] = INVALID
            continue
        lo = lo_row[x]
        packed = np.int32(_NONE)
        for k in range(w):
            packed = min(packed, np.int32(np.int32(T[np.uint64(o + k)]) * np.int32(65536)
                                          + np.int32(k)))  # fmt: skip
        bk = np.int64(packed & 0xFFFF)
        best = np.int32(packed >> 16)
        # right view: the best left match of each right pixel xr = x - lo - k >= 0
        base = x - lo
        kd = lo - min_disp
        for k in range(min(w - 1, base) + 1):
            xr = np.uint64(base - k)
            v = np.int32(np.int32(T[np.uint64(o + k)]) * np.int32(65536) + np.int32(kd + k))
            rcost[xr] = min(rcost[xr], v)
        ka = np.uint64(o + max(bk - 1, 0))
        kb = np.uint64(o + min(bk + 1, w - 1))
        ub = np.uint64(o + bk)
        s0 = T[ka]
        s1 = T[ub]
        s2 = T[kb]
        T[ka] = np.int16(32767)
        T[ub] = np.int16(32767)
        T[kb] = np.int16(32767)
        second = np.int16(32767)
        for k in range(w):
            second = min(second, T[np.uint64(o + k)])
        T[kb] = s2
        T[ub] = s1
        T[ka] = s0
        margin[x] = (
            np.float32(1.0)
            if second == 32767 or second <= 0
            else np.float32(np.int32(second) - best) / np.float32(second)
        )
        match[x] = np.float32(C[ub]) * inv_max
        if uniq > 0 and np.int32(second) * (100 - uniq) < best * 100:
            out_l[x] = INVALID
            continue
        d = np.float32(bk + lo)
        if subpixel and 0 < bk < w - 1:
            cm = np.float32(T[ub - np.uint64(1)])
            cp = np.float32(T[ub + np.uint64(1)])
            denom = max(cm, cp) - np.float32(best)
            if denom > 0:
                d += (cm - cp) / (np.float32(2.0) * denom)
        out_l[x] = d
    for x in range(W):
        v = rcost[x]
        out_r[x] = INVALID if v == _NONE else np.float32(min_disp + (v & 0xFFFF))


# ------------------------------------------------------------------------ inspection


def aggregate_ragged(
    cost: np.ndarray,
    grey: np.ndarray,
    paths: int,
    p1: int,
    p2lut: np.ndarray,
    disp_range: tuple[np.ndarray, np.ndarray],
    *,
    grey_r: np.ndarray | None = None,
    table: np.ndarray | None = None,
    thresh: int = 0,
) -> np.ndarray:
    """The ragged kernel's aggregated sums, densely: uint8 (H, W, D) costs (disparity k is
    k) and (lo, hi) int32 (H, W) inclusive ranges -> int16 (H, W, D), the sum over paths
    inside each pixel's range and -1 outside it. One strip, the final sums kept (it
    allocates; for tests and inspection). ``table``: the guided rule, as ``aggregate_volume``.
    """
    from edge.stereo.ranges import ragged_offsets

    if cost.ndim != 3 or cost.dtype != np.uint8:
        raise ValueError(f"cost must be uint8 (H, W, D), got {cost.dtype} {cost.shape}")
    H, W, D = cost.shape
    if grey.shape != (H, W) or grey.dtype != np.uint8:
        raise ValueError("grey must be uint8 (H, W) matching the cost volume")
    if paths not in (4, 8):
        raise ValueError(f"paths must be 4 or 8, got {paths}")
    guided = table is not None
    if table is not None and (grey_r is None or grey_r.shape != (H, W) or grey_r.dtype != np.uint8):
        raise ValueError("the guided rule needs grey_r uint8 (H, W) matching the cost volume")
    lo_in, hi_in = (np.ascontiguousarray(m, np.int32) for m in disp_range)
    if lo_in.shape != (H, W) or hi_in.shape != (H, W):
        raise ValueError("disp_range maps must be (H, W) matching the cost volume")
    lo = np.empty((H, W), np.int32)
    hi = np.empty((H, W), np.int32)
    off = np.empty((H, W + 1), np.int32)
    ragged_offsets(lo_in, hi_in, 0, D, D, W * D, lo, hi, off)
    K = int((hi - lo + 1).max(initial=1))
    K = max(K, 1)
    cap = int(off[:, W].max(initial=1))
    cap = max(cap, 1)
    dummy_c = np.zeros((H, W), np.uint64)
    src = CostSource(COST_VOLUME, dummy_c, dummy_c, np.ascontiguousarray(cost), no_features(),
                     no_features(), np.float32(1), no_fusion())  # fmt: skip
    pen = Penalties(
        grey, grey if grey_r is None else np.ascontiguousarray(grey_r), np.int16(p1),
        np.asarray(p2lut, np.int16), guided, np.int32(thresh),
        uniform_table() if table is None else np.asarray(table, np.int16),
    )  # fmt: skip
    opt = RaggedSearch(0, paths == 8, 0, False, lo, off, K, 1, 0, True)
    nv = n_vectors(W)
    ws = Workspace(
        np.empty((1, H, cap), np.int16), np.empty((1, 1, cap), np.int16),
        np.empty((1, cap), np.uint8), np.empty((1, 1, cap), np.uint8), False,
        np.empty((1, nv, slot_length(K)), np.int16), np.empty((1, nv), np.int16),
        np.empty((1, W), np.int32), np.empty((1, 1, 1), np.float32),
        np.empty((1, 1, 1), np.float32), np.empty((1, 17, W + D), np.int16),
    )  # fmt: skip
    strips = np.array([[0, H, 0, H]], np.int64)
    ragged_strips(src, pen, opt, ws, strips, np.empty((H, W), np.float32),
                  np.empty((H, W), np.float32), np.empty((2, H, W), np.float32))  # fmt: skip
    out = np.full((H, W, D), -1, np.int16)
    S = ws.S[0]
    for y in range(H):
        for x in range(W):
            o, e = off[y, x], off[y, x + 1]
            if e > o:
                out[y, x, lo[y, x] : lo[y, x] + e - o] = S[y, o:e]
    return out
