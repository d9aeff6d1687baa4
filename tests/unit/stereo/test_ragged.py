"""The ragged (tSGM) matcher: the whole band equals today's kernel bit for bit, a box of
ranges equals a window, narrow ranges equal a NumPy reference of the ragged recursion; the
budget, fit_ranges and bad input."""

from __future__ import annotations

import tracemalloc

import cv2
import numpy as np
import pytest

from edge.infer.segment import range_from_mask
from edge.sim.rig import SimRig
from edge.stereo import RangeBudget, SGMParams, StereoMatcher, fit_ranges
from edge.stereo.fused import FusedCost
from edge.stereo.ragged import aggregate_ragged
from edge.stereo.window import Window, plan_window

DIRS8 = [(0, 1), (1, 1), (1, 0), (1, -1), (0, -1), (-1, -1), (-1, 0), (-1, 1)]
DIRS4 = [(0, 1), (1, 0), (0, -1), (-1, 0)]


def unit_features(grey: np.ndarray, seed: int = 0, dim: int = 8) -> np.ndarray:
    """Unit feature vectors (dim, H, W) from the image and its shifts (deterministic)."""
    rng = np.random.default_rng(seed)
    w = rng.standard_normal((dim, 3)).astype(np.float32)
    g = grey.astype(np.float32) / 255
    f = np.tensordot(w, np.stack([g, np.roll(g, 1, 1), np.roll(g, 1, 0)]), 1)
    f /= np.linalg.norm(f, axis=0, keepdims=True) + 1e-6
    return np.ascontiguousarray(f, np.float32)


@pytest.fixture(scope="module")
def cones() -> tuple[np.ndarray, np.ndarray]:
    """Middlebury 2003 cones at half size (188 x 225, disparities 0..31), or skip."""
    from tests.conftest import SHARED_DATA

    folder = SHARED_DATA / "stereo" / "middlebury2003" / "cones"
    if not folder.is_dir():
        pytest.skip("../shared/data/stereo not present (CI always has it)")
    from edge.eval.datasets import load_scene
    from edge.formats.images import to_grey

    sc = load_scene(folder)
    half = [cv2.resize(to_grey(v), None, fx=0.5, fy=0.5, interpolation=cv2.INTER_AREA)
            for v in (sc.left, sc.right)]  # fmt: skip
    return half[0], half[1]


# (n_workers, workspace_mb, tile_rows): one strip; 3 strips on 3 workers; 8 strips of 24
# rows on 2 workers; 7 of 30 on 1 (forced: a small budget plans the two differently, as
# the ragged path vectors are 3 K + 4 long)
PLANS = [(1, 160.0, None), (3, 160.0, None), (2, 160.0, 24), (1, 160.0, 30)]


def _pair_of_matchers(shape, D, min_disp, paths, params, plan, fused):
    workers, mb, tile = plan
    kw = dict(workspace_mb=mb, n_workers=workers, tile_rows=tile,
              feature_dim=8 if fused else 0, fused=fused)  # fmt: skip
    full = StereoMatcher(shape, min_disp + D, min_disp, paths, params, **kw)
    ragged = StereoMatcher(shape, min_disp + D, min_disp, paths, params,
                           ranges=RangeBudget(max_width=D, mean_width=D), **kw)  # fmt: skip
    # the same strip seams, so the same sums (the plans are made to agree here)
    np.testing.assert_array_equal(ragged.strips, full.strips)
    assert len(full.strips) == {(1, None): 1, (3, None): 3, (2, 24): 8, (1, 30): 7}[workers, tile]
    return full, ragged


@pytest.mark.parametrize("plan", PLANS, ids=lambda p: f"workers{p[0]}-{p[1]}MB-tile{p[2]}")
@pytest.mark.parametrize("paths", [8, 4])
@pytest.mark.parametrize("penalties", ["uniform", "guided"])
@pytest.mark.parametrize("cost", ["census", "fused"])
def test_the_whole_band_equals_todays_matcher_bit_for_bit(cones, cost, penalties, paths, plan):
    """Issue 26 item 5: every pixel's range the whole band, max_width = mean_width = D: the
    same disparities (NaN pattern and values), confidences and right-view disparities."""
    left, right = cones
    H, W = left.shape
    D, min_disp = 32, 0 if plan[0] != 3 else 3  # a nonzero min_disp on one plan
    params = SGMParams(penalties=penalties, median=3 if paths == 4 else 0, fill=plan[0] == 1)
    fused = FusedCost() if cost == "fused" else None
    full, ragged = _pair_of_matchers((H, W), D, min_disp, paths, params, plan, fused)
    features = (unit_features(left), unit_features(right, 1)) if fused else None
    want = full.compute(left, right, features=features).copy()
    lo = np.full((H, W), min_disp, np.int32)
    hi = np.full((H, W), min_disp + D - 1, np.int32)
    got = ragged.compute(left, right, disp_range=(lo, hi), features=features)
    assert np.isfinite(want).mean() > 0.5
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(ragged.confidence, full.confidence)
    np.testing.assert_array_equal(ragged.right_disparity, full.right_disparity)


