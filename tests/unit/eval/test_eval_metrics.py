from __future__ import annotations

import math

import numpy as np
import pytest

from edge.core.errors import ShapeMismatchError
from edge.eval.metrics import bad_fraction, bubble_match_share, score

NAN, INF = np.nan, np.inf
# 7 GT-valid pixels; (1, 2) is GT-unknown and must be ignored whatever the estimate.
GT = np.array([[10, 10, 10, 10], [10, 10, NAN, 10]], np.float32)
# errors:       0   1  1.5   2  |  NaN  inf  (ignored)  3
EST = np.array([[10, 11, 11.5, 12], [NAN, INF, 0, 13]], np.float32)
MASK = np.array([[1, 1, 0, 0], [1, 0, 1, 1]], bool)


def test_hand_computed_scores() -> None:
    s = score(EST, GT)
    assert s.n_gt == 7
    # bad-1: 1.5, 2, NaN, inf, 3 -> 5 of 7 (error 1 is not > 1)
    assert s.bad_1 == pytest.approx(5 / 7)
    # bad-2: NaN, inf, 3 -> 3 of 7 (error 2 is not > 2: strict)
    assert s.bad_2 == pytest.approx(3 / 7)
    assert s.density == pytest.approx(5 / 7)
    assert s.mean_abs_err == pytest.approx((0 + 1 + 1.5 + 2 + 3) / 5)
    assert s.bad_2_nonocc is None


def test_nonocc_mask() -> None:
    # GT-valid and in the mask: (0,0) ok, (0,1) ok, (1,0) NaN bad, (1,3) err 3 bad -> 2/4
    s = score(EST, GT, MASK)
    assert s.bad_2_nonocc == pytest.approx(0.5)
    assert s.bad_2 == pytest.approx(3 / 7)  # the mask does not change the totals


def test_bad_fraction_threshold_and_mask() -> None:
    assert bad_fraction(EST, GT, 0.5) == pytest.approx(6 / 7)
    assert bad_fraction(EST, GT, 2.0, MASK) == pytest.approx(0.5)


def test_ground_truth_invalid_pixels_are_ignored() -> None:
    est = EST.copy()
    est[1, 2] = 1e6  # a wild estimate where GT is unknown changes nothing
    assert score(est, GT) == score(EST, GT)


def test_perfect_and_empty() -> None:
    s = score(GT, GT)
    assert (s.bad_1, s.bad_2, s.density, s.mean_abs_err) == (0.0, 0.0, 1.0, 0.0)
    none = score(np.full((2, 2), NAN), np.full((2, 2), NAN))
    assert none.n_gt == 0 and math.isnan(none.bad_2) and math.isnan(none.mean_abs_err)
    all_invalid = score(np.full((2, 4), NAN), GT)
    assert all_invalid.bad_2 == 1.0 and all_invalid.density == 0.0
    assert math.isnan(all_invalid.mean_abs_err)


def test_shape_mismatch() -> None:
    with pytest.raises(ShapeMismatchError):
        score(np.zeros((2, 3)), GT)
    with pytest.raises(ShapeMismatchError):
        score(EST, GT, np.ones((3, 3), bool))


def test_bubble_match_share_counts_pixels_at_the_bubbles_disparity_away_from_the_gt() -> None:
    gt = np.array([[10, 10, 10, 10, 10], [10, 10, 10, NAN, 10]], np.float32)
    bub = np.array([[30, 30, 30, 30, NAN], [11, 30, 30, 30, NAN]], np.float32)
    # covered and GT-valid: (0,0..3), (1,0..2) -> 7; (1,3) has no GT, (.,4) no bubble
    est = np.array([[30, 29.2, 31.5, NAN], [11.5, 10, INF, 30]], np.float32)
    est = np.concatenate([est, np.array([[30], [30]], np.float32)], axis=1)
    # hits: (0,0) |0| and (0,1) |0.8| within 1 of the bubble and > 2 from the GT;
    # (0,2) 1.5 from the bubble, (0,3) NaN, (1,0) at its bubble but 1.5 from the GT,
    # (1,1) right, (1,2) inf; (1,3) GT unknown and (x,4) uncovered are not scored
    assert bubble_match_share(est, gt, bub) == pytest.approx(2 / 7)
    assert bubble_match_share(est, gt, bub, tol_px=2.0) == pytest.approx(3 / 7)
    assert math.isnan(bubble_match_share(est, gt, np.full_like(gt, NAN)))
    with pytest.raises(ShapeMismatchError):
        bubble_match_share(est, gt, bub[:, :3])
