"""Recording and reading auv-edge runs as MCAP files (foxglove schemas, zstd chunks).

The runtime records through :class:`Recorder` (configured by
:class:`edge.core.config.RecorderConfig`, ``[recorder]``); replay, export and report read through
:func:`open_recording`. Topic names and schemas live in :mod:`edge.log.schemas`.
"""

from edge.log.reader import Recording, open_recording
from edge.log.recorder import Recorder, RecorderStats
from edge.log.records import CalibrationRecord, FrameRecord, RecordedFrame, TransformRecord
from edge.log.recover import RecoverReport, recover

__all__ = [
    "CalibrationRecord",
    "FrameRecord",
    "RecordedFrame",
    "Recorder",
    "RecorderStats",
    "Recording",
    "RecoverReport",
    "TransformRecord",
    "open_recording",
    "recover",
]