def test_the_whole_band_with_learned_features_alone(cones) -> None:
    """The learned cost without census (COST_FEATURES) through the ragged cost row."""
    left, right = cones
    H, W = left.shape
    kw = dict(feature_dim=8, n_workers=2)
    full = StereoMatcher((H, W), 32, **kw)
    ragged = StereoMatcher((H, W), 32, ranges=RangeBudget(32, 32), **kw)
    f = (unit_features(left), unit_features(right, 1))
    want = full.compute(left, right, features=f).copy()
    lo, hi = np.zeros((H, W), np.int32), np.full((H, W), 31, np.int32)
    np.testing.assert_array_equal(ragged.compute(left, right, disp_range=(lo, hi), features=f),
                                  want)  # fmt: skip


@pytest.mark.parametrize("penalties", ["uniform", "guided"])
@pytest.mark.parametrize("frame", [0, 4, 8])
def test_a_box_of_ranges_equals_the_window(penalties: str, frame: int) -> None:
    """Ranges = the band inside a box, empty outside: the ragged matcher equals today's
    windowed matcher (window planned around the box, the box's ranges) bit for bit, and
    so inside the target; outside the box both are NaN. Empty ranges restart the paths as
    the window's border does."""
    H, W = 240, 320
    f = SimRig((H, W), seed=3).frame(frame)
    ys, xs = np.nonzero(f.mask)
    cy, cx, hy, hx = (ys.min() + ys.max()) // 2, (xs.min() + xs.max()) // 2, H // 5, W // 5
    box = (max(cy - hy, 0), min(cy + hy, H), max(cx - hx, 0), min(cx + hx, W))  # on the target
    mask = np.zeros((H, W), np.uint8)
    mask[box[0] : box[1], box[2] : box[3]] = 1
    d = f.disparity[f.mask > 0]
    lo_d, hi_d = max(int(d.min()) - 4, 0), min(int(d.max()) + 4, 63)
    rng = range_from_mask(mask, lo_d, hi_d)
    params = SGMParams(penalties=penalties, median=5)
    today = StereoMatcher((H, W), 64, params=params, n_workers=2, tile_rows=40)
    win = plan_window(mask, (lo_d, hi_d), halo=4, margin=8)
    assert win is not None
    want = today.compute(f.left, f.right, disp_range=rng, window=win).copy()
    want_conf = today.confidence.copy()
    n = hi_d - lo_d + 1
    ragged = StereoMatcher((H, W), 64, params=params, n_workers=2, tile_rows=40,
                           ranges=RangeBudget(max_width=n, mean_width=n))  # fmt: skip
    np.testing.assert_array_equal(ragged.strips, today.strips)
    got = ragged.compute(f.left, f.right, disp_range=rng)
    inside = mask > 0
    np.testing.assert_array_equal(got, want)
    assert np.isfinite(want[inside]).sum() > 1000
    assert np.isnan(got[~inside]).all()
    np.testing.assert_array_equal(ragged.confidence[:, inside], want_conf[:, inside])


# --------------------------------------------------------------- the NumPy reference

BIG = 10**9


