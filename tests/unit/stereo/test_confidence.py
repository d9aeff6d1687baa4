"""Issue 15 item 5: the WTA's confidences, the check on the winner's cost, the bounded fill."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from edge.stereo import SGMParams, StereoMatcher
from edge.stereo.postprocess import fill_invalid
from edge.stereo.wta import match_check, wta_row
from tests.unit.stereo.test_matcher import textured_pair


def _wta(T: np.ndarray, C: np.ndarray, uniq: int, lo: np.ndarray | None = None, hi=None):
    W, D = T.shape
    out_l = np.empty(W, np.float32)
    out_r = np.empty(W, np.float32)
    margin = np.full(W, -1.0, np.float32)
    match = np.full(W, -1.0, np.float32)
    use_range = lo is not None
    lo = np.zeros(W, np.int32) if lo is None else lo
    hi = np.full(W, D - 1, np.int32) if hi is None else hi
    T0 = T.copy()
    wta_row(T, C, 40, 0, uniq, lo, hi, use_range, False, out_l, np.empty(W, np.int32), out_r,
            margin, match)  # fmt: skip
    np.testing.assert_array_equal(T, T0)  # the masked neighbours are restored
    return out_l, margin, match


def test_margin_and_match_hand_computed() -> None:
    T = np.array(
        [
            [10, 4, 6, 8, 20],  # best 4 at k 1; k 0..2 masked -> second 8: margin 0.5
            [5, 5, 5, 5, 5],  # flat: best k 0, second 5 -> margin 0 (rejected at uniq 5)
            [30, 30, 2, 3, 30],  # best k 2, neighbours masked -> second 30: 28 / 30
        ],
        np.int16,
    )
    C = np.array([[9, 10, 11, 12, 13], [7, 7, 7, 7, 7], [0, 1, 2, 3, 4]], np.uint8)
    d, margin, match = _wta(T, C, uniq=5)
    np.testing.assert_allclose(margin, [0.5, 0.0, 28 / 30], rtol=1e-6)
    np.testing.assert_allclose(match, [10 / 40, 7 / 40, 2 / 40], rtol=1e-6)
    assert d[0] == 1.0 and np.isnan(d[1]) and d[2] == 2.0
    d0, m0, _ = _wta(T, C, uniq=0)  # the margin does not depend on the test being on
    np.testing.assert_array_equal(m0, margin)
    assert d0[1] == 0.0


def test_empty_range_and_no_second_candidate() -> None:
    T = np.array([[3, 1, 2, 9], [3, 1, 2, 9]], np.int16)
    C = np.zeros((2, 4), np.uint8)
    lo = np.array([2, 0], np.int32)
    hi = np.array([1, 1], np.int32)  # pixel 0: empty range; pixel 1: two disparities only
    d, margin, match = _wta(T, C, uniq=5, lo=lo, hi=hi)
    assert np.isnan(d[0]) and np.isnan(margin[0]) and np.isnan(match[0])
    assert d[1] == 1.0 and margin[1] == 1.0  # nothing outside the best's neighbours


def test_match_check_hand_computed() -> None:
    disp = np.array([[1.0, np.nan, 3.0], [4.0, 5.0, 6.0]], np.float32)
    match = np.array([[0.6, 0.9, 0.5], [0.2, 0.51, np.nan]], np.float32)
    n = match_check(disp, match, np.float32(0.5))
    assert n == 2
    np.testing.assert_array_equal(np.isnan(disp), [[True, True, False], [False, True, False]])


def test_fill_bounded_runs_hand_computed() -> None:
    row = [1, np.nan, np.nan, 3, np.nan, np.nan, np.nan, np.nan, np.nan, 2, np.nan]
    disp = np.array([row, row], np.float32)
    bounded = disp.copy()
    assert fill_invalid(bounded, 3) == 2 * 3  # the 2-run (min 1) and the border run (2)
    np.testing.assert_array_equal(bounded[0, :4], [1, 1, 1, 3])
    assert np.isnan(bounded[0, 4:9]).all() and bounded[0, 10] == 2  # the 5-run stays
    dense = disp.copy()
    assert fill_invalid(dense) == 2 * 8  # 0: every run, as before
    np.testing.assert_array_equal(dense[0], [1, 1, 1, 3, 2, 2, 2, 2, 2, 2, 2])
    assert fill_invalid(np.full((2, 5), np.nan, np.float32), 3) == 0  # nothing to fill from


def test_matcher_confidence_shape_and_its_checks() -> None:
    left, right = textured_pair(48, 80, 6.0, seed=8)
    rng = np.random.default_rng(5)
    left[:, 40:50] = rng.integers(0, 256, (48, 10))  # a band that matches nothing
    base = SGMParams(uniqueness=0, lr_max_diff=-1, speckle_size=0)
    m = StereoMatcher((48, 80), 16, params=base)
    d_all = m.compute(left, right).copy()
    conf = m.confidence
    assert conf.shape == (2, 48, 80) and conf.dtype == np.float32
    assert np.isfinite(conf).all() and (conf[0] >= 0).all() and (conf[0] <= 1).all()
    good = np.abs(d_all - 6.0) < 1
    # a useful confidence: the matched texture scores better than the band on both
    assert np.median(conf[0][good]) > np.median(conf[0][:, 41:49])
    assert np.median(conf[1][good]) < np.median(conf[1][:, 41:49])
    strict = StereoMatcher((48, 80), 16, params=replace(base, max_match=0.3))
    d = strict.compute(left, right)
    np.testing.assert_array_equal(np.isnan(d), conf[1] > 0.3)
    bounded = StereoMatcher((48, 80), 16, params=SGMParams(fill=True, fill_max_run=4))
    db = bounded.compute(left, right)
    assert np.isnan(db[:, 41:49]).mean() > 0.5  # the band is wider than 4 px: left invalid
    assert np.isfinite(db[:, 60:]).all()


@pytest.mark.parametrize(
    ("kw", "msg"),
    [({"max_match": 0.0}, "max_match"), ({"max_match": 1.5}, "max_match"),
     ({"fill_max_run": -1}, "fill_max_run")],
)  # fmt: skip
def test_bad_check_settings_raise(kw: dict, msg: str) -> None:
    with pytest.raises(ValueError, match=msg):
        SGMParams(**kw)


def test_margin_separates_good_from_bad_on_a_real_scene(shared_stereo) -> None:
    from edge.eval.datasets import load_scene
    from edge.formats.images import to_grey

    sc = load_scene(shared_stereo / "middlebury2003" / "cones")
    m = StereoMatcher(sc.shape, sc.max_disp, params=SGMParams(uniqueness=0, lr_max_diff=-1))
    d = m.compute(to_grey(sc.left), to_grey(sc.right))
    ok = np.isfinite(sc.gt) & np.isfinite(d)
    bad = np.abs(d - sc.gt) > 2
    margin = m.confidence[0]
    low, high = ok & (margin < 0.02), ok & (margin > 0.1)
    assert low.sum() > 100 and high.sum() > 100
    assert bad[low].mean() > 2 * bad[high].mean()
