"""Issue 28, the measurement in the runtime: with ``measure.live`` the frame pipeline measures
each frame's targets (FrameResult.measurements, the same as edge.measure on the frame's
disparity and mask), over the target window only (it measures as the whole frame), with
its stereo searching the segmenter's mask grown (``target_grow``, which finds more of the
fish); off, nothing changes and nothing is measured."""

from __future__ import annotations

import dataclasses
import threading
import tracemalloc

import numpy as np
import pytest

from edge.camera import PinholeRig
from edge.core.config import CalibrationConfig, Config, MeasureConfig, PointsConfig, TextureConfig
from edge.frame import FramePipeline
from edge.measure.frame import MeasureCamera, measure_frame
from edge.pipeline import MEASURE_GROW, StereoPipeline
from edge.sim.rig import SimRig

SHAPE = (480, 640)  # the U-Net's size: smaller, its mask is on the background
KW = {"cost": "census", "segment": True, "median": 5, "levels": 2}
LIVE = MeasureConfig(live=True)


def _rig(shape: tuple[int, int] = SHAPE) -> SimRig:
    """A 0.3 m fish at 0.7-0.8 m (bench.measure's seed 1002)."""
    return SimRig(shape, seed=1002, bubbles=False, depth_range_m=(0.7, 0.8), target_length_m=0.3)


def _frames(grow: float, measure: MeasureConfig | None) -> FramePipeline:
    pipe = StereoPipeline(SHAPE, 128, target_grow=grow, **KW)  # type: ignore[arg-type]
    rig = _rig()
    h, w = SHAPE
    cam = PinholeRig(rig.focal_px, (w - 1) / 2, (h - 1) / 2, rig.baseline_m, SHAPE)
    return FramePipeline(
        pipe, cam, calibrated=True, calibration=CalibrationConfig(), points=PointsConfig(),
        texture=TextureConfig(), measure=measure,
    )  # fmt: skip


