"""edge.measure.track: association over time and the combined estimate with its interval."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from edge.core.config import MeasureConfig
from edge.measure.frame import FLAG_EDGE, FLAG_OBLIQUE, FrameMeasurement
from edge.measure.track import TargetTracker, combine, summarise, t975

CFG = MeasureConfig()
S = 1_000_000_000


def meas(length: float, sigma: float = 0.005, at=(0.0, 0.0, 1.0), flags=()) -> FrameMeasurement:
    c = np.array(at, np.float64)
    half = np.array([length / 2, 0.0, 0.0])
    ends = np.stack([c - half, c + half])
    return FrameMeasurement(
        length_m=length, sigma_length_m=sigma, height_m=length / 4, sigma_height_m=sigma,
        range_m=float(np.linalg.norm(c)), sigma_range_m=0.002, azimuth_rad=0.0,
        elevation_rad=0.0, sigma_bearing_rad=0.001, oblique_deg=0.0, ends_m=ends,
        ends_px=np.zeros((2, 2)), centroid_m=c, n_points=5000, n_end=100, area_px=6000,
        flags=tuple(flags),
    )  # fmt: skip


def test_t975() -> None:
    assert t975(1) == pytest.approx(12.706)
    assert t975(10) == pytest.approx(2.228)
    assert t975(40) == pytest.approx(2.021, abs=2e-3)
    assert t975(1000) == pytest.approx(1.962, abs=2e-3)
    with pytest.raises(ValueError):
        t975(0)


def test_combine_one_frame_and_many() -> None:
    one = combine([0.3], [0.01])
    assert one.value == 0.3 and one.lo == pytest.approx(0.3 - 1.959964 * 0.01)
    # consistent frames: the weighted mean, se = sqrt(1 / sum w), t-interval
    est = combine([0.30, 0.31, 0.30, 0.31], [0.01] * 4)
    assert est.value == pytest.approx(0.305)
    assert est.se == pytest.approx(0.005)
    assert est.hi - est.value == pytest.approx(t975(3) * 0.005)
    # weights: the precise frame dominates
    assert combine([0.30, 0.40], [0.001, 0.1]).value == pytest.approx(0.30, abs=1e-4)
    # frames scattering more than their sigmas: the interval widens (Birge ratio)
    wide = combine([0.25, 0.35, 0.28, 0.33], [0.001] * 4)
    assert wide.se == pytest.approx(np.std([0.25, 0.35, 0.28, 0.33], ddof=1) / 2, rel=1e-6)
    assert math.isnan(combine([], []).value)


def test_interval_coverage_on_simulated_frames() -> None:
    """The 95 % interval holds the truth in about 95 % of simulated targets (>= 90 %)."""
    rng = np.random.default_rng(0)
    hits = 0
    for _ in range(400):
        n = int(rng.integers(2, 8))
        sig = rng.uniform(0.002, 0.01, n)
        est = combine(0.4 + rng.normal(0, sig), sig)
        hits += est.lo <= 0.4 <= est.hi
    assert hits / 400 >= 0.90


def test_tracker_keeps_a_target_and_separates_two() -> None:
    tr = TargetTracker(CFG)
    a = tr.add_frame(0, [meas(0.3, at=(-0.3, 0, 1)), meas(0.5, at=(0.3, 0, 1.2))])
    b = tr.add_frame(S // 2, [meas(0.51, at=(0.32, 0, 1.2)), meas(0.31, at=(-0.28, 0, 1))])
    assert a == [1, 2] and b == [2, 1]
    # a different size at the same place is another target
    assert tr.add_frame(S, [meas(0.9, at=(-0.28, 0, 1))]) == [3]
    # the same place after the gap limit: a new target
    late = int((1 + CFG.max_gap_s + 0.1) * S)
    assert tr.add_frame(late, [meas(0.31, at=(-0.28, 0, 1))]) == [4]
    # a jump beyond max_jump_m: a new target
    assert tr.add_frame(late + S // 2, [meas(0.31, at=(0.5, 0, 1))]) == [5]


def test_flagged_frames_are_excluded_from_the_target() -> None:
    rows = [
        (1, 0, meas(0.300)), (1, S, meas(0.302)), (1, 2 * S, meas(0.298)),
        (1, 3 * S, meas(0.150, flags=(FLAG_EDGE,))),  # cut by the edge: half the fish
        (1, 4 * S, meas(0.420, flags=(FLAG_OBLIQUE,))),
        (2, 0, meas(0.5, flags=(FLAG_EDGE,))),
    ]  # fmt: skip
    s1, s2 = summarise(rows)
    assert (s1.target_id, s1.n_frames, s1.n_used) == (1, 5, 3)
    assert s1.length.value == pytest.approx(0.300, abs=1e-9)
    assert s1.length.lo < 0.300 < s1.length.hi and s1.length.hi - s1.length.lo < 0.03
    assert (s2.n_frames, s2.n_used) == (1, 0) and math.isnan(s2.length.value)
    assert (s1.first_ns, s1.last_ns) == (0, 4 * S)


def test_config_section_validates() -> None:
    from edge.core.errors import ConfigError

    with pytest.raises(ConfigError, match=r"measure\.max_oblique_deg"):
        dataclasses.replace(CFG, max_oblique_deg=120.0)
    with pytest.raises(ConfigError, match=r"measure\.end_zone"):
        dataclasses.replace(CFG, end_zone=0.0)