def numpy_ragged_path(C, grey, lo, hi, dy, dx, p1, lut):
    """The ragged recursion along one direction, pixel by pixel, on absolute disparities:
    L_q(d) is BIG outside q's range; an empty or outside predecessor restarts the path.
    Returns int64 (H, W, D), 0 outside each pixel's range."""
    H, W, D = C.shape
    L = np.zeros((H, W, D), np.int64)
    ys = range(H) if dy >= 0 else range(H - 1, -1, -1)
    xs = range(W) if dx >= 0 else range(W - 1, -1, -1)
    for y in ys:
        for x in xs:
            if lo[y, x] > hi[y, x]:
                continue
            d = np.arange(lo[y, x], hi[y, x] + 1)
            c = C[y, x, d].astype(np.int64)
            yq, xq = y - dy, x - dx
            if not (0 <= yq < H and 0 <= xq < W) or lo[yq, xq] > hi[yq, xq]:
                L[y, x, d] = c
                continue
            prev = np.full(D + 2, BIG, np.int64)  # disparity d at entry d + 1
            rq = np.arange(lo[yq, xq], hi[yq, xq] + 1)
            prev[rq + 1] = L[yq, xq, rq]
            m = prev[rq + 1].min()
            p2 = int(lut[abs(int(grey[y, x]) - int(grey[yq, xq]))])
            best = np.minimum.reduce([prev[d + 1], prev[d] + p1, prev[d + 2] + p1,
                                      np.full(d.size, m + p2)])  # fmt: skip
            L[y, x, d] = c + best - m
    return L


def random_ranges(H, W, D, seed):
    """Random ranges 1..D wide, a tenth empty, rows with disjoint neighbours."""
    rng = np.random.default_rng(seed)
    lo = rng.integers(0, D, (H, W)).astype(np.int32)
    w = rng.integers(1, 7, (H, W))
    w[rng.random((H, W)) < 0.1] = 0
    lo[::3, ::2] = 0  # neighbours [0, ...] beside [lo > their top]: disjoint ranges
    hi = np.minimum(lo + w - 1, D - 1).astype(np.int32)
    return lo, hi


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("paths,dirs", [(8, DIRS8), (4, DIRS4)], ids=["8paths", "4paths"])
def test_narrow_ranges_equal_the_numpy_recursion(paths, dirs, seed) -> None:
    H, W, D = 11, 17, 14
    rng = np.random.default_rng(10 + seed)
    C = rng.integers(0, 64, (H, W, D)).astype(np.uint8)
    grey = rng.integers(0, 256, (H, W)).astype(np.uint8)
    lo, hi = random_ranges(H, W, D, seed)
    shift = lo[:, 1:] - lo[:, :-1]
    assert (np.abs(shift) > 6).any() and (lo > hi).any()  # disjoint and empty ones exist
    lut = SGMParams(p1=7, p2=90, p2_gamma=8.0).p2_lut()
    ref = sum(numpy_ragged_path(C, grey, lo, hi, *r, 7, lut) for r in dirs)
    got = aggregate_ragged(C, grey, paths, 7, lut, (lo, hi))
    k = np.arange(D)[None, None, :]
    inside = (k >= lo[..., None]) & (k <= hi[..., None])
    np.testing.assert_array_equal(got[inside], ref[inside])
    assert (got[~inside] == -1).all()


def test_a_pixel_with_an_empty_range_restarts_its_neighbours_paths() -> None:
    """A hand case, one row: p's left neighbour is empty, so its horizontal path starts
    afresh; with every range the band the ragged sums equal today's (aggregate_volume)."""
    from edge.stereo.sgm import aggregate_volume

    rng = np.random.default_rng(3)
    C = rng.integers(0, 64, (1, 6, 5)).astype(np.uint8)
    grey = np.full((1, 6), 100, np.uint8)
    lut = SGMParams(p1=5, p2=40, p2_gamma=0).p2_lut()
    lo = np.zeros((1, 6), np.int32)
    hi = np.full((1, 6), 4, np.int32)
    whole = aggregate_ragged(C, grey, 4, 5, lut, (lo, hi))
    np.testing.assert_array_equal(whole, aggregate_volume(C, grey, 4, 5, lut))
    hi[0, 2] = -1  # pixel 2 empty: pixel 3's left path restarts (its raw cost), and
    lo[0, 4], hi[0, 4] = 3, 3  # pixel 4 sees only d = 3 of pixel 3 and of pixel 5
    got = aggregate_ragged(C, grey, 4, 5, lut, (lo, hi))
    assert (got[0, 2] == -1).all()
    ref = sum(numpy_ragged_path(C, grey, lo, hi, *r, 5, lut) for r in DIRS4)
    np.testing.assert_array_equal(got[0, 3], ref[0, 3])
    # the vertical paths of a one-row image are raw costs; left path restarted at 3
    right_of_3 = numpy_ragged_path(C, grey, lo, hi, 0, -1, 5, lut)[0, 3]
    np.testing.assert_array_equal(got[0, 3], 3 * C[0, 3].astype(int) + right_of_3)


