"""edge.frame: one raw pair -> one FrameResult (rectify, stereo, points, the target's range,
the depth band after it), equal to its stages composed by hand; its feedback (one
FrameFeedback for the target band and the depth band) and a recorded hint; a steady-state
frame allocates nothing large."""

from __future__ import annotations

import tracemalloc
from dataclasses import fields
from pathlib import Path

import cv2
import numpy as np
import pytest

from edge.camera import PinholeRig
from edge.core.config import CalibrationConfig, PointsConfig, TextureConfig
from edge.frame import FramePipeline
from edge.geometry.calibration import (
    Band,
    CalibrationSet,
    band_edges,
    read_calibration,
    write_calibration,
)
from edge.geometry.rectify import BandRectifier
from edge.pipeline import FrameHint, StageTimes, StereoPipeline
from edge.sim.rig import SimRig
from edge.stereo.points import PointCloudBuilder

SHAPE = (120, 160)
DISTANCES = (0.5, 0.6, 0.7, 0.8, 0.9)
KW = {"cost": "census", "segment": True, "median": 5, "levels": 1}
STATS = ["band", "window", "window_px", "window_disp", "timings_ms", "valid_ratio",
         "target_range_m", "points"]  # fmt: skip


def _calibration(path: Path) -> Path:
    """Bands of the sim rig's rectified pinhole, each with its own radial distortion (so
    each band's maps differ, as a real set's do)."""
    h, w = SHAPE
    f = 0.9 * w
    K = np.array([[f, 0, w / 2 - 0.5], [0, f, h / 2 - 0.5], [0, 0, 1]], np.float64)
    T = np.array([-0.1, 0.0, 0.0])
    bands = []
    for i, (d, (lo, hi)) in enumerate(zip(DISTANCES, band_edges(DISTANCES), strict=True)):
        D = np.array([0.03 * i, 0.0, 0.0, 0.0, 0.0])
        R1, R2, P1, P2, Q, _, _ = cv2.stereoRectify(
            K, D, K, D, (w, h), np.eye(3), T.reshape(3, 1), alpha=0
        )
        bands.append(Band(d, lo, hi, K, D, K, D, np.eye(3), T, R1, R2, P1, P2, Q, 0.0, 1))
    write_calibration(path, CalibrationSet((w, h), tuple(bands)))
    return path


def _frames(cal: Path | None, **kw: object) -> FramePipeline:
    pipe = StereoPipeline(SHAPE, 64, **{**KW, **kw})  # type: ignore[arg-type]
    rig = PinholeRig(0.9 * SHAPE[1], SHAPE[1] / 2 - 0.5, SHAPE[0] / 2 - 0.5, 0.1, SHAPE)
    return FramePipeline(
        pipe, rig, calibrated=True,
        calibration=CalibrationConfig(file=str(cal or ""), median_frames=1),
        points=PointsConfig(), texture=TextureConfig(),
    )  # fmt: skip


