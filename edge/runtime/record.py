"""The record thread: frames and JSON messages into the sink, photos served from it.

:class:`RecordLoop` is the one thread that touches the sink (the MCAP recorder, through
:class:`FrameSink`). A frame is written when recording was on at its capture time, or when
a photo asked before its capture waits for it (then durably: the photo is reported only once
it is in the file). After the sink, each frame and message goes to the taps (``on_record``,
``on_json``: edge.live's mailbox), and the slot back to the pool. The sink's status is
``sink_status``, a dict replaced after every write (health reads it).
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import Any, Protocol

from edge.camera import PinholeRig
from edge.control.backend import PhotoResult
from edge.runtime.channels import WARNING, NoticeBoard, PhotoDesk, RecordingSwitch
from edge.runtime.pool import FrameSlot, SlotPool, SlotQueue


class FrameSink(Protocol):
    """Where frames and JSON messages go (the MCAP recorder, or nothing)."""

    def write_frame(
        self,
        slot: FrameSlot,
        calibration: PinholeRig | None,
        pose: Any = None,
        *,
        durable: bool = False,
    ) -> bool:
        """True only when the frame is in the file (``durable``: its chunk ended and, with
        ``recorder.fsync = "chunk"``, fsynced, before returning). ``calibration`` None: the
        rig is uncalibrated (no calibration topic)."""
        ...

    def write_json(self, topic: str, stamp_ns: int, obj: dict[str, Any]) -> None: ...

    def poll(self) -> None: ...  # called when idle: ends a chunk that is old enough

    def status(self) -> dict[str, Any]: ...

    def close(self) -> None: ...


# the recorder's stop states in a few words (STATUSTEXT); health keeps the full reason
_STOPPED = {"stopped_low_disk": "disk full", "stopped_error": "write error",
            "closed": "recording closed"}  # fmt: skip


class RecordReport(Protocol):
    """What the record thread may tell the runtime (thread-safe, never waits)."""

    def publish(self, topic: str, obj: dict[str, Any], stamp_ns: int | None = None) -> None: ...

    def fault(self, key: str, message: str | None) -> None: ...


class RecordLoop:
    """The record thread's state and its loop (:meth:`run`); see the module docstring.

    ``rig_of(slot)``: the rig the frame is recorded with (None: uncalibrated);
    ``pose_at(stamp_ns)``: the vehicle's pose then (None without a vehicle link);
    ``frames_recorded``: counted in the run's summary (``summary.frames_recorded``)."""

    def __init__(
        self,
        sink: FrameSink | None,
        queue: SlotQueue,
        pool: SlotPool,
        *,
        photos: PhotoDesk,
        recording: RecordingSwitch,
        notices: NoticeBoard,
        json_topics: deque[tuple[str, int, dict[str, Any]]],
        report: RecordReport,
        summary: Any,
        stamps: dict[str, float],
        rig_of: Callable[[FrameSlot], PinholeRig | None],
        pose_at: Callable[[int], Any],
    ) -> None:
        self.sink, self.record_q, self.pool = sink, queue, pool
        self.photos, self.recording, self.notices = photos, recording, notices
        self.json_topics, self.report, self.summary = json_topics, report, summary
        self._stamps, self.rig_of, self.pose_at = stamps, rig_of, pose_at
        self.sink_status: dict[str, Any] = sink.status() if sink is not None else {}
        # taps that must not wait (edge.live's mailbox): every frame before its slot is
        # freed, every JSON message
        self.on_record: list[Callable[[FrameSlot], None]] = []
        self.on_json: list[Callable[[str, int, dict[str, Any]], None]] = []

    def run(self) -> None:
        """The recorder's one thread: frames, JSON, photos. A frame is written when recording
        was on at its capture time, or when a photo asked before its capture waits for it
        (written durably: the photo is reported only once it is in the file)."""
        while True:
            self._stamps["record"] = time.monotonic()  # a frame written, or an idle wait
            self._drain_json()
            slot = self.record_q.get(timeout_s=0.2)
            if slot is None:
                if self.record_q.closed:
                    self._drain_json()
                    self.photos.fail_all("recording ended")
                    self._stamps["record"] = math.inf
                    return
                if self.sink is not None:
                    self._sink_call(self.sink.poll)
                continue
            try:
                self._record(slot)
                self._tap(self.on_record, slot)
            finally:
                self.pool.put(slot)

    def _tap(self, taps: list[Callable[..., None]], *args: Any) -> None:
        """Hand the record thread's frame or message to its taps (edge.live), after the
        recorder had it: a tap that fails is a fault in health, never a lost recording."""
        for cb in taps:
            try:
                cb(*args)
            except Exception as exc:
                self.report.fault("taps", f"{type(exc).__name__}: {exc}")

    def _record(self, slot: FrameSlot) -> None:
        assert slot.info is not None
        photos = self.photos.take(slot.captured_ns)
        if self.sink is None:
            self.photos.finish([PhotoResult(r.token, False, reason="not recording")
                                for r in photos])  # fmt: skip
            return
        if not (photos or self.recording.at(slot.captured_ns)):
            return
        cal = self.rig_of(slot)
        pose = self.pose_at(slot.info.stamp_ns)
        ok = False
        try:
            ok = bool(self.sink.write_frame(slot, cal, pose, durable=bool(photos)))
        except Exception as exc:  # the recorder reports its own state; keep computing
            self.report.fault("recorder", f"{type(exc).__name__}: {exc}")
        self._note_sink_status()
        st = self.sink_status
        if ok:
            self.summary.frames_recorded += 1
        results = []
        for req in photos:
            if not ok:  # short: it becomes a STATUSTEXT (50 characters with the prefix)
                why = _STOPPED.get(str(st.get("state")), "not written")
                results.append(PhotoResult(req.token, False, reason=why))
                continue
            path = Path(st.get("file") or "").resolve()
            results.append(
                PhotoResult(
                    req.token,
                    True,
                    file_url=f"file://{path}#seq={slot.seq}",
                    stamp_ns=slot.info.stamp_ns,
                    time_utc_us=slot.info.stamp_ns // 1000,
                )
            )
            capture = {"seq": slot.seq, "file": str(path), "stamp_ns": slot.info.stamp_ns}
            self.report.publish("/camera/capture", capture)
        if results:
            self.photos.finish(results)

    def _sink_call(self, fn: Callable[[], Any]) -> None:
        try:
            fn()
        except Exception as exc:
            self.report.fault("recorder", f"{type(exc).__name__}: {exc}")
        self._note_sink_status()

    def _note_sink_status(self) -> None:
        """Refresh the recorder's status (record thread only); a stop becomes a notice."""
        assert self.sink is not None
        old = self.sink_status
        st = self.sink.status()
        self.sink_status = st
        state = st.get("state")
        if state != old.get("state") and state not in ("recording", "closed", None):
            self.notices.post(WARNING, f"recorder stopped: {_STOPPED.get(str(state), state)}")
            self.report.fault("recorder", f"{state}: {st.get('reason')}")

    def _drain_json(self) -> None:
        while self.json_topics:
            topic, stamp, obj = self.json_topics.popleft()
            if self.sink is not None:
                try:
                    self.sink.write_json(topic, stamp, obj)
                except Exception as exc:
                    self.report.fault("recorder", f"{type(exc).__name__}: {exc}")
            self._tap(self.on_json, topic, stamp, obj)


__all__ = ["FrameSink", "RecordLoop", "RecordReport"]