# --------------------------------------------------------------- guided, narrow ranges


def numpy_guided_path(C, gl, gr, lo, hi, dy, dx, tab, th):
    """``numpy_ragged_path`` with MC-CNN's penalties: the left step |I_L(p) - I_L(q)| and
    the right one |I_R(y, x - d) - I_R(y - dy, x - d - dx)| (outside the image: a step)."""
    H, W, D = C.shape
    L = np.zeros((H, W, D), np.int64)
    ys = range(H) if dy >= 0 else range(H - 1, -1, -1)
    xs = range(W) if dx >= 0 else range(W - 1, -1, -1)
    vert = 1 if dx == 0 else 0
    for y in ys:
        for x in xs:
            if lo[y, x] > hi[y, x]:
                continue
            d = np.arange(lo[y, x], hi[y, x] + 1)
            c = C[y, x, d].astype(np.int64)
            yq, xq = y - dy, x - dx
            if not (0 <= yq < H and 0 <= xq < W) or lo[yq, xq] > hi[yq, xq]:
                L[y, x, d] = c
                continue
            e1 = int(abs(int(gl[y, x]) - int(gl[yq, xq])) > th)
            xr, xn = x - d, x - d - dx
            ok = (xr >= 0) & (xr < W) & (xn >= 0) & (xn < W)
            e2 = np.ones(d.size, np.int64)
            a = gr[y, np.clip(xr, 0, W - 1)].astype(int)
            b = gr[yq, np.clip(xn, 0, W - 1)].astype(int)
            e2[ok] = (np.abs(a - b) > th)[ok]
            pen1 = tab[vert, e1 + e2, 0].astype(np.int64)
            pen2 = tab[vert, e1 + e2, 1].astype(np.int64)
            prev = np.full(D + 2, BIG, np.int64)
            rq = np.arange(lo[yq, xq], hi[yq, xq] + 1)
            prev[rq + 1] = L[yq, xq, rq]
            m = prev[rq + 1].min()
            best = np.minimum.reduce([prev[d + 1], prev[d] + pen1, prev[d + 2] + pen1, m + pen2])
            L[y, x, d] = c + best - m
    return L


@pytest.mark.parametrize("paths,dirs", [(8, DIRS8), (4, DIRS4)], ids=["8paths", "4paths"])
def test_narrow_guided_ranges_equal_the_numpy_recursion(paths, dirs) -> None:
    H, W, D = 10, 15, 12
    rng = np.random.default_rng(5)
    C = rng.integers(0, 64, (H, W, D)).astype(np.uint8)
    gl = rng.integers(0, 40, (H, W)).astype(np.uint8)
    gr = rng.integers(0, 40, (H, W)).astype(np.uint8)
    lo, hi = random_ranges(H, W, D, 7)
    tab = SGMParams(p1=12, p2=120, penalties="guided").guided_table()
    ref = sum(numpy_guided_path(C, gl, gr, lo, hi, *r, tab, 5) for r in dirs)
    got = aggregate_ragged(C, gl, paths, 12, np.zeros(256, np.int16), (lo, hi), grey_r=gr,
                           table=tab, thresh=5)  # fmt: skip
    k = np.arange(D)[None, None, :]
    inside = (k >= lo[..., None]) & (k <= hi[..., None])
    np.testing.assert_array_equal(got[inside], ref[inside])


# ---------------------------------------------------------------- matcher, narrow


