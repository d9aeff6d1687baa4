"""Frame sources behind one protocol: ``sim``, ``opencv``, ``files``, ``mcap``.

A source fills caller-owned buffers (the runtime's frame pool), so capture allocates
nothing per frame beyond what a device library does inside::

    src = open_source(cfg.camera)            # from config; or construct one directly
    src.open()
    info = src.read(left_buf, right_buf, timeout_s=1.0)   # uint8 (H, W) grey each
    # -> FrameInfo, or None when no frame came within the timeout (a live camera that stalls)
    # raises EndOfStream when a finite source (files, mcap, --frames) is exhausted, and
    # FrameError for one frame it skipped (the next read goes on with the next frame)
    info = src.read(left_buf, right_buf, 1.0, colour=rgb_buf)  # + uint8 (H, W, 3) RGB left
    src.close()                               # open() after close() is a reopen

The grey buffers are what stereo matches; a colour source derives them from its colour image
(cv2.cvtColor), so matching never depends on whether ``colour`` was asked for. ``colour``
holds the left image in RGB: the camera's colour where the source has it
(``FrameInfo.colour`` True), else the grey in all three channels, so points can always be
coloured from it.

``live`` sources (a real camera, the sim paced in real time) deliver at their own rate and the
runtime drops the oldest queued frame when compute falls behind; finite sources are pulled at
the pipeline's pace and lose nothing. ``calibration`` is the rectified rig's pinhole model
(the sim's ideal one, a recording's, or from config) used for points.

:class:`StereoSource` is everything the runtime reads of a source: no member is probed for
(``getattr``). :class:`SourceDefaults` holds the defaults of the optional ones (a source with
no device to lose, no recording behind it, pulled rather than waited for); every source
class derives from it and sets what it knows better.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np

from edge.core.config import SimConfig
from edge.core.errors import EdgeError

if TYPE_CHECKING:
    from edge.log.records import CalibrationRecord

_SIM_BASELINE_M = SimConfig().baseline_m  # an uncalibrated rig's: the simulated rig's


class SourceError(EdgeError):
    """A frame source failed (device gone, unreadable file) or cannot be opened."""

    def __init__(self, source: str, reason: str) -> None:
        self.source = source
        self.reason = reason
        super().__init__(f"{source}: {reason}")


class FrameError(SourceError):
    """One frame could not be delivered (an unreadable image, a pair of the wrong size) but
    the source goes on: the next ``read`` returns the next frame. The runtime skips the
    frame as a counted fault (health ``frames_skipped``, the run summary)."""


class EndOfStream(Exception):
    """A finite source has no more frames (not an error)."""


@dataclass(frozen=True, slots=True)
class PinholeRig:
    """Rectified stereo rig: focal length and principal point (px), baseline (m), size (H, W)."""

    focal_px: float
    cx: float
    cy: float
    baseline_m: float
    size: tuple[int, int]

    @property
    def K(self) -> np.ndarray:
        return np.array(
            [[self.focal_px, 0, self.cx], [0, self.focal_px, self.cy], [0, 0, 1]], np.float64
        )

    @classmethod
    def default(cls, size: tuple[int, int], baseline_m: float = _SIM_BASELINE_M) -> PinholeRig:
        h, w = size
        return cls(0.9 * w, (w - 1) / 2, (h - 1) / 2, baseline_m, (h, w))


@dataclass(frozen=True, slots=True)
class FrameInfo:
    """What a source says about the frame it just delivered.

    stamp_ns: capture time (ns, the source's clock: wall time for live sources, the
    recorded stamp for replays); index: the source's own frame number (sim: the rig's frame
    index, mcap: the recorded seq); target_depth_m: known GT target depth (sim only), else None;
    colour: the left image has colour (an RGB camera, colour PNGs, an rgb8 recording), so the
    ``colour`` buffer holds more than the grey (the recorder keeps it as rgb8, else mono8).
    """

    stamp_ns: int
    index: int
    target_depth_m: float | None = None
    colour: bool = False
    # a replay: the frame's recorded hint (the /stereo/hint JSON object, edge.pipeline.
    # FrameHint), what its computation took from frames before it; None: the runtime's own
    hint: Mapping[str, Any] | None = None


@runtime_checkable
class StereoSource(Protocol):
    """What the runtime (capture, compute, health) and ``doctor`` read of a frame source.

    ``calibrated``: is ``calibration`` real (metric output), or a placeholder pinhole?
    ``stall_s``: a live source whose ``read`` delivers nothing for this long has stalled (a
    ``camera`` fault in health; ``inf``: a source that is pulled never stalls).
    ``unpaired``: frames dropped because the two cameras' stamps were too far apart (doctor).
    ``counters()``: the device's own counters for health (``camera_<key>``: a live camera's
    ``losses`` and ``reopens``), empty for a source with no device to lose.
    ``recorded_calibration(index)``: the calibration record the frame of recorded seq
    ``index`` was computed with (a replay; with depth bands it names the band), else None.
    """

    name: str
    live: bool
    size: tuple[int, int]
    calibration: PinholeRig
    calibrated: bool
    stall_s: float
    unpaired: int

    def open(self) -> None: ...

    def read(
        self,
        left: np.ndarray,
        right: np.ndarray,
        timeout_s: float,
        colour: np.ndarray | None = None,
    ) -> FrameInfo | None: ...

    def close(self) -> None: ...

    def counters(self) -> dict[str, int]: ...

    def recorded_calibration(self, index: int) -> CalibrationRecord | None: ...


class SourceDefaults:
    """The defaults of :class:`StereoSource`'s optional members (see there); a source class
    derives from it and overrides what it knows (``calibrated``, ``stall_s``, ...)."""

    calibrated: bool = False
    stall_s: float = math.inf
    unpaired: int = 0

    def counters(self) -> dict[str, int]:
        return {}

    def recorded_calibration(self, index: int) -> CalibrationRecord | None:
        return None


def check_buffers(
    size: tuple[int, int], left: np.ndarray, right: np.ndarray, colour: np.ndarray | None = None
) -> None:
    for b in (left, right):
        if b.shape != size or b.dtype != np.uint8:
            raise ValueError(f"buffers must be uint8 {size}, got {b.dtype} {b.shape}")
    if colour is not None and (colour.shape != (*size, 3) or colour.dtype != np.uint8):
        raise ValueError(
            f"colour buffer must be uint8 {(*size, 3)}, got {colour.dtype} {colour.shape}"
        )


def grey_to_colour(grey: np.ndarray, colour: np.ndarray | None) -> None:
    """A mono source's colour image: ``grey`` (H, W) into all three channels of ``colour``."""
    if colour is not None:
        colour[...] = grey[:, :, None]


__all__ = [
    "EndOfStream",
    "FrameError",
    "FrameInfo",
    "PinholeRig",
    "SourceDefaults",
    "SourceError",
    "StereoSource",
    "check_buffers",
    "grey_to_colour",
]
