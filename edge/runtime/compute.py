"""The compute thread's work on one frame: the frame pipeline's result into the slot, published.

:class:`FrameCompute` owns what the compute thread uses (the frame pipeline, edge.frame
``FramePipeline``: rectification, stereo, texture, points and the frame's feedback) and
the figures it keeps for health (``lat``, ``recent``, under ``stats_lock``). It tells the
runtime what it finds through a :class:`FrameReport` (a fault, a state field, a JSON message),
never through the :class:`~edge.runtime.app.Runtime` itself.

Determinism: compute is a pure function of the config, the frame and its hint (what it took
from the frames before it: the target window's band, the depth band; edge.pipeline.FrameHint,
recorded with the frame; edge.frame ``FrameFeedback``), so a replay of any recorded frames
with the same config gives the same disparity bit for bit, whichever frames around them were
not recorded. Finite sources (files, mcap, the sim with ``realtime = false``) are pulled at
the pipeline's pace and lose nothing, so a run of them is reproducible as a whole.
"""

from __future__ import annotations

import statistics
import threading
import time
from collections import deque
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from edge.camera import PinholeRig, StereoSource
from edge.core.config import Config
from edge.frame import FramePipeline, FrameResult
from edge.runtime.pool import FrameSlot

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
    """The frame's stages after the pipeline was built (edge.runtime.compose): the frame
    pipeline over it (``stage``) is built here from ``cfg`` (``[calibration]``, ``[texture]``,
    ``[points]``).

    Metric output (points, ranges) needs a real calibration: the file, or a source that
    knows its own rig (the simulator; a recording made calibrated). Without one the runtime
    records disparity only, and health says ``calibrated: false``."""

    def __init__(
        self, cfg: Config, source: StereoSource, pipeline: StereoPipeline, report: FrameReport
    ) -> None:
        self.source, self.pipeline, self.report = source, pipeline, report
        self.calibrated = bool(cfg.calibration.file) or self.source.calibrated
        self.stage = FramePipeline(
            pipeline, source.calibration, calibrated=self.calibrated,
            calibration=cfg.calibration, points=cfg.points, texture=cfg.texture,
            measure=cfg.measure,
        )  # fmt: skip
        self.points = self.stage.points  # [points]: the slots hold as many as it does
        if self.stage.feedback.selector is not None:
            self.report.set_state("band", self.stage.feedback.selector.band)
        self.stats_lock = threading.Lock()  # lat and recent: compute writes, health reads
        self.lat: dict[str, deque[float]] = {k: deque(maxlen=4096) for k in (*STAGES, "total")}
        self.recent: deque[tuple[float, float | None, float]] = deque(maxlen=64)

    def _band_of(self, slot: FrameSlot) -> int | None:
        """The depth band a frame without a recorded hint names, in a replay of a recording
        made before hints: the band whose rectified pinhole matches the frame's calibration
        record (the first such band, when bands share one); None: the selector decides."""
        if self.stage.feedback.selector is None:
            return None
        assert slot.info is not None
        return self.stage.band_of(self.source.recorded_calibration(slot.info.index))

    def _hint(self, slot: FrameSlot) -> FrameHint:
        """What this frame takes from the frames before it: in a replay, the hint recorded
        with it (so it computes as on the vehicle, whichever frames were recorded around
        it); else, or for a recording made before hints, the frames before (the pipeline's
        target band; the selector's depth band, or the one the recorded calibration names).
        A recorded hint that does not fit this config (a ``--set``) is a fault, named once
        with the first such frame; the frames before decide."""
        assert slot.info is not None
        hint, misfit = self.stage.feedback.resolve(slot.info.hint, self._band_of(slot))
        if misfit is not None and not self.report.has_fault("hint"):  # once, not every frame
            self.report.fault("hint", f"seq {slot.info.index}: {misfit}; the frames before decide")
        return hint

    def compute(self, slot: FrameSlot) -> None:
        """Run the frame's stages on one captured slot (in place). Pure given the slot."""
        assert slot.info is not None
        slot.hint = hint = self._hint(slot)  # recorded with the frame
        res = self.stage.process(slot.left, slot.right, slot.colour, hint,
                                 has_colour=slot.info.colour)  # fmt: skip
        self._keep(res, slot)
        for key in ("window", "window_px", "window_disp"):
            self.report.set_state(key, res.stats[key])
        if res.band_change is not None:
            self.report.set_state("band", res.band_change["band"])
            self.report.publish("/stereo/band", {**res.band_change, "seq": slot.seq})
        with self.stats_lock:
            for k, v in res.timings.items():
                self.lat.setdefault(k, deque(maxlen=4096)).append(v)
            self.recent.append((time.monotonic(), res.target_m, res.valid_ratio))

    @staticmethod
    def _keep(res: FrameResult, slot: FrameSlot) -> None:
        """Copy what the slot carries on (to the recorder) out of the frame pipeline's
        buffers: the disparity, the points, the restored image, the frame's stats."""
        np.copyto(slot.disparity, res.disparity)
        slot.n_points = n = len(res.points)
        slot.xyz[:n] = res.points
        slot.rgb[:n] = res.colours
        slot.has_restored = res.restored is not None
        if res.restored is not None:  # the slot's buffer, from its first restored frame on
            if slot.restored is None or slot.restored.shape != res.restored.shape:
                slot.restored = np.empty_like(res.restored)
            np.copyto(slot.restored, res.restored)
        slot.stats = res.stats
        slot.measurements = res.measurements  # small objects of their own, not buffers

    def rig_of(self, slot: FrameSlot) -> PinholeRig | None:
        """The rig ``slot`` is recorded with (its depth band's); None when uncalibrated."""
        return self.stage.rig(slot.stats.get("band"))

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