def _colour(grey: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(np.repeat(grey[:, :, None], 3, axis=2))


def _grey(img: np.ndarray) -> np.ndarray:
    return img if img.ndim == 2 else np.ascontiguousarray(img.mean(axis=2).astype(np.uint8))


FRAMES = (10, 12, 14, 16)


@pytest.fixture(scope="module")
def pairs() -> list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
    out = []
    for i in FRAMES:
        f = _rig().frame(i)
        left, right = _grey(f.left), _grey(f.right)
        out.append((left, right, _colour(left), f.mask))
    return out


def test_measure_live_is_off_by_default_and_in_the_reference() -> None:
    assert Config().measure.live is False
    from edge.runtime.compose import build_pipeline

    st = dataclasses.replace(Config().stereo, cost="census", levels=2)
    assert build_pipeline(st, SHAPE).target_grow == 0.0
    assert build_pipeline(st, SHAPE, measured=True).target_grow == MEASURE_GROW > 0


def test_a_measured_frame_carries_what_edge_measure_finds(pairs) -> None:
    """The result's measurements are measure_frame's on the frame's disparity and mask
    (the whole frame, not the window's crop), in the frame's rig; its timings name the
    step; the grown search finds more of the fish than the mask alone."""
    live, plain = _frames(MEASURE_GROW, LIVE), _frames(0.0, None)
    n_found = 0
    cover = {"grown": [], "mask": []}
    for left, right, colour, truth in pairs:
        res = live.process(left, right, colour)
        rig = res.rig
        assert rig is not None and res.mask is not None
        cam = MeasureCamera(rig.focal_px, rig.cx, rig.cy, rig.baseline_m)
        whole = measure_frame(res.disparity, res.mask, cam, LIVE)
        assert len(res.measurements) == len(whole)
        for got, want in zip(res.measurements, whole, strict=True):
            assert got.flags == want.flags and got.n_points == want.n_points
            np.testing.assert_allclose(got.ends_m, want.ends_m, rtol=1e-9, atol=1e-12)
            np.testing.assert_allclose(got.ends_px, want.ends_px, rtol=1e-9, atol=1e-9)
            assert got.length_m == pytest.approx(want.length_m, rel=1e-9)
            assert got.sigma_length_m == pytest.approx(want.sigma_length_m, rel=1e-9)
        n_found += len(whole)
        assert "measure" in res.timings and res.timings["measure"] >= 0
        assert res.stats["timings_ms"]["measure"] >= 0
        cover["grown"].append(np.isfinite(res.disparity[truth > 0]).mean())
        ref = plain.process(left, right, colour)
        assert ref.measurements == () and "measure" not in ref.timings
        cover["mask"].append(np.isfinite(ref.disparity[truth > 0]).mean())
    assert n_found >= len(FRAMES)
    # the fish's pixels with a disparity: the grown search sees nearly all of it, the mask's
    # (on the background as much as on the fish) a third
    assert np.mean(cover["grown"]) > 0.9 and np.mean(cover["mask"]) < 0.6, cover


def test_a_window_measures_as_the_whole_frame() -> None:
    """measure_frame over a window = over the frame when the disparity is NaN outside it:
    the same ends (in the frame's pixels), flags and sigmas, even for a seed mostly outside
    the window (its area is the frame's) and a window tight on the target; a target the
    frame's edge cuts is flagged over the window as over the frame."""
    small = (240, 320)
    rig = SimRig(small, seed=1002, bubbles=False, depth_range_m=(0.45, 0.55),
                 target_length_m=0.16)  # fmt: skip
    h, w = small
    cam = MeasureCamera(rig.focal_px, (w - 1) / 2, (h - 1) / 2, rig.baseline_m)
    for i in (12, 14):  # frame 14: the fish cut by the frame's edge (flagged)
        f = rig.frame(i)
        disp = np.full(small, np.nan, np.float32)
        on = f.mask > 0
        disp[on] = f.disparity[on]
        ys, xs = np.nonzero(on)
        box = (int(ys.min()), int(ys.max()) + 1, int(xs.min()), int(xs.max()) + 1)
        # a seed of the fish's middle and one mostly outside the window, larger than the
        # fish's part of the window
        seed = np.zeros(small, np.uint8)
        seed[box[0] : box[1], (box[2] + box[3]) // 2 - 8 : (box[2] + box[3]) // 2 + 8] = 1
        seed &= f.mask
        seed[max(box[0] - 60, 0) : box[0] + 2, box[2] : box[3]] = 1
        for mask in (f.mask, seed):
            whole = measure_frame(disp, mask, cam, LIVE)
            part = measure_frame(disp, mask, cam, LIVE, window=box)
            assert len(whole) == len(part) >= 1
            for a, b in zip(whole, part, strict=True):
                assert a.flags == b.flags and a.area_px == b.area_px
                np.testing.assert_allclose(b.ends_px, a.ends_px, atol=1e-9)
                np.testing.assert_allclose(b.ends_m, a.ends_m, atol=1e-12)
                assert b.sigma_length_m == pytest.approx(a.sigma_length_m, rel=1e-12)
            assert ("edge" in whole[0].flags) == (i == 14)


def test_a_measured_steady_state_frame_allocates_nothing_large(pairs) -> None:
    """The measurement works on the window's crop: after the first frames, a measured frame
    keeps nothing, and its transient peak is the window's temporaries (about 50 bytes a
    window pixel: the plane, the silhouette, its labels) and the mask's components over the
    frame (6 bytes a pixel: int32 labels), not the whole frame's 30 bytes a pixel and more."""
    frames = _frames(MEASURE_GROW, LIVE)
    for p in pairs:
        frames.process(*p[:3])
    n, peaks = 0, []
    for p in pairs:
        tracemalloc.start()
        base = tracemalloc.get_traced_memory()[0]
        res = frames.process(*p[:3])
        current, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        n += len(res.measurements)
        assert res.window is not None
        win_px = res.window.rows * res.window.cols
        assert win_px < 0.25 * SHAPE[0] * SHAPE[1]
        peaks.append(peak - base)
        frame_px = SHAPE[0] * SHAPE[1]
        assert peak - base < 64 * win_px + 8 * frame_px + 256 * 1024, (peak - base, win_px)
        assert current - base < 64 * 1024
    assert n >= len(pairs)


def test_a_kept_pipeline_built_for_the_other_setting_is_refused() -> None:
    """A fleet worker's kept pipeline must search as the config says: one built without
    the grown search does not run a measure.live config (its disparity would differ from
    the recording's), and one built with it runs it."""
    from edge.core.config import with_overrides
    from edge.core.errors import ConfigError
    from edge.runtime.compose import build_pipeline, build_runtime

    small = {"camera.width": 160, "camera.height": 120, "stereo.max_disp": 48,
             "camera.sim.realtime": False, "stereo.cost": "census", "recorder.enabled": False,
             "measure.live": True}  # fmt: skip
    cfg = with_overrides(Config(), small)
    shape = (cfg.camera.height, cfg.camera.width)
    with pytest.raises(ConfigError, match=r"measure\.live"):
        build_runtime(cfg, frames=1, pipeline=build_pipeline(cfg.stereo, shape))
    rt = build_runtime(cfg, frames=1, pipeline=build_pipeline(cfg.stereo, shape, measured=True))
    assert rt.run(threading.Event()).frames_processed == 1
