"""The runtime's frame sink: its slots and health into the MCAP Recorder (edge.log)."""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

from edge.camera import PinholeRig
from edge.core.config import RecorderConfig as RecorderSection
from edge.log.recorder import Recorder, RecorderConfig
from edge.log.records import CalibrationRecord, FrameRecord, TransformRecord
from edge.runtime.pool import FrameSlot


def recorder_config(section: RecorderSection, output: Path | None) -> RecorderConfig:
    """``output``: a file path (its folder and stem name the files) or None: the configured
    folder and a UTC timestamp, ``recordings/20261213T081500Z-0000.mcap``."""
    if output is not None:
        directory, prefix = output.parent, output.stem
    else:
        directory = Path(section.directory)
        prefix = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
    return RecorderConfig(
        directory=directory,
        prefix=prefix,
        image_encoding=section.image_encoding,  # type: ignore[arg-type]
        max_file_mb=section.max_file_mb,
        max_file_s=section.max_file_s,
        chunk_flush_s=section.chunk_flush_s,
        min_free_mb=section.min_free_mb,
    )


class McapSink:
    """FrameSink over :class:`edge.log.recorder.Recorder` (called from the record thread)."""

    def __init__(self, recorder: Recorder) -> None:
        self.recorder = recorder
        self._cal: tuple[PinholeRig, CalibrationRecord] | None = None
        self._tf = (TransformRecord("stereo_left", "stereo_right", (0.0, 0.0, 0.0)),)

    def _calibration(self, cal: PinholeRig) -> CalibrationRecord:
        if self._cal is None or self._cal[0] != cal:
            h, w = cal.size
            rec = CalibrationRecord(K=cal.K, width=w, height=h, baseline_m=cal.baseline_m)
            self._cal = (cal, rec)
            self._tf = (TransformRecord("stereo_left", "stereo_right", (cal.baseline_m, 0.0, 0.0)),)
        return self._cal[1]

    def write_frame(
        self,
        slot: FrameSlot,
        calibration: PinholeRig | None,
        pose: Any = None,
        *,
        durable: bool = False,
    ) -> bool:
        """``pose``: the vehicle pose nearest in time (edge.control), for /tf odom -> base_link.
        True only when the frame is in the file."""
        assert slot.info is not None
        n = slot.n_points
        tf: tuple[TransformRecord, ...] = self._tf if calibration is not None else ()
        if pose is not None:
            w, x, y, z = pose.quaternion()
            if all(math.isfinite(v) for v in (w, x, y, z)):
                depth = pose.depth_m if math.isfinite(pose.depth_m) else 0.0
                tf = (*tf, TransformRecord("odom", "base_link", (0.0, 0.0, -depth), (x, y, z, w)))
        ok = self.recorder.write_frame(
            FrameRecord(
                seq=slot.seq,
                stamp_ns=slot.info.stamp_ns,
                left=slot.colour if slot.info.colour else slot.left,  # rgb8, else mono8
                right=slot.right,
                disparity=slot.disparity,
                points=slot.xyz[:n],
                colours=slot.rgb[:n],
                calibration=None if calibration is None else self._calibration(calibration),
                tf=tf,
            )
        )
        if ok and durable:
            self.recorder.poll()  # provisional: the rec branch ends the chunk (and fsyncs)
        return ok

    def write_json(self, topic: str, stamp_ns: int, obj: dict[str, Any]) -> None:
        self.recorder.write_json(topic, stamp_ns, obj)

    def poll(self) -> None:
        self.recorder.poll()

    def status(self) -> dict[str, Any]:
        r = self.recorder
        st = r.stats
        return {
            "state": r.state,
            "reason": r.reason,
            "file": str(r.current_path) if r.current_path else None,
            "files": [str(p) for p in r.files],
            "messages": st.messages,
            "bytes": st.bytes,
            "dropped": st.dropped,
        }

    def close(self) -> None:
        self.recorder.close()


__all__ = ["McapSink", "recorder_config"]
