"""The compute thread's work on one frame: rectify -> stereo -> points, and the frame's figures.

:class:`FrameCompute` owns what the compute thread uses (the pipeline, the depth-band
rectifier and selector, the texture stage, the point builder, the target-median histogram)
and the figures it keeps for health (``lat``, ``recent``, under ``stats_lock``). It tells the
runtime what it finds through a :class:`FrameReport` (a fault, a state field, a JSON message),
never through the :class:`~edge.runtime.app.Runtime` itself.

Determinism: compute is a pure function of the config, the frame and its hint (what it took
from the frames before it: the target window's band, the depth band; edge.pipeline.FrameHint,
recorded with the frame), so a replay of any recorded frames with the same config gives the
same disparity bit for bit, whichever frames around them were not recorded. Finite sources
(files, mcap, the sim with ``realtime = false``) are pulled at the pipeline's pace and lose
nothing, so a run of them is reproducible as a whole.
"""

from __future__ import annotations

import math
import statistics
import threading
import time
from collections import deque
from dataclasses import fields, replace
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from edge.camera import PinholeRig, StereoSource
from edge.core.config import Config
from edge.runtime.pool import FrameSlot
from edge.stereo.postprocess import masked_median

if TYPE_CHECKING:
    from edge.pipeline import FrameHint, StereoPipeline

# with stereo.levels >= 2, "match" is itemised in coarse_match, ranges and fine (StageTimes)
STAGES = ("rectify", "grey", "segment", "features", "match", "coarse_match", "ranges", "fine",
          "points")  # fmt: skip


class FrameReport(Protocol):
    """What the compute stage may tell the runtime (thread-safe, never waits)."""

    def publish(self, topic: str, obj: dict[str, Any], stamp_ns: int | None = None) -> None: ...

    def fault(self, key: str, message: str | None) -> None: ...

    def set_state(self, key: str, value: Any) -> None: ...

    def has_fault(self, key: str) -> bool: ...