def _colour(grey: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(np.repeat(grey[:, :, None], 3, axis=2))


def test_a_frame_is_its_stages_composed_by_hand(tmp_path: Path) -> None:
    """Each frame's result equals the depth band's rectification, a second pipeline's match
    from the same hint, the points of its disparity and the band selector's move; the
    depth band it names is the one the next frame is rectified with."""
    cal = _calibration(tmp_path / "cal.toml")
    frames = _frames(cal)
    alone = StereoPipeline(SHAPE, 64, **KW)  # type: ignore[arg-type]
    calset = read_calibration(cal)
    rect = BandRectifier(calset)
    pts = PointCloudBuilder(SHAPE, stride=2, max_depth_m=3.0, min_neighbours=3,
                            neighbour_tol_px=1.0)  # fmt: skip
    rig = SimRig(SHAPE, seed=4, depth_range_m=(0.5, 0.95))
    moves, bands, counts, seen_frames = [], [], [], []
    for i in range(10):
        f = rig.frame(i)
        hint = frames.feedback.own()
        assert hint.depth_band is not None
        res = frames.process(f.left, f.right, _colour(f.left), hint)
        assert res.hint == hint and res.stats["band"] == hint.depth_band
        bands.append(hint.depth_band)
        rl, rr = np.empty_like(f.left), np.empty_like(f.right)
        rect.rectify(f.left, f.right, hint.depth_band, rl, rr)
        assert np.array_equal(res.left, rl) and np.array_equal(res.right, rr)
        m = alone.match(rl, rr, hint=hint)
        assert np.array_equal(res.disparity.view(np.uint32), m.disparity.view(np.uint32))
        assert m.mask is alone.last_mask and m.window == alone.last_window
        assert res.mask is not None and np.array_equal(res.mask, m.mask)
        assert res.window == m.window and m.timings is alone.timings
        assert res.rig == frames.band_rigs[hint.depth_band]
        colour = np.empty((*SHAPE, 3), np.uint8)
        rect.rectify_left(_colour(f.left), hint.depth_band, colour)
        assert np.array_equal(res.colour, colour)
        r = res.rig
        assert r is not None
        n = pts.build(m.disparity, colour, r.focal_px, r.cx, r.cy, r.baseline_m)
        assert res.stats["points"] == n
        counts.append(n)
        assert np.array_equal(res.points, pts.xyz[:n]) and np.array_equal(res.colours, pts.rgb[:n])
        assert list(res.stats) == STATS
        names = ["rectify", *(x.name for x in fields(StageTimes)), "points", "total"]
        assert list(res.timings) == list(res.stats["timings_ms"]) == names
        # the target's range: the lower median disparity (a 1/16 px histogram's bin centre)
        # of the mask's nearest cluster (the target band's rule); an empty mask: none
        seen = bool(m.mask.any())
        inside = m.mask > 0 if seen else np.ones(SHAPE, bool)
        vals = np.sort(m.disparity[inside & np.isfinite(m.disparity)])
        assert res.valid_ratio == len(vals) / np.count_nonzero(inside)
        if seen:
            assert res.target_m is not None
            lo, hi, _ = alone.band.cluster(m.disparity, m.mask)
            vals = vals[(vals >= lo) & (vals < hi + 1)]
            med = vals[(len(vals) + 1) // 2 - 1]
            assert abs(r.focal_px * r.baseline_m / res.target_m - med) <= 1 / 32 + 1e-6
            assert res.stats["target_range_m"] == round(res.target_m, 3)
        else:
            assert res.target_m is None and res.stats["target_range_m"] is None
        seen_frames.append(seen)
        after = frames.feedback.own().depth_band
        if res.band_change is None:
            assert after == hint.depth_band
        else:
            moves.append(res.band_change)
            assert res.band_change["previous"] == hint.depth_band
            assert res.band_change["band"] == after != hint.depth_band
            assert res.band_change["distance_m"] == DISTANCES[after]
            assert list(res.band_change) == ["band", "previous", "distance_m", "median_depth_m"]
    assert moves, f"the depth band never moved: {bands}"
    assert min(counts) > 0, counts
    assert any(seen_frames), "the segmenter saw the target in no frame"


def test_a_recorded_hint_replaces_the_frames_before_and_a_misfit_says_why(
    tmp_path: Path,
) -> None:
    frames = _frames(_calibration(tmp_path / "cal.toml"))
    fb = frames.feedback
    assert fb.n_bands == 5 and fb.selector is not None
    own = FrameHint(None, fb.selector.band)
    assert fb.resolve(None) == (own, None)
    # a recording made before hints: the band its calibration record names
    assert fb.resolve(None, 4) == (FrameHint(None, 4), None)
    rec = {"target_band": [10, 40], "depth_band": 3}
    assert fb.resolve(rec) == (FrameHint((10, 40), 3), None)
    # no recorded depth band (the recording did not rectify): this config's own
    unrectified = {"target_band": [10, 40], "depth_band": None}
    assert fb.resolve(unrectified) == (FrameHint((10, 40), own.depth_band), None)
    for bad, why in (
        ({"target_band": [10, 40], "depth_band": 5}, "depth_band 5 of a calibration set of 5"),
        ({"target_band": [10, 80], "depth_band": 1}, "outside the range 0..63"),
        ({"target_band": "x"}, "not a frame hint"),
    ):
        hint, misfit = fb.resolve(bad)
        assert hint == own and misfit is not None and why in misfit, misfit
    # the recorded hint is what the frame computes from, also where the frames before differ
    f = SimRig(SHAPE, seed=4).frame(0)
    res = frames.process(f.left, f.right, _colour(f.left), FrameHint(None, 4))
    assert res.stats["band"] == 4 and res.rig == frames.band_rigs[4]
    # without a calibration set: no depth band, the source's rig, a recorded band ignored
    plain = _frames(None)
    assert plain.feedback.resolve(rec) == (FrameHint((10, 40), None), None)
    res = plain.process(f.left, f.right, _colour(f.left))
    assert res.rig == plain.source_rig and "band" not in res.stats and res.band_change is None
    assert res.left is f.left  # nothing to rectify with


def test_the_target_range_is_the_target_s_not_the_background_s_nor_an_empty_mask_s() -> None:
    """The demo's first frame read 4.09 m for a fish at 0.92 m: its coarse mask also covers
    the background behind the fish, and the whole mask's median was the background's. The
    range is the mask's nearest cluster's (the target band's rule); an empty mask (no target
    seen) gives no range, not the whole frame's."""
    frames = _frames(None)
    rig = frames.source_rig
    disp = np.full(SHAPE, 14.0, np.float32)  # the background, at fB / 14 = 1.03 m
    mask = np.zeros(SHAPE, np.uint8)
    mask[20:100, 10:150] = 1  # the mask: 11200 px, two thirds background
    disp[40:80, 30:120] = 60.0 + np.linspace(-0.5, 0.5, 90, dtype=np.float32)  # the target
    disp[0:10, :] = np.nan
    ratio, target_m = frames._target(disp, mask, rig)
    assert ratio == 1.0
    assert target_m is not None
    fb = rig.focal_px * rig.baseline_m
    assert abs(fb / target_m - 60.0) <= 1 / 32 + 1e-6, fb / target_m  # not 14 px
    ratio, target_m = frames._target(disp, np.zeros(SHAPE, np.uint8), rig)
    assert target_m is None  # nothing seen: no range (it read the whole frame's 14 px)
    assert ratio == np.isfinite(disp).mean()
    ratio, target_m = frames._target(disp, None, rig)  # no segmenter: the frame's median
    assert target_m is not None and abs(fb / target_m - 14.0) <= 1 / 32 + 1e-6


def test_uncalibrated_frames_make_no_metric_output() -> None:
    pipe = StereoPipeline(SHAPE, 64, **KW)  # type: ignore[arg-type]
    frames = FramePipeline(
        pipe, PinholeRig.default(SHAPE), calibrated=False, calibration=CalibrationConfig(),
        points=PointsConfig(), texture=TextureConfig(),
    )  # fmt: skip
    f = SimRig(SHAPE, seed=4).frame(0)
    res = frames.process(f.left, f.right, _colour(f.left))
    assert res.rig is None and len(res.points) == 0 and res.target_m is None
    assert res.stats["points"] == 0 and res.stats["target_range_m"] is None
    assert 0 < res.valid_ratio <= 1


@pytest.mark.parametrize("levels", [1, 2])
def test_a_steady_state_frame_allocates_nothing_large(tmp_path: Path, levels: int) -> None:
    """The runtime's path (depth bands, the U-Net, the target window, points): after the
    first frames, frames with moving windows allocate nothing that lasts, nothing large."""
    frames = _frames(_calibration(tmp_path / "cal.toml"), levels=levels)
    rig = SimRig(SHAPE, seed=2)
    pairs = [(f.left, f.right, _colour(f.left)) for f in (rig.frame(i) for i in range(6))]
    for p in pairs:
        frames.process(*p, frames.feedback.own())
    tracemalloc.start()
    base = tracemalloc.get_traced_memory()[0]
    wins = set()
    for p in pairs:
        wins.add(frames.process(*p, frames.feedback.own()).window)
    current, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert len(wins) >= 2  # the windows moved
    assert peak - base < 1024 * 1024, f"peak {peak - base} bytes traced over 6 frames"
    assert current - base < 64 * 1024
