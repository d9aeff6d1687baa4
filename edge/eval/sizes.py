"""Known sizes on real pairs with ground truth (issue 28 item 4): an object's extent measured
by :mod:`edge.measure` from the GT disparity and from a matcher's, with the same mask.

    cal = read_middlebury_calib(scene_dir / "calib.txt")    # f, cx, cy, baseline, doffs
    mask = object_mask(gt)                                  # the fixed rule below
    gt_m, ours_m = measure_pair(gt, ours, mask, cal)        # FrameMeasurement | None each

The object (a fixed rule, the same for every scene; no per-scene tuning): the GT disparity is
cut into regions where it is continuous (neighbours within ``step_px``; an unknown pixel or a
jump is a boundary, widened by one pixel), and the object is the largest region that does
not touch the image border, covers ``min_share`` .. ``max_share`` of the frame, and lies in
front of the scene's median disparity (a compact thing standing out of its background).

The measurement: :func:`edge.measure.frame.measure_frame` with ``refine`` off (the mask is
the object, not a seed), on disparity + ``doffs`` (Middlebury's x-offset of the principal
points: Z = f B / (d + doffs)), so both maps give the same end pixels and differ only in the
depths. I/O only in :func:`read_middlebury_calib`.
"""

from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from edge.core.config import MeasureConfig
from edge.measure.frame import FrameMeasurement, MeasureCamera, measure_frame


@dataclass(frozen=True, slots=True)
class StereoCalib:
    """A rectified pair's calibration: focal length and left principal point (px),
    baseline (m) and ``doffs`` (px, the right principal point's x minus the left's)."""

    focal_px: float
    cx: float
    cy: float
    baseline_m: float
    doffs_px: float

    def camera(self, sigma_cal_px: float = 0.0) -> MeasureCamera:
        return MeasureCamera(self.focal_px, self.cx, self.cy, self.baseline_m, sigma_cal_px)


_NUM = r"[-+]?\d+(?:\.\d*)?(?:[eE][-+]?\d+)?"


def parse_middlebury_calib(text: str) -> StereoCalib:
    """Middlebury 2014's ``calib.txt`` (``cam0=[f 0 cx; 0 f cy; 0 0 1]``, ``baseline`` in
    mm, ``doffs`` px) -> :class:`StereoCalib`. ValueError naming a missing key."""
    kv = {k.strip(): v.strip() for k, v in re.findall(r"^\s*(\w+)\s*=\s*(.+?)\s*$", text, re.M)}
    for key in ("cam0", "baseline", "doffs"):
        if key not in kv:
            raise ValueError(f"calib.txt: no {key!r}")
    cam = [float(v) for v in re.findall(_NUM, kv["cam0"])]
    if len(cam) != 9:
        raise ValueError(f"calib.txt: cam0 needs 9 numbers, got {len(cam)}")
    return StereoCalib(cam[0], cam[2], cam[5], float(kv["baseline"]) / 1e3, float(kv["doffs"]))


def read_middlebury_calib(path: str | Path) -> StereoCalib:
    """:func:`parse_middlebury_calib` of a file."""
    return parse_middlebury_calib(Path(path).read_text())


def object_mask(
    gt: np.ndarray, step_px: float = 1.0, min_share: float = 0.01, max_share: float = 0.25
) -> np.ndarray | None:
    """The fixed rule of the module docstring: uint8 (H, W) 0/1, or None when no region
    qualifies. ``gt``: float32 (H, W) px, NaN (or inf) unknown."""
    if gt.ndim != 2:
        raise ValueError(f"gt must be (H, W), got {gt.shape}")
    d = np.where(np.isfinite(gt), gt, np.nan).astype(np.float32)
    h, w = d.shape
    jump = ~np.isfinite(d)
    with np.errstate(invalid="ignore"):
        dx = np.abs(np.diff(d, axis=1)) > step_px
        dy = np.abs(np.diff(d, axis=0)) > step_px
    jump[:, 1:] |= dx | np.isnan(np.diff(d, axis=1))
    jump[1:, :] |= dy | np.isnan(np.diff(d, axis=0))
    inner = cv2.erode((~jump).astype(np.uint8), np.ones((3, 3), np.uint8))
    n, labels, stats, _ = cv2.connectedComponentsWithStats(inner, connectivity=4)
    median = float(np.nanmedian(d))
    best, best_area = 0, 0
    for i in range(1, n):
        x, y, bw, bh, area = (int(v) for v in stats[i])
        if x == 0 or y == 0 or x + bw >= w or y + bh >= h:
            continue
        if not (min_share * h * w <= area <= max_share * h * w):
            continue
        if float(np.nanmedian(d[labels == i])) <= median:
            continue
        if area > best_area:
            best, best_area = i, area
    return None if best == 0 else (labels == best).astype(np.uint8)


def measure_pair(
    gt: np.ndarray,
    ours: np.ndarray,
    mask: np.ndarray,
    cal: StereoCalib,
    cfg: MeasureConfig | None = None,
) -> tuple[FrameMeasurement | None, FrameMeasurement | None]:
    """The mask's measurement from the GT disparity and from ``ours`` (both float32 (H, W)
    px, NaN/inf unknown), with the same code and mask (``cfg`` with ``refine`` off)."""
    base = MeasureConfig() if cfg is None else cfg
    cfg_fixed = dataclasses.replace(base, refine=False, min_area_px=1)
    cam = cal.camera()
    out = []
    for disp in (gt, ours):
        dd = np.where(np.isfinite(disp), disp + np.float32(cal.doffs_px), np.nan)
        found = measure_frame(dd.astype(np.float32), mask, cam, cfg_fixed)
        out.append(found[0] if found else None)
    return out[0], out[1]


__all__ = ["StereoCalib", "measure_pair", "object_mask", "parse_middlebury_calib",
           "read_middlebury_calib"]  # fmt: skip
