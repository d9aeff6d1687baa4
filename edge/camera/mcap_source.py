"""Frames of a recording as a source: the raw stereo pairs of an auv-edge MCAP file.

Not live (pulled at the pipeline's pace, nothing dropped), so a replay sees every recorded
frame in order, with its recorded seq and stamp. The recorded calibration is the rig's. The
recorded disparity of each frame is kept for the last frame read (``recorded_disparity``),
so a replay can check that it reproduces it. A frame's recorded hint (``/stereo/hint``: what
its computation took from the frames before) comes with it in ``FrameInfo.hint``, so a
replay computes it as the vehicle did, whichever frames were recorded around it.

A ``window=(first_ns, last_ns)`` reads only the frames stamped in that closed interval (one
range of a fleet job, edge.fleet); size and calibration still come from the recording's
first frame, as in a replay of the whole of it.

A colour recording (its left image rgb8, or a colour PNG) gives the left grey by the same
cv2.cvtColor the camera's grey came from (RGB2GRAY of the recorded RGB equals BGR2GRAY of
the camera's BGR, bit for bit), so its replay matches on the same pixels; the recorded
colour goes to ``colour``. A mono recording is mono (``colour`` gets the grey).
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from edge.camera import (
    EndOfStream,
    FrameInfo,
    PinholeRig,
    SourceDefaults,
    SourceError,
    check_buffers,
    grey_to_colour,
)
from edge.core.errors import ShapeMismatchError

if TYPE_CHECKING:
    from edge.log.records import CalibrationRecord


class McapSource(SourceDefaults):
    name = "mcap"
    live = False

    def __init__(
        self,
        path: str | Path | list[Path],
        size: tuple[int, int] | None = None,
        *,
        frames: int | None = None,
        stream: bool = False,
        window: tuple[int, int] | None = None,
    ) -> None:
        from edge.log.reader import open_recording
        from edge.log.schemas import (
            DISPARITY,
            LEFT_CALIBRATION,
            LEFT_IMAGE,
            RIGHT_IMAGE,
            STEREO_HINT,
        )

        self.path = Path(path[0]) if isinstance(path, list) else Path(path)
        self.recording = open_recording(path, stream=stream)  # FormatError if not ours
        self._topics = {LEFT_IMAGE, RIGHT_IMAGE, DISPARITY, LEFT_CALIBRATION, STEREO_HINT}
        first = next(iter(self.recording.frames({LEFT_IMAGE, LEFT_CALIBRATION})), None)
        if first is None or first.left is None:
            raise SourceError(f"mcap:{self.path}", "the recording holds no stereo frames")
        h, w = first.left.shape[:2]
        if size is not None and tuple(size) != (h, w):
            raise ShapeMismatchError(
                f"{self.path} frames vs camera.width/height", (h, w), tuple(size)
            )
        self.size = (h, w)
        cal = first.calibration
        self.calibrated = cal is not None  # recorded uncalibrated: no calibration topic
        if cal is not None:
            K = cal.K
            self.calibration = PinholeRig(
                float(K[0, 0]), float(K[0, 2]), float(K[1, 2]), float(cal.baseline_m), (h, w)
            )
        else:
            self.calibration = PinholeRig.default((h, w))
        self.frames = frames
        self.window = window
        # per recorded seq: its disparity and its calibration record (the rectified rig the
        # frame was matched with: with depth bands, which band), for the replay's checks
        self._recorded: OrderedDict[int, tuple[np.ndarray | None, CalibrationRecord | None]] = (
            OrderedDict()
        )
        self._it: Iterator[Any] | None = None
        self._n = 0

    def open(self) -> None:
        self._it = iter(self.recording.frames(self._topics, self.window))
        self._n = 0

    def read(
        self,
        left: np.ndarray,
        right: np.ndarray,
        timeout_s: float,
        colour: np.ndarray | None = None,
    ) -> FrameInfo | None:
        check_buffers(self.size, left, right, colour)
        if self._it is None:
            raise SourceError(f"mcap:{self.path}", "read before open")
        if self.frames is not None and self._n >= self.frames:
            raise EndOfStream
        for f in self._it:
            if f.left is None or f.right is None:
                continue
            for name, img, out in (("left", f.left, left), ("right", f.right, right)):
                if img.shape[:2] != self.size:
                    raise ShapeMismatchError(
                        f"{self.path} seq {f.seq} {name}", img.shape, self.size
                    )
                if img.ndim == 3:
                    import cv2

                    cv2.cvtColor(np.ascontiguousarray(img), cv2.COLOR_RGB2GRAY, dst=out)
                else:
                    out[...] = img
            has_colour = f.left.ndim == 3
            if colour is not None:
                if has_colour:
                    colour[...] = f.left
                else:
                    grey_to_colour(left, colour)
            self._recorded[f.seq] = (f.disparity, f.calibration)
            while len(self._recorded) > 64:  # more than the queues can hold
                self._recorded.popitem(last=False)
            self._n += 1
            return FrameInfo(f.stamp_ns, f.seq, colour=has_colour, hint=f.hint)
        raise EndOfStream

    def recorded_disparity(self, index: int) -> np.ndarray | None:
        """The recorded disparity of the frame with recorded seq ``index`` (None if absent)."""
        return self._recorded.get(index, (None, None))[0]

    def recorded_calibration(self, index: int) -> CalibrationRecord | None:
        """The recorded CalibrationRecord of the frame with recorded seq ``index`` (None if
        absent): with depth bands it names the band the frame was rectified with, which a
        replay cannot re-derive when the vehicle computed frames it did not record."""
        return self._recorded.get(index, (None, None))[1]

    def close(self) -> None:
        self._it = None


__all__ = ["McapSource"]
