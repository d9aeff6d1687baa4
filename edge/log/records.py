"""What the Recorder takes and the reader gives back (plain arrays, no protobuf)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from edge.log.schemas import LEFT_FRAME_ID, RIGHT_FRAME_ID


@dataclass(frozen=True, slots=True)
class CalibrationRecord:
    """Rectified pinhole calibration of the stereo pair.

    ``K``: (3, 3) float64 intrinsics of the rectified left camera in pixels (the right camera
    shares it after rectification); ``width``/``height`` in pixels; ``baseline_m`` > 0 in metres.
    """

    K: NDArray[np.float64]
    width: int
    height: int
    baseline_m: float
    frame_id: str = LEFT_FRAME_ID
    right_frame_id: str = RIGHT_FRAME_ID

    def __post_init__(self) -> None:
        if np.shape(self.K) != (3, 3):
            raise ValueError(f"K must be 3x3, got shape {np.shape(self.K)}")
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"image size must be positive, got {self.width}x{self.height}")
        if not self.baseline_m > 0:
            raise ValueError(f"baseline_m must be > 0, got {self.baseline_m}")


@dataclass(frozen=True, slots=True)
class TransformRecord:
    """One rigid transform for /tf: the child frame in the parent; metres, unit quaternion."""

    parent_frame_id: str
    child_frame_id: str
    translation_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rotation_xyzw: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)


@dataclass(frozen=True, slots=True)
class FrameRecord:
    """One stereo frame to record. Every array is written as it is (the Recorder never keeps it).

    ``left``/``right``: uint8 (H, W) grey or (H, W, 3) RGB, the same (H, W) (a colour camera's
    left image in colour, rgb8, beside a grey right one: what stereo matched is the grey of
    both); ``disparity``: float32 (H, W), NaN where invalid, left view reference; ``points``:
    float32 (N, 3) in metres in the left camera frame; ``colours``: uint8 (N, 3) RGB (sampled
    from the left image) or None;
    ``calibration``: written to /stereo/left/calibration and /stereo/right/calibration;
    ``tf``: transforms written to /tf with this frame's stamp. ``stamp_ns`` is the capture time.
    ``restored``: the left image with the pattern and bubbles removed (edge.infer.texture),
    uint8 of the left image's shape, or None; it is the image stereo matched (rectified when
    a calibration set rectifies the raw ``left``), the one the points' colours come from.
    ``hint``: what the frame's computation took from the frames before (a JSON object,
    edge.pipeline.FrameHint.as_json), written to /stereo/hint, or None. ``measurement``: the
    frame's serialized foxglove.SceneUpdate (edge.measure.scene), written to
    /stereo/measurement, or None (the topic is registered with its first message).
    """

    seq: int
    stamp_ns: int
    left: NDArray[np.uint8]
    right: NDArray[np.uint8]
    disparity: NDArray[np.float32] | None = None
    points: NDArray[np.float32] | None = None
    colours: NDArray[np.uint8] | None = None
    calibration: CalibrationRecord | None = None
    tf: tuple[TransformRecord, ...] = field(default_factory=tuple)
    restored: NDArray[np.uint8] | None = None
    hint: dict[str, Any] | None = None
    measurement: bytes | None = None


@dataclass(frozen=True, slots=True)
class RecordedFrame:
    """A frame read back from a recording; the same contracts as :class:`FrameRecord`.

    Arrays are read-only views of the decoded message bytes (copy before writing into them).
    A field is None when the frame did not carry it or the reader was asked to skip it.
    """

    seq: int
    stamp_ns: int
    left: NDArray[np.uint8] | None
    right: NDArray[np.uint8] | None
    disparity: NDArray[np.float32] | None = None
    calibration: CalibrationRecord | None = None
    points: NDArray[np.float32] | None = None
    colours: NDArray[np.uint8] | None = None
    restored: NDArray[np.uint8] | None = None
    hint: dict[str, Any] | None = None  # the recorded /stereo/hint (recordings before it: None)
