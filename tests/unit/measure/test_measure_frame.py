"""edge.measure.frame: hand-built targets of known size (planar ellipses, exact disparity)."""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np
import pytest

from edge.core.config import MeasureConfig
from edge.measure.frame import (
    FLAG_EDGE,
    FLAG_OBLIQUE,
    FLAG_SPARSE,
    MeasureCamera,
    measure_frame,
    refine_component,
)

H, W = 480, 640
F, B = 576.0, 0.1
CAM = MeasureCamera(F, (W - 1) / 2, (H - 1) / 2, B)
CFG = MeasureConfig()
BACKGROUND_D = 10.0  # a far wall (5.76 m)


def ellipse_mask(cx: float, cy: float, a: float, b: float, angle_deg: float = 0.0) -> np.ndarray:
    m = np.zeros((H, W), np.uint8)
    s = 16  # cv2 fixed point: 4 fractional bits
    cv2.ellipse(m, (round(cx * s), round(cy * s)), (round(a * s), round(b * s)), angle_deg,
                0, 360, 1, -1, cv2.LINE_8, 4)  # fmt: skip
    return m


def plane_disparity(z0: float, tilt_deg: float = 0.0) -> np.ndarray:
    """Disparity (H, W) of the plane Z = z0 + tan(tilt) X (a target turned about the
    vertical axis), on a far background elsewhere the caller decides."""
    x = (np.arange(W, dtype=np.float64) - CAM.cx) / F
    t = math.tan(math.radians(tilt_deg))
    z = z0 / (1.0 - t * x)  # Z = z0 + t X with X = x Z
    d = F * B / z
    return np.broadcast_to(d[None, :], (H, W)).astype(np.float32)


def scene(mask: np.ndarray, z0: float, tilt_deg: float = 0.0) -> np.ndarray:
    d = np.full((H, W), BACKGROUND_D, np.float32)
    on = mask > 0
    d[on] = plane_disparity(z0, tilt_deg)[on]
    return d


def true_length(x0: float, x1: float, y: float, z0: float, tilt_deg: float) -> float:
    """3-D distance between the plane's points seen at pixels (x0, y) and (x1, y)."""
    t = math.tan(math.radians(tilt_deg))
    pts = []
    for x in (x0, x1):
        u, v = (x - CAM.cx) / F, (y - CAM.cy) / F
        z = z0 / (1.0 - t * u)
        pts.append(np.array([u * z, v * z, z]))
    return float(np.linalg.norm(pts[1] - pts[0]))


def test_fronto_parallel_target_of_known_size() -> None:
    a, b, z = 150.0, 40.0, 1.0
    mask = ellipse_mask(320, 240, a, b)
    (m,) = measure_frame(scene(mask, z), mask, CAM, CFG)
    assert m.flags == ()
    assert m.length_m == pytest.approx(2 * a * z / F, rel=0.01)
    assert m.height_m == pytest.approx(2 * b * z / F, rel=0.03)
    assert m.range_m == pytest.approx(z, rel=0.002)
    assert abs(m.azimuth_rad) < 1e-3 and abs(m.elevation_rad) < 1e-3
    assert m.oblique_deg < 1.0
    # the uncertainty: positive and small for a dense, exact disparity at 1 m
    assert 0 < m.sigma_length_m < 0.015 * m.length_m  # mask_edge_px 3 at both ends of 300 px
    assert m.n_points > 10_000 and m.n_end >= CFG.min_end_points


def test_off_centre_target_bearing() -> None:
    mask = ellipse_mask(480, 120, 80, 30)
    (m,) = measure_frame(scene(mask, 0.8), mask, CAM, CFG)
    assert math.degrees(m.azimuth_rad) == pytest.approx(
        math.degrees(math.atan((480 - CAM.cx) / F)), abs=0.2
    )
    assert m.elevation_rad > 0  # above the axis (image up)


def test_tilted_target_length_and_angle() -> None:
    a, z, tilt = 140.0, 0.8, 25.0
    mask = ellipse_mask(320, 240, a, 35)
    (m,) = measure_frame(scene(mask, z, tilt), mask, CAM, CFG)
    truth = true_length(320 - a, 320 + a, 240, z, tilt)
    assert m.length_m == pytest.approx(truth, rel=0.015)
    assert m.oblique_deg == pytest.approx(tilt, abs=2.0)
    assert FLAG_OBLIQUE not in m.flags


def test_oblique_target_is_flagged() -> None:
    mask = ellipse_mask(320, 240, 120, 35)
    (m,) = measure_frame(scene(mask, 0.9, 50.0), mask, CAM, CFG)
    assert m.oblique_deg > CFG.max_oblique_deg
    assert FLAG_OBLIQUE in m.flags and not m.ok
    loose = dataclasses.replace(CFG, max_oblique_deg=60.0)
    (m2,) = measure_frame(scene(mask, 0.9, 50.0), mask, CAM, loose)
    assert FLAG_OBLIQUE not in m2.flags  # the limit is the setting's