def test_narrow_ranges_around_the_truth_find_it_and_allocate_nothing() -> None:
    """A rendered frame, ranges of 9 around the ground truth: the disparities stay in the
    ranges, match the truth on the target, and a compute after warm-up allocates nothing
    large. Judged on the target (the fish), whose texture is the rig's own: the background
    is a real photo where ../shared is beside the repository and procedural elsewhere (an
    installed package, the arm64 check), and the figures on it differ (density of the
    whole frame 0.79 here, 0.49 there; on the target 0.64 both)."""
    H, W = 240, 320
    f = SimRig((H, W), seed=3).frame(2)
    gt = np.nan_to_num(f.disparity, nan=0.0)
    lo = (np.rint(gt) - 4).astype(np.int32)
    hi = lo + 8
    m = StereoMatcher((H, W), 96, n_workers=2, ranges=RangeBudget(max_width=13, mean_width=9))
    disp = m.compute(f.left, f.right, disp_range=(lo, hi)).copy()
    lo_c, hi_c = np.maximum(lo, 0), np.minimum(hi, 95)
    ok = np.isfinite(disp)
    assert ((disp[ok] >= lo_c[ok] - 0.5) & (disp[ok] <= hi_c[ok] + 0.5)).all()
    target = f.mask > 0
    assert ok[target].mean() > 0.5
    good = ok & target
    assert (np.abs(disp[good] - f.disparity[good]) <= 2).mean() > 0.7
    tracemalloc.start()
    base = tracemalloc.get_traced_memory()[0]
    m.compute(f.left, f.right, disp_range=(lo, hi))
    current, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert peak - base < 256 * 1024 and current - base < 64 * 1024


@pytest.mark.parametrize("penalties", ["uniform", "guided"])
def test_the_result_does_not_depend_on_what_the_workspace_held(penalties: str) -> None:
    """Every buffer filled with random bytes between two computes of the same frame and
    ranges (narrow, random, some empty): the same bits. The kernel reads no path vector
    entry, cost or sum it did not write this frame (the PAD margins are reset per pass)."""
    H, W = 120, 160
    f = SimRig((H, W), seed=3).frame(1)
    lo, hi = random_ranges(H, W, 40, 3)
    m = StereoMatcher((H, W), 48, params=SGMParams(penalties=penalties), n_workers=2,
                      tile_rows=30, ranges=RangeBudget(max_width=8, mean_width=6))  # fmt: skip
    first = m.compute(f.left, f.right, disp_range=(lo, hi)).copy()
    conf = m.confidence.copy()
    noise = np.random.default_rng(0)
    for buf in m._buffers():
        flat = buf.reshape(-1).view(np.uint8)
        flat[:] = noise.integers(0, 256, flat.size, dtype=np.uint8)
    np.testing.assert_array_equal(m.compute(f.left, f.right, disp_range=(lo, hi)), first)
    np.testing.assert_array_equal(m.confidence, conf)