class FrameCompute:
    """The stages of one frame after the pipeline was built (edge.runtime.compose): the
    calibration set's maps, ``[texture]`` and ``[points]`` are built here from ``cfg``."""

    def __init__(
        self, cfg: Config, source: StereoSource, pipeline: StereoPipeline, report: FrameReport
    ) -> None:
        from edge.stereo.points import PointCloudBuilder

        self.source, self.pipeline, self.report = source, pipeline, report
        H, W = source.size
        self._setup_calibration(cfg, (H, W))
        self.texture: Any = None  # [texture] (issue 17): edge.infer.texture.TextureStage
        if cfg.texture.enabled:
            from edge.infer.texture import open_texture

            t = cfg.texture
            self.texture = open_texture(t.model, t.threads, t.pattern_model)
        p = cfg.points
        self.points = PointCloudBuilder(
            (H, W),
            stride=p.stride,
            max_depth_m=p.max_depth_m,
            min_neighbours=p.min_neighbours,
            neighbour_tol_px=p.neighbour_tol_px,
        )
        # compute()'s target-median histogram (1/16 px bins over the search range)
        self._hist = np.zeros(16 * (cfg.stereo.max_disp - cfg.stereo.min_disp + 1), np.int64)
        self._no_mask = np.zeros((1, 1), np.uint8)
        self.stats_lock = threading.Lock()  # lat and recent: compute writes, health reads
        self.lat: dict[str, deque[float]] = {k: deque(maxlen=4096) for k in (*STAGES, "total")}
        self.recent: deque[tuple[float, float | None, float]] = deque(maxlen=64)

    def _setup_calibration(self, cfg: Config, shape: tuple[int, int]) -> None:
        """Depth-band rectification (edge.geometry) when ``calibration.file`` is set: all
        bands' maps are built here; the band follows the target's median depth.

        Metric output (points, ranges) needs a real calibration: the file, or a source that
        knows its own rig (the simulator; a recording made calibrated). Without one the
        runtime records disparity only, and health says ``calibrated: false``."""
        self.rectifier = self.selector = None
        self.band_rigs: list[PinholeRig] = []
        self.calibrated = bool(cfg.calibration.file) or self.source.calibrated
        if not cfg.calibration.file:
            return
        from edge.core.errors import ShapeMismatchError
        from edge.geometry.calibration import read_calibration
        from edge.geometry.rectify import BandRectifier, BandSelector

        calset = read_calibration(cfg.calibration.file)
        w, h = calset.image_size
        if (h, w) != shape:
            raise ShapeMismatchError(
                f"{cfg.calibration.file} image_size vs camera.width/height", (h, w), shape
            )
        self.calibration_set = calset
        self.rectifier = BandRectifier(calset)
        self.selector = BandSelector(
            calset, window=cfg.calibration.median_frames, margin_m=cfg.calibration.hysteresis_m
        )
        for b in calset.bands:  # the rectified pinhole of each band (P1, P2 of stereoRectify)
            f = float(b.P1[0, 0])
            base = abs(float(b.P2[0, 3]) / float(b.P2[0, 0]))
            self.band_rigs.append(PinholeRig(f, float(b.P1[0, 2]), float(b.P1[1, 2]), base, shape))
        self._rect = (np.zeros(shape, np.uint8), np.zeros(shape, np.uint8))
        self._rect_colour = np.zeros((*shape, 3), np.uint8)
        self.report.set_state("band", self.selector.band)

    def _band_of(self, slot: FrameSlot) -> int:
        """The band to rectify ``slot`` with when it has no recorded hint: the selector's,
        or, in a replay of a recording made before hints, the band whose rectified pinhole
        matches the frame's calibration record (the first such band, when bands share one)."""
        assert self.selector is not None and slot.info is not None
        cal = self.source.recorded_calibration(slot.info.index)
        if cal is not None:
            for b, rig in enumerate(self.band_rigs):
                if np.allclose(rig.K, cal.K) and math.isclose(rig.baseline_m, cal.baseline_m):
                    return b
        return self.selector.band

    def _hint(self, slot: FrameSlot) -> FrameHint:
        """What this frame takes from the frames before it: in a replay, the hint recorded
        with it (so it computes as on the vehicle, whichever frames were recorded around
        it); else, or for a recording made before hints, the frames before (the pipeline's
        target band; the selector's depth band, or the one the recorded calibration names).
        A recorded hint that does not fit this config (a ``--set``) is a fault, named once
        with the first such frame; the frames before decide."""
        from edge.pipeline import FrameHint

        assert slot.info is not None
        sel = self.selector
        own = FrameHint(self.pipeline.feedback(), None if sel is None else self._band_of(slot))
        if slot.info.hint is None:
            return own
        n = len(self.band_rigs)
        try:
            rec = FrameHint.from_json(slot.info.hint)
            self.pipeline.check_hint(rec)
            if sel is not None and rec.depth_band is not None and rec.depth_band >= n:
                raise ValueError(f"depth_band {rec.depth_band} of a calibration set of {n}")
        except ValueError as exc:
            if not self.report.has_fault("hint"):  # once: a --set that misfits, every frame
                why = f"seq {slot.info.index}: {exc}; the frames before decide"
                self.report.fault("hint", why)
            return own
        # a depth band only where this config rectifies (and the recording did)
        depth = own.depth_band if rec.depth_band is None or sel is None else rec.depth_band
        return replace(rec, depth_band=depth)

    def _restore(self, slot: FrameSlot, colour: np.ndarray, grey: np.ndarray) -> np.ndarray:
        """[texture]: restore the left image as stereo saw it (``colour`` for a colour
        camera, else ``grey``) into ``slot.restored``; returns it."""
        assert slot.info is not None
        out = self.texture(colour if slot.info.colour else grey)
        if slot.restored is None or slot.restored.shape != out.shape:
            slot.restored = np.empty_like(out)
        np.copyto(slot.restored, out)
        slot.has_restored = True
        return slot.restored

    def compute(self, slot: FrameSlot) -> None:
        """Run the stereo stages on one captured slot (in place). Pure given the slot."""
        t0 = time.perf_counter()
        pipe = self.pipeline
        left, right = slot.left, slot.right
        slot.hint = hint = self._hint(slot)  # recorded with the frame
        band = hint.depth_band
        if self.rectifier is not None and band is not None:
            left, right = self._rect
            self.rectifier.rectify(slot.left, slot.right, band, left, right)
        t_rect = time.perf_counter() - t0
        disp = pipe.process(left, right, hint=hint)
        t1 = time.perf_counter()
        np.copyto(slot.disparity, disp)
        cal = self.source.calibration if band is None else self.band_rigs[band]
        slot.has_restored = False
        if self.calibrated:  # metric points only from a real calibration
            image = slot.colour
            if band is not None and self.rectifier is not None:  # the colour, rectified alike
                image = self._rect_colour
                self.rectifier.rectify_left(slot.colour, band, image)
            if self.texture is not None:  # [texture]: the points take the restored colours
                image = self._restore(slot, image, left)
            slot.n_points = self.points.build(
                slot.disparity, image, cal.focal_px, cal.cx, cal.cy, cal.baseline_m
            )
            n = slot.n_points
            slot.xyz[:n] = self.points.xyz[:n]
            slot.rgb[:n] = self.points.rgb[:n]
        else:
            slot.n_points = 0
            if self.texture is not None:
                self._restore(slot, slot.colour, left)
        t2 = time.perf_counter()
        # every field of the pipeline's StageTimes (its levels' parts too) between the runtime's
        # own stages: a time the pipeline adds reaches the stats and the benchmark unedited
        tm = pipe.timings
        timings = {
            "rectify": t_rect,
            **{f.name: getattr(tm, f.name) for f in fields(tm)},
            "points": t2 - t1,
            "total": t2 - t0,
        }
        # the target's median disparity from a histogram: no per-frame copy of the selection
        mask = pipe.last_mask if pipe.last_mask is not None else self._no_mask
        masked = pipe.last_mask is not None and bool(mask.any())
        dm, n = masked_median(slot.disparity, mask, masked, float(pipe.min_disp), self._hist)
        denom = float(np.count_nonzero(mask)) if masked else float(slot.disparity.size)
        valid_ratio = n / denom
        target_m = None
        if self.calibrated and n and dm > 0:
            target_m = cal.focal_px * cal.baseline_m / dm
        if self.selector is not None:
            new_band = self.selector.update(target_m)
            slot.stats["band"] = band
            if new_band != band:
                b = self.calibration_set.bands[new_band]
                self.report.set_state("band", new_band)
                self.report.publish(
                    "/stereo/band",
                    {"band": new_band, "previous": band, "distance_m": b.distance_m,
                     "median_depth_m": self.selector.median_depth_m, "seq": slot.seq},
                )  # fmt: skip
        win = pipe.last_window
        H, W = pipe.shape
        window = {
            "window": "full" if win is None else "target",
            "window_px": [H, W] if win is None else [win.rows, win.cols],
            "window_disp": (
                [pipe.min_disp, pipe.max_disp - 1] if win is None else [win.d_lo, win.d_hi]
            ),
        }
        self.report.set_state("window", window["window"])
        self.report.set_state("window_px", window["window_px"])
        self.report.set_state("window_disp", window["window_disp"])
        slot.stats = {
            **slot.stats,
            **window,
            "timings_ms": {k: round(v * 1e3, 2) for k, v in timings.items()},
            "valid_ratio": round(valid_ratio, 4),
            "target_range_m": None if target_m is None else round(target_m, 3),
            "points": slot.n_points,
        }
        with self.stats_lock:
            for k, v in timings.items():
                self.lat.setdefault(k, deque(maxlen=4096)).append(v)
            self.recent.append((time.monotonic(), target_m, valid_ratio))

    def rig_of(self, slot: FrameSlot) -> PinholeRig | None:
        """The rig ``slot`` is recorded with (its depth band's); None when uncalibrated."""
        band = slot.stats.get("band")
        cal: PinholeRig | None = None
        if self.calibrated:
            cal = self.source.calibration if band is None else self.band_rigs[band]
        return cal

    def figures(self) -> tuple[list[tuple[float, float | None, float]], dict[str, Any]]:
        """The last 5 s of (time, target range, valid ratio) and each stage's last latency
        in ms (any thread)."""
        now = time.monotonic()
        with self.stats_lock:
            recent = [r for r in self.recent if now - r[0] <= 5.0]
            lat = {k: round(1e3 * v[-1], 1) if v else None for k, v in self.lat.items()}
        return recent, lat

    def median_latency_ms(self) -> dict[str, float]:
        """Each stage's median over the run, in ms (after the compute thread ended)."""
        return {k: round(1e3 * statistics.median(v), 1) for k, v in self.lat.items() if len(v)}


__all__ = ["STAGES", "FrameCompute", "FrameReport"]
