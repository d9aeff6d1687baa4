"""One raw stereo pair in, one :class:`FrameResult` out: the whole frame, rectification to points.

    frames = FramePipeline(pipe, source.calibration, calibrated=True, calibration=cfg.calibration,
                           points=cfg.points, texture=cfg.texture)    # everything allocated here
    res = frames.process(left, right, colour, hint)    # a FrameResult; its arrays: until the next

Stages: rectify with the depth band's maps (``[calibration] file``: edge.geometry; the pair,
and the left colour image alike) -> :meth:`StereoPipeline.match` (edge.pipeline: disparity,
target mask, window, stage timings) [-> texture recovery (``[texture]``: edge.infer.texture,
the left image as stereo saw it)] -> points (``[points]``: edge.stereo.points, coloured from
the restored image when there is one; metric output only from a real calibration) -> the
target's median disparity (its range) -> the depth band for the frames after [-> the
targets' measurement (``[measure] live``: edge.measure over the target window)].

Feedback: what a frame takes from the frames before it, the target band (the window's
disparities, measured by the pipeline in its frame) and the depth band (the calibration
set's :class:`~edge.geometry.rectify.BandSelector`, fed the target's range), is one
:class:`FrameFeedback`: it names both in the frame's :class:`~edge.pipeline.FrameHint`
(recorded with the frame) and takes a recorded hint instead, so a frame, or any subset of a
recording, is a pure function of the config, the frame and its hint.

Memory: every buffer (rectified images, points, histogram) is allocated here, once; a
frame allocates its small result objects only. No I/O, no clock but ``perf_counter`` for
the stage timings, no threads: the runtime (edge.runtime.compute) copies a result into its
frame slot and publishes what it says.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from edge.camera import PinholeRig
from edge.core.config import CalibrationConfig, MeasureConfig, PointsConfig, TextureConfig
from edge.pipeline import FrameHint, StereoPipeline
from edge.stereo.points import PointCloudBuilder
from edge.stereo.postprocess import masked_median, masked_median_in

if TYPE_CHECKING:
    from edge.geometry.calibration import CalibrationSet
    from edge.geometry.rectify import BandRectifier, BandSelector
    from edge.measure.frame import FrameMeasurement
    from edge.stereo.window import Window


class FrameFeedback:
    """The frame's two feedback loops in one place: the target band (``pipeline.band``, the
    :class:`~edge.stereo.window.TargetBand` the pipeline measures in each windowed frame) and
    the depth band (``selector``; None without a calibration set), fed the frame's target
    range by :meth:`update`. :meth:`resolve` gives the hint a frame computes from."""

    def __init__(self, pipeline: StereoPipeline, selector: BandSelector | None) -> None:
        self.pipeline, self.selector = pipeline, selector
        self.n_bands = 0 if selector is None else len(selector.calibration.bands)

    def own(self, depth_band: int | None = None) -> FrameHint:
        """The frames before: the pipeline's target band, the selector's depth band (or
        ``depth_band`` when given: the one a frame's recorded calibration names)."""
        sel = self.selector
        depth = None if sel is None else (sel.band if depth_band is None else depth_band)
        return FrameHint(self.pipeline.feedback(), depth)

    def resolve(
        self, recorded: Mapping[str, Any] | None, depth_band: int | None = None
    ) -> tuple[FrameHint, str | None]:
        """The hint a frame computes from, and why its recorded one was not taken (None: it
        was, or there was none). ``recorded``: the frame's recorded ``/stereo/hint`` (a
        replay), else None: :meth:`own`; a recorded hint that does not fit this config (a
        ``--set``) gives way to :meth:`own`. A recorded depth band is taken only where this
        config rectifies (and the recording did)."""
        own = self.own(depth_band)
        if recorded is None:
            return own, None
        n, sel = self.n_bands, self.selector
        try:
            rec = FrameHint.from_json(recorded)
            self.pipeline.check_hint(rec)
            if sel is not None and rec.depth_band is not None and rec.depth_band >= n:
                raise ValueError(f"depth_band {rec.depth_band} of a calibration set of {n}")
        except ValueError as exc:
            return own, str(exc)
        depth = own.depth_band if rec.depth_band is None or sel is None else rec.depth_band
        return replace(rec, depth_band=depth), None

    def update(self, target_m: float | None) -> int | None:
        """After a frame: its target's range (m; None: no target) -> the depth band for the
        frames after (None without a calibration set)."""
        return None if self.selector is None else self.selector.update(target_m)


@dataclass(frozen=True, slots=True)
class FrameResult:
    """One frame, as :meth:`FramePipeline.process` made it. The arrays are the pipeline's
    buffers, valid until its next frame (copy what you keep).

    ``hint``: what the frame took from the frames before (record it with the frame);
    ``left``, ``right``: uint8 (H, W) the pair as matched (rectified with ``hint.depth_band``,
    or as given); ``colour``: uint8 (H, W, 3) the left colour image, rectified alike;
    ``disparity``: float32 (H, W), NaN invalid; ``mask``: uint8 (H, W) the target's (None:
    no segmentation); ``window``: the target's (None: the whole frame at the full range);
    ``rig``: the rectified rig of the metric output (None: uncalibrated); ``points`` float32
    (N, 3) m and ``colours`` uint8 (N, 3) RGB; ``restored``: ``[texture]``'s left image (the
    colour's shape for a colour camera, else the grey's; None without texture recovery);
    ``timings``: seconds per stage (``rectify``, every :class:`~edge.pipeline.StageTimes`
    field, ``points``: points and texture, ``total``); ``valid_ratio`` and ``target_m``: the
    share of valid disparities (over the target's mask when it has one) and the target's
    range (m; None: none, or uncalibrated); ``stats``: the frame's figures as JSON (``band``
    with a calibration set, ``window``, ``window_px``, ``window_disp``, ``timings_ms``,
    ``valid_ratio``, ``target_range_m``, ``points``); ``band_change``: the /stereo/band
    message (without its ``seq``) when the depth band moves after this frame, else None.
    ``measurements``: with ``measure.live``, the targets measured in this frame
    (edge.measure.measure_frame on the disparity and the target mask, in the rectified rig;
    the largest first: its target id in /stereo/measurement is its place + 1); else, or
    uncalibrated, or without a mask, empty."""

    hint: FrameHint
    left: np.ndarray
    right: np.ndarray
    colour: np.ndarray
    disparity: np.ndarray
    mask: np.ndarray | None
    window: Window | None
    rig: PinholeRig | None
    points: np.ndarray
    colours: np.ndarray
    restored: np.ndarray | None
    timings: dict[str, float]
    valid_ratio: float
    target_m: float | None
    stats: dict[str, Any]
    band_change: dict[str, Any] | None
    measurements: tuple[FrameMeasurement, ...] = ()


class FramePipeline:
    """The frame's stages over ``pipeline`` (edge.pipeline, built from ``[stereo]``) for frames
    of the pipeline's shape; ``rig``: the source's rectified rig (used without a calibration
    set); ``calibrated``: is there a real calibration (metric output: points, ranges; True
    with ``calibration.file``). ``[calibration]``: the depth bands' maps and selector (every
    band's maps built here); ``[points]``, ``[texture]``: their stages; ``[measure]``: with
    ``live``, each frame's targets measured (``FrameResult.measurements``; build the
    pipeline with ``target_grow``: edge.runtime.compose ``build_pipeline(measured=True)``)."""

    def __init__(
        self,
        pipeline: StereoPipeline,
        rig: PinholeRig,
        *,
        calibrated: bool,
        calibration: CalibrationConfig,
        points: PointsConfig,
        texture: TextureConfig,
        measure: MeasureConfig | None = None,
    ) -> None:
        self.pipeline, self.source_rig, self.calibrated = pipeline, rig, calibrated
        self.measure = measure if measure is not None and measure.live else None
        H, W = pipeline.shape
        shape = (H, W)
        self.rectifier: BandRectifier | None = None
        self.calibration_set: CalibrationSet | None = None
        self.band_rigs: list[PinholeRig] = []  # each band's rectified pinhole
        selector = self._setup_calibration(calibration, shape)
        self.feedback = FrameFeedback(pipeline, selector)
        self.texture: Any = None  # [texture] (issue 17): edge.infer.texture.TextureStage
        if texture.enabled:
            from edge.infer.texture import open_texture

            self.texture = open_texture(texture.model, texture.threads, texture.pattern_model)
        self.points = PointCloudBuilder(
            shape,
            stride=points.stride,
            max_depth_m=points.max_depth_m,
            min_neighbours=points.min_neighbours,
            neighbour_tol_px=points.neighbour_tol_px,
        )
        # the target-median histogram (1/16 px bins over the search range)
        self._hist = np.zeros(16 * (pipeline.max_disp - pipeline.min_disp + 1), np.int64)
        self._no_mask = np.zeros((1, 1), np.uint8)

    def _setup_calibration(
        self, cal: CalibrationConfig, shape: tuple[int, int]
    ) -> BandSelector | None:
        """Depth-band rectification (edge.geometry) when ``cal.file`` is set: all bands'
        maps are built here; the band follows the target's median depth (the selector)."""
        if not cal.file:
            return None
        from edge.core.errors import ShapeMismatchError
        from edge.geometry.calibration import read_calibration
        from edge.geometry.rectify import BandRectifier, BandSelector

        calset = read_calibration(cal.file)
        w, h = calset.image_size
        if (h, w) != shape:
            raise ShapeMismatchError(f"{cal.file} image_size vs camera.width/height", (h, w), shape)
        self.calibration_set = calset
        self.rectifier = BandRectifier(calset)
        for b in calset.bands:  # the rectified pinhole of each band (P1, P2 of stereoRectify)
            f = float(b.P1[0, 0])
            base = abs(float(b.P2[0, 3]) / float(b.P2[0, 0]))
            self.band_rigs.append(PinholeRig(f, float(b.P1[0, 2]), float(b.P1[1, 2]), base, shape))
        self._rect = (np.zeros(shape, np.uint8), np.zeros(shape, np.uint8))
        self._rect_colour = np.zeros((*shape, 3), np.uint8)
        return BandSelector(calset, window=cal.median_frames, margin_m=cal.hysteresis_m)

    def band_of(self, cal: Any) -> int | None:
        """The depth band whose rectified pinhole is ``cal``'s (a recorded calibration
        record: ``K``, ``baseline_m``; the first such band when bands share one), or None
        (no record, or no band matches)."""
        if cal is not None:
            for b, rig in enumerate(self.band_rigs):
                if np.allclose(rig.K, cal.K) and math.isclose(rig.baseline_m, cal.baseline_m):
                    return b
        return None

    def rig(self, depth_band: int | None) -> PinholeRig | None:
        """The rig of a frame rectified with ``depth_band`` (None: not rectified, the
        source's); None when uncalibrated."""
        if not self.calibrated:
            return None
        return self.source_rig if depth_band is None else self.band_rigs[depth_band]

    def process(
        self,
        left: np.ndarray,
        right: np.ndarray,
        colour: np.ndarray,
        hint: FrameHint | None = None,
        *,
        has_colour: bool = False,
    ) -> FrameResult:
        """Raw uint8 (H, W) grey pair and the left uint8 (H, W, 3) RGB image (the grey in
        each channel from a mono camera: ``has_colour`` False) -> the frame's result.
        ``hint``: from :meth:`FrameFeedback.resolve` (None: the frames before decide)."""
        t0 = time.perf_counter()
        hint = self.feedback.own() if hint is None else hint
        band = hint.depth_band
        rect = self.rectifier if band is not None else None
        if rect is not None:
            assert band is not None
            rect.rectify(left, right, band, *self._rect)
            left, right = self._rect
        t_rect = time.perf_counter() - t0
        m = self.pipeline.match(left, right, hint=hint)
        t1 = time.perf_counter()
        rig = self.source_rig if band is None else self.band_rigs[band]
        if rect is not None and self.calibrated:  # the colour, rectified alike
            assert band is not None
            rect.rectify_left(colour, band, self._rect_colour)
            colour = self._rect_colour
        restored = None
        if self.texture is not None:  # [texture]: the left image as stereo saw it
            restored = self.texture(colour if has_colour else left)
        n = 0
        if self.calibrated:  # metric points only from a real calibration
            image = colour if restored is None else restored  # the restored colours
            n = self.points.build(m.disparity, image, rig.focal_px, rig.cx, rig.cy, rig.baseline_m)
        t2 = time.perf_counter()
        found: tuple[FrameMeasurement, ...] = ()
        if self.measure is not None:
            found = self._measure(m.disparity, m.mask, m.window, rig, band)
        t3 = time.perf_counter() if self.measure is not None else t2
        # every field of the pipeline's StageTimes (its levels' parts too) between the frame's
        # own stages: a time the pipeline adds reaches the stats and the benchmark unedited
        tm = m.timings
        timings = {
            "rectify": t_rect,
            **{f.name: getattr(tm, f.name) for f in fields(tm)},
            "points": t2 - t1,
            **({"measure": t3 - t2} if self.measure is not None else {}),
            "total": t3 - t0,
        }
        valid_ratio, target_m = self._target(m.disparity, m.mask, rig)
        stats: dict[str, Any] = {}
        change = None
        if self.feedback.selector is not None:
            stats["band"] = band
            change = self._band_change(band, self.feedback.update(target_m))
        stats.update(self._window(m.window))
        stats["timings_ms"] = {k: round(v * 1e3, 2) for k, v in timings.items()}
        stats["valid_ratio"] = round(valid_ratio, 4)
        stats["target_range_m"] = None if target_m is None else round(target_m, 3)
        stats["points"] = n
        return FrameResult(
            hint, left, right, colour, m.disparity, m.mask, m.window,
            rig if self.calibrated else None, self.points.xyz[:n], self.points.rgb[:n],
            restored, timings, valid_ratio, target_m, stats, change, found,
        )  # fmt: skip

    def _measure(
        self,
        disp: np.ndarray,
        mask: np.ndarray | None,
        win: Window | None,
        rig: PinholeRig,
        band: int | None,
    ) -> tuple[FrameMeasurement, ...]:
        """``[measure]``'s targets of the frame (none uncalibrated or without a mask), in
        the frame's rectified rig; the band's reprojection error is the calibration's sigma.
        Only the window's pixels (the disparity is NaN outside it): the whole frame's
        measurement at the window's cost (edge.measure ``measure_frame(window=...)``)."""
        if mask is None or not self.calibrated or self.measure is None:
            return ()
        from edge.measure.frame import MeasureCamera, measure_frame

        cal = self.calibration_set
        sigma_cal = 0.0 if cal is None or band is None else cal.bands[band].reprojection_error_px
        cam = MeasureCamera(rig.focal_px, rig.cx, rig.cy, rig.baseline_m, float(sigma_cal))
        box = None if win is None else (win.y0, win.y1, win.x0, win.x1)
        return tuple(measure_frame(disp, mask, cam, self.measure, window=box))

    def _target(
        self, disp: np.ndarray, mask: np.ndarray | None, rig: PinholeRig
    ) -> tuple[float, float | None]:
        """(valid ratio, target range in m or None) from the target's median disparity, by
        a histogram: no per-frame copy of the selection.

        With a segmenter (``mask`` not None) the target is the mask's nearest cluster of
        disparities (the target band's rule, :meth:`TargetBand.cluster`): the coarse mask
        also covers the background behind the target (the demo's first frame, before the
        band narrows the search to the target, read the background's 4.09 m for a target
        at 0.92 m), and a frame whose mask is empty has no target, so no range (it read
        the whole frame's median). Without a segmenter the whole frame is the target."""
        use = mask if mask is not None else self._no_mask
        masked = mask is not None and bool(use.any())
        dm, n = masked_median(disp, use, masked, float(self.pipeline.min_disp), self._hist)
        denom = float(np.count_nonzero(use)) if masked else float(disp.size)
        ratio = n / denom
        if mask is not None:
            if not masked:
                return ratio, None  # the segmenter saw no target
            lo, hi, n_cluster = self.pipeline.band.cluster(disp, mask)
            if n_cluster == 0:
                return ratio, None
            dm, n = masked_median_in(disp, mask, lo, hi, self._hist)
        target_m = None
        if self.calibrated and n and dm > 0:
            target_m = rig.focal_px * rig.baseline_m / dm
        return ratio, target_m

    def _band_change(self, band: int | None, new_band: int | None) -> dict[str, Any] | None:
        """The /stereo/band message (but its seq) when the depth band moves, else None."""
        sel, calset = self.feedback.selector, self.calibration_set
        if new_band is None or new_band == band or sel is None or calset is None:
            return None
        b = calset.bands[new_band]
        return {"band": new_band, "previous": band, "distance_m": b.distance_m,
                "median_depth_m": sel.median_depth_m}  # fmt: skip

    def _window(self, win: Window | None) -> dict[str, Any]:
        """The frame's window fields (its stats and the runtime's health)."""
        pipe = self.pipeline
        H, W = pipe.shape
        return {
            "window": "full" if win is None else "target",
            "window_px": [H, W] if win is None else [win.rows, win.cols],
            "window_disp": (
                [pipe.min_disp, pipe.max_disp - 1] if win is None else [win.d_lo, win.d_hi]
            ),
        }


__all__ = ["FrameFeedback", "FramePipeline", "FrameResult"]