@pytest.mark.parametrize("cx", [W - 60.0, 300.0])
def test_target_cut_by_the_edge_is_flagged(cx: float) -> None:
    cy = 240.0 if cx > 320 else H - 20.0  # off the right border, off the bottom
    mask = ellipse_mask(cx, cy, 150, 40)
    (m,) = measure_frame(scene(mask, 1.0), mask, CAM, CFG)
    assert FLAG_EDGE in m.flags and not m.ok


def test_target_the_right_view_does_not_see_is_flagged() -> None:
    # its left end at x = 40 px, disparity 57.6 px: x - d < 0, out of the right image
    mask = ellipse_mask(190, 240, 150, 40)
    (m,) = measure_frame(scene(mask, 1.0), mask, CAM, CFG)
    assert FLAG_EDGE in m.flags


def test_sparse_target_is_flagged() -> None:
    mask = ellipse_mask(320, 240, 150, 40)
    d = scene(mask, 1.0)
    holes = np.random.default_rng(0).random((H, W)) < 0.995  # 0.5 % valid on the target
    d[(mask > 0) & holes] = np.nan
    cfg = dataclasses.replace(CFG, refine=False)
    (m,) = measure_frame(d, mask, CAM, cfg)
    assert FLAG_SPARSE in m.flags and m.n_points < cfg.min_points


def test_coarse_seed_is_refined_by_the_disparity() -> None:
    a, z = 150.0, 1.0
    target = ellipse_mask(320, 240, a, 40)
    d = scene(target, z)
    seed = np.zeros_like(target)
    seed[200:280, 330:480] = 1  # the right half only, spilling onto the background
    (m,) = measure_frame(d, seed, CAM, CFG)
    assert m.length_m == pytest.approx(2 * a * z / F, rel=0.01)
    refined = refine_component(seed > 0, d, CFG)
    assert refined is not None
    iou = (refined & (target > 0)).sum() / (refined | (target > 0)).sum()
    assert iou > 0.97
    # without refinement the seed itself is measured: half the target and the wall behind
    (raw,) = measure_frame(d, seed, CAM, dataclasses.replace(CFG, refine=False))
    assert abs(raw.length_m / m.length_m - 1) > 0.1


def test_two_targets_and_small_specks() -> None:
    mask = ellipse_mask(180, 150, 90, 30) | ellipse_mask(460, 330, 120, 35)
    mask[10:14, 300:304] = 1  # a speck below min_area_px
    d = scene(ellipse_mask(180, 150, 90, 30), 0.7)
    d2 = scene(ellipse_mask(460, 330, 120, 35), 1.1)
    on2 = ellipse_mask(460, 330, 120, 35) > 0
    d[on2] = d2[on2]
    found = measure_frame(d, mask, CAM, CFG)
    assert len(found) == 2
    big, small = found  # largest first
    assert big.length_m == pytest.approx(240 * 1.1 / F, rel=0.015)
    assert small.length_m == pytest.approx(180 * 0.7 / F, rel=0.015)


def test_uncertainty_grows_with_range_and_the_calibration() -> None:
    mask = ellipse_mask(320, 240, 150, 40)
    (near,) = measure_frame(scene(mask, 0.6), mask, CAM, CFG)
    (far,) = measure_frame(scene(mask, 1.8), mask, CAM, CFG)
    assert far.sigma_length_m / far.length_m > near.sigma_length_m / near.length_m
    cal = dataclasses.replace(CAM, sigma_cal_px=0.5)
    (with_cal,) = measure_frame(scene(mask, 1.8), mask, cal, CFG)
    assert with_cal.sigma_length_m > far.sigma_length_m
    assert with_cal.sigma_range_m > far.sigma_range_m


def test_stated_sigma_matches_the_scatter_of_noisy_frames() -> None:
    """Disparity noise of sigma_d_px, independent per pixel block: the frames' lengths
    scatter by no more than the stated sigma (it is an upper bound, not 10x off)."""
    mask = ellipse_mask(320, 240, 150, 40)
    clean = scene(mask, 1.5)
    rng = np.random.default_rng(1)
    lengths, sigmas = [], []
    for _ in range(12):
        noise = rng.normal(0, CFG.sigma_d_px, (H // 5 + 1, W // 5 + 1)).astype(np.float32)
        noise = np.repeat(np.repeat(noise, 5, 0), 5, 1)[:H, :W]  # 5x5 blocks: corr_px 25
        (m,) = measure_frame(clean + noise * (mask > 0), mask, CAM, CFG)
        lengths.append(m.length_m)
        sigmas.append(m.sigma_length_m)
    assert float(np.std(lengths)) <= 1.5 * float(np.mean(sigmas))
    assert float(np.mean(sigmas)) < 10 * max(float(np.std(lengths)), 1e-5)


def test_bad_input() -> None:
    mask = ellipse_mask(320, 240, 150, 40)
    with pytest.raises(ValueError, match="float32"):
        measure_frame(scene(mask, 1.0).astype(np.float64), mask, CAM, CFG)
    with pytest.raises(ValueError, match="mask"):
        measure_frame(scene(mask, 1.0), mask.astype(bool), CAM, CFG)
    with pytest.raises(ValueError):
        MeasureCamera(0.0, 1, 1, 0.1)
    assert measure_frame(np.full((H, W), np.nan, np.float32), mask, CAM, CFG) == []