def test_features_at_stride_two_are_sampled_nearest(cones) -> None:
    """Stride 2: the cost of (x, y, d) from fl[:, y // 2, x // 2] and fr[:, y // 2,
    (x - d) // 2]; equal to stride 1 on the features repeated to full size."""
    left, right = cones
    H, W = left.shape
    small = [cv2.resize(g, ((W + 1) // 2, (H + 1) // 2), interpolation=cv2.INTER_AREA)
             for g in (left, right)]  # fmt: skip
    fl, fr = unit_features(small[0]), unit_features(small[1], 1)
    assert fl.shape == (8, (H + 1) // 2, (W + 1) // 2)
    up = [np.ascontiguousarray(f.repeat(2, 1).repeat(2, 2)[:, :H, :W]) for f in (fl, fr)]
    rng = np.random.default_rng(4)
    lo = rng.integers(0, 24, (H, W)).astype(np.int32)
    hi = lo + rng.integers(0, 9, (H, W)).astype(np.int32)
    budget = RangeBudget(max_width=9, mean_width=9)
    raw = SGMParams(uniqueness=0, lr_max_diff=-1, speckle_size=0)  # the kernel's output
    kw = dict(params=raw, n_workers=2, feature_dim=8, fused=FusedCost(), ranges=budget)
    s2 = StereoMatcher((H, W), 32, feature_stride=2, **kw)
    s1 = StereoMatcher((H, W), 32, **kw)
    got = s2.compute(left, right, disp_range=(lo, hi), features=(fl, fr)).copy()
    want = s1.compute(left, right, disp_range=(lo, hi), features=(up[0], up[1]))
    assert np.isfinite(want).mean() > 0.9
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(s2.confidence, s1.confidence)
    with pytest.raises(ValueError, match="features"):
        s2.compute(left, right, disp_range=(lo, hi), features=(up[0], up[1]))


# ----------------------------------------------------------- budget, fit, bad input


def test_range_budget_validation_and_capacity() -> None:
    b = RangeBudget(max_width=33, mean_width=12)
    assert b.row_capacity(640) == 640 * 12
    for mx, mean in ((5, 6), (4, 0), (0, 0)):
        with pytest.raises(ValueError, match="mean_width"):
            RangeBudget(max_width=mx, mean_width=mean)
    with pytest.raises(ValueError, match="max_width"):
        StereoMatcher((20, 40), 16, ranges=RangeBudget(17, 8))


def test_fit_ranges_narrows_the_widest_symmetrically_until_the_row_fits() -> None:
    lo = np.array([[10, 0, 5, 20, 3], [0, 0, 0, 0, 0]], np.int32)
    hi = np.array([[10, 19, 8, 29, 2], [3, 3, 3, 3, 3]], np.int32)
    # widths row 0: 1, 20, 4, 10, 0 (35); row 1: 4 x 5 = 20
    n = fit_ranges(lo, hi, max_width=12, row_capacity=20)
    w = np.maximum(hi - lo + 1, 0)
    assert w.max() <= 12 and (w.sum(axis=1) <= 20).all()
    # row 0: the common width c with 1 + c + 4 + c <= 20 is 7; row 1 fits as it was
    np.testing.assert_array_equal(w, [[1, 7, 4, 7, 0], [4, 4, 4, 4, 4]])
    assert n == 2
    # about the centres: [0, 19] (centre 9.5) -> [6, 12]; [20, 29] -> [21, 27]
    assert (lo[0, 1], hi[0, 1], lo[0, 3], hi[0, 3]) == (6, 12, 21, 27)
    assert fit_ranges(lo, hi, 12, 20) == 0  # a fitted row is left alone
    # max_width alone
    lo2, hi2 = np.zeros((1, 3), np.int32), np.array([[30, 4, 9]], np.int32)
    assert fit_ranges(lo2, hi2, 8, 100) == 2
    np.testing.assert_array_equal(hi2 - lo2 + 1, [[8, 5, 8]])
    with pytest.raises(ValueError, match="int32"):
        fit_ranges(lo.astype(np.int64), hi, 12, 20)


def test_fitted_ranges_are_accepted_and_unfitted_ones_refused() -> None:
    H, W = 30, 40
    img = np.random.default_rng(0).integers(0, 256, (H, W)).astype(np.uint8)
    budget = RangeBudget(max_width=8, mean_width=4)
    m = StereoMatcher((H, W), 16, ranges=budget, n_workers=1)
    lo = np.zeros((H, W), np.int32)
    hi = np.full((H, W), 6, np.int32)  # 7 wide: fits max_width, not the row
    with pytest.raises(ValueError, match=r"row 0: 280 disparities .* capacity 160"):
        m.compute(img, img, disp_range=(lo, hi))
    narrow = np.full((H, W), 2, np.int32)
    narrow[5, 7] = 20  # clipped to 15: 16 wide
    with pytest.raises(ValueError, match=r"row 5, column 7: a range of 16 .* max_width 8"):
        m.compute(img, img, disp_range=(lo, narrow))
    assert fit_ranges(lo, hi, budget.max_width, budget.row_capacity(W)) == H * W
    disp = m.compute(img, img, disp_range=(lo, hi))
    assert disp.shape == (H, W)
    # ranges are clipped to the band before they are counted: [-5, 2] is 3 wide
    lo[:], hi[:] = -5, 2
    m.compute(img, img, disp_range=(lo, hi))
    with pytest.raises(ValueError, match="needs disp_range"):
        m.compute(img, img)
    with pytest.raises(ValueError, match="window"):
        m.compute(img, img, disp_range=(lo, hi), window=Window(0, 10, 0, 20, 0, 5))
    with pytest.raises(ValueError, match="integer map"):
        m.compute(img, img, disp_range=(lo.astype(np.float32), hi))
    with pytest.raises(ValueError, match="feature_stride"):
        StereoMatcher((H, W), 16, feature_stride=2)
    with pytest.raises(ValueError, match="feature_stride"):
        StereoMatcher((H, W), 16, feature_stride=3, ranges=budget)


def test_ragged_workspace_follows_the_budget() -> None:
    """The ragged workspace is sized by W x mean_width, not W x D."""
    shape = (120, 160)
    full = StereoMatcher(shape, 128, n_workers=2, workspace_mb=400)
    ragged = StereoMatcher(shape, 128, n_workers=2, workspace_mb=400,
                           ranges=RangeBudget(max_width=33, mean_width=12))  # fmt: skip
    assert ragged.workspace_bytes < full.workspace_bytes / 4
