"""The vehicle's main job: capture -> compute -> record, in fixed memory, until stopped.

    rt = build_runtime(cfg, frames=60)   # edge.runtime.compose: everything allocated here
    summary = rt.run(stop=threading.Event())   # blocks; SIGINT-safe

Threads. *capture* (edge.runtime.capture) reads the source into a free slot of the pool and
queues it (drop-oldest for live sources, counted); *compute* (one thread: the Numba kernels
and ONNX Runtime use the cores themselves) runs the frame's stages (edge.runtime.compute)
into the slot; *record* (edge.runtime.record) hands slots and JSON messages to the recorder,
serves photos and returns the slots to the pool. The caller's thread supervises: health at
1 Hz (to ``/health`` and to ``on_health`` listeners such as the vehicle link), progress, the
end of the run. Errors are caught at loop level only: a stalled camera, a full disk or a
failed write become faults in health and the other loops keep going; a fault in compute ends
the run cleanly (the file is closed) and is re-raised. Determinism: edge.runtime.compute.

Who owns what (every object shared between threads has one owner or a lock):

==================  ===========  ============================================================
object              owner        how others reach it
==================  ===========  ============================================================
source              capture      its ``losses`` / ``reopens`` ints, read by health
pipeline, points,   compute      results travel in the slot; figures in ``frame.lat`` and
selector, hist                   ``frame.recent`` (``frame.stats_lock``)
sink (recorder)     record       ``record.sink_status``: a dict replaced after every write
slots               pool         one thread holds a slot at a time (capture -> compute ->
                                 record -> pool), handed over through the queues
faults, state       (lock)       ``fault()`` and ``set_state()`` from any thread
switch, photo desk  (own lock)   edge.runtime.channels; the side loops see only these, the
notices, health                  ``SideReport`` (publish, fault) and the health board
json_topics         (deque)      append / popleft are atomic; the record thread drains it
on_record, on_json  record       taps in the record thread; they never wait (edge.live's mailbox)
_stamps             each loop    one key per loop, written only by that loop; ``progress()``
                                 copies them (edge.runtime.notify, the watchdog)
==================  ===========  ============================================================
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import replace
from types import SimpleNamespace
from typing import TYPE_CHECKING, Any

import numpy as np

from edge.camera import StereoSource
from edge.core.config import Config, to_dict
from edge.core.memory import release_library_pages, trim
from edge.runtime.capture import CaptureLoop
from edge.runtime.channels import WARNING, HealthBoard, NoticeBoard, PhotoDesk, RecordingSwitch
from edge.runtime.compute import FrameCompute
from edge.runtime.health import HealthMonitor
from edge.runtime.notify import LOOPS, Progress, ServiceNotifier
from edge.runtime.pool import FrameSlot, SlotPool, SlotQueue
from edge.runtime.record import FrameSink, RecordLoop
from edge.runtime.summary import RunSummary

if TYPE_CHECKING:
    from edge.control.projector import ProjectorLoop
    from edge.pipeline import StereoPipeline
    from edge.runtime.side import VehicleLink

log = logging.getLogger("edge.runtime")


class Runtime:
    """The threads of one run over parts built by edge.runtime.compose (``build_runtime``),
    which also plugs in the side loops (``projector``, ``vehicle``); then ``run()``."""

    def __init__(
        self,
        cfg: Config,
        *,
        source: StereoSource,
        pipeline: StereoPipeline,
        sink: FrameSink | None = None,
        frames: int | None = None,
        clock_ns: Callable[[], int] = time.time_ns,
    ) -> None:
        self.cfg = cfg
        self.summary = RunSummary()
        self._lock = threading.Lock()  # guards _faults, state and summary.faults
        self._faults: dict[str, str] = {}
        self.state: dict[str, Any] = {}  # extra health fields (band, projector, link, ...)
        self.clock_ns = clock_ns
        self.json_topics: deque[tuple[str, int, dict[str, Any]]] = deque(maxlen=1024)
        self.source = source
        self.projector: ProjectorLoop | None = None
        self.vehicle: VehicleLink | None = None
        self.frames = frames  # stop after this many processed frames (None: until stopped)
        self.pipeline = pipeline
        self.last_health: dict[str, Any] = {}
        self.health_board = HealthBoard()
        self.notices = NoticeBoard()
        self.photos = PhotoDesk(self.clock_ns)
        # recording: always on without a vehicle link; with one, the capture policy decides
        self.recording = RecordingSwitch(
            not cfg.mavlink.url, self.clock_ns, on_change=self._recording_changed
        )
        # the side loops' way to tell the runtime something (edge.runtime.side.SideReport)
        self.report = SimpleNamespace(publish=self.publish, fault=self.fault)
        self.frame = FrameCompute(cfg, source, pipeline, self)  # calibration, texture, points
        self.calibrated = self.frame.calibrated
        rt = cfg.runtime
        count = rt.queue_frames + rt.record_queue_frames + 2  # + one capturing, one computing
        self.pool = SlotPool(count, source.size, self.frame.points.xyz.shape[0])
        live = source.live
        self.capture_q = SlotQueue(rt.queue_frames, self.pool, drop_oldest=live)
        self.record_q = SlotQueue(rt.record_queue_frames, self.pool, drop_oldest=live)
        self.sink = sink
        self.health = HealthMonitor(cfg.recorder.directory, self.clock_ns)
        self.on_health: list[Callable[[dict[str, Any]], None]] = []
        self.on_frame: list[Callable[[FrameSlot], None]] = []  # in the compute thread
        self.health_parts: list[Callable[[], dict[str, Any]]] = []  # merged into health
        self._error: BaseException | None = None
        # each loop's last unit of work (time.monotonic(); inf once it ended): the watchdog's
        self._stamps: dict[str, float] = dict.fromkeys(LOOPS, time.monotonic())
        self.capture = CaptureLoop(
            source, self.pool, self.capture_q, report=self, summary=self.summary,
            clock_ns=self.clock_ns, stamps=self._stamps, on_error=self._failed,
        )  # fmt: skip
        self.record = RecordLoop(
            sink, self.record_q, self.pool, photos=self.photos, recording=self.recording,
            notices=self.notices, json_topics=self.json_topics, report=self,
            summary=self.summary, stamps=self._stamps, rig_of=self.frame.rig_of,
            pose_at=lambda ns: None if self.vehicle is None else self.vehicle.pose_at(ns),
        )  # fmt: skip
        self.on_record, self.on_json = self.record.on_record, self.record.on_json  # taps
        self.set_state("calibrated", self.calibrated)
        if not self.calibrated:
            self.notices.post(WARNING, "uncalibrated: disparity only, no ranges")

    def fault(self, key: str, message: str | None) -> None:
        """Set (or clear with None) a named fault; it shows in health until cleared."""
        with self._lock:
            old = self._faults.get(key)
            if message is None:
                if old is None:
                    return
                self._faults.pop(key, None)
            elif old == message:
                return
            else:
                self._faults[key] = message
                self.summary.faults.append(f"{key}: {message}")
        if message is None:
            log.info("%s: recovered", key)
        else:
            log.warning("%s: %s", key, message)

    def has_fault(self, key: str) -> bool:
        with self._lock:
            return key in self._faults

    def set_state(self, key: str, value: Any) -> None:
        with self._lock:
            self.state[key] = value

    def set_recording(self, on: bool, reason: str) -> None:
        """Continuous recording on or off (tests and benches; the vehicle link uses its
        backend, which sets the same switch)."""
        if self.recording.set(on, reason):
            log.info("recording %s (%s)", "on" if on else "off", reason)

    def _recording_changed(self, on: bool) -> None:
        """The switch's listener (any thread): the projector follows; never blocks."""
        if self.projector is not None:
            self.projector.follow(on)

    def publish(self, topic: str, obj: dict[str, Any], stamp_ns: int | None = None) -> None:
        """Queue a JSON message for the recorder (thread-safe; oldest dropped when full)."""
        self.json_topics.append((topic, self.clock_ns() if stamp_ns is None else stamp_ns, obj))

    def _failed(self, exc: BaseException) -> None:
        self._error = exc

    def _compute_loop(self, stop: threading.Event) -> None:
        """Until the capture queue is closed and drained (capture ends on stop), or the
        frame count is reached. Every processed frame is handed to the recorder."""
        try:
            while True:
                self._stamps["compute"] = time.monotonic()  # a frame done, or an idle wait
                slot = self.capture_q.get(timeout_s=0.5)
                if slot is None:
                    if self.capture_q.closed:
                        return
                    continue
                self.frame.compute(slot)
                for cb in self.on_frame:
                    cb(slot)
                self.summary.frames_processed += 1
                if self.summary.frames_processed == 1:
                    # the first frame loaded the kernels and planned the sessions: LLVM's
                    # pages (~55 MB the loading faulted back) are not used again (~10 ms once)
                    release_library_pages()
                while not self.record_q.put(slot, timeout_s=0.5):
                    # the recorder drains (its own stamp says if it hangs); a live run
                    # drops its oldest instead
                    self._stamps["compute"] = time.monotonic()
                if self.frames is not None and self.summary.frames_processed >= self.frames:
                    stop.set()
                    return
        except BaseException as exc:
            self._error = exc
            stop.set()
        finally:
            self._stamps["compute"] = math.inf
            self.record_q.close()

    def health_snapshot(self) -> dict[str, Any]:  # the supervisor's, once a period
        recent, lat = self.frame.figures()
        fps = (len(recent) - 1) / (recent[-1][0] - recent[0][0]) if len(recent) >= 2 else 0.0
        ranges = [r[1] for r in recent if r[1] is not None]
        with self._lock:
            faults = dict(self._faults)
            state = dict(self.state)
        runtime = {
            "fps": round(fps, 3),
            "latency_ms": lat,
            "frames": self.summary.frames_processed,
            "dropped_capture": self.capture_q.dropped,
            "dropped_record": self.record_q.dropped,
            "frames_skipped": self.summary.frames_skipped,
            "valid_ratio": round(recent[-1][2], 4) if recent else None,
            "target_range_m": round(float(np.median(ranges)), 3) if ranges else None,
            "faults": faults,
            "recording": self.recording.is_set(),  # read from the switch, not kept twice
            "recording_reason": self.recording.reason,
        }
        for key, n in self.source.counters().items():  # a live camera's losses, reopens
            runtime[f"camera_{key}"] = int(n)
        if self.sink is not None:
            runtime["recorder"] = self.record.sink_status
        runtime.update(state)
        for part in self.health_parts:
            runtime.update(part())
        return self.health.snapshot(runtime)

    def _side_tick(self) -> None:
        if self.projector is not None:
            self.projector.follow(self.recording.is_set())
            self.set_state("projector", self.projector.publish())
        if self.vehicle is not None:  # sets and clears the link's faults too
            self.set_state("link", self.vehicle.supervise())

    def close_side(self) -> None:
        for part in (self.vehicle, self.projector):
            if part is None:
                continue
            try:
                part.close()
            except Exception as exc:  # closing must not hide the run's result
                log.warning("closing %s failed: %s", type(part).__name__, exc)

    def progress(self) -> Progress:
        """The loops' stamps and the frame count (read-only; any thread)."""
        return Progress(dict(self._stamps), self.summary.frames_processed)

    def healthy(self) -> bool:
        return self._error is None and "compute" not in self._faults

    def run(
        self,
        stop: threading.Event | None = None,
        *,
        duration_s: float | None = None,
        progress: Callable[[RunSummary, dict[str, Any]], None] | None = None,
    ) -> RunSummary:
        stop = stop or threading.Event()
        # the strips this run used, not "0": a replay elsewhere must cut SGM the same way
        stereo = replace(self.cfg.stereo, strips=self.pipeline.matcher.planned_workers)
        self.publish("/run/config", to_dict(replace(self.cfg, stereo=stereo)))
        t0 = time.monotonic()
        threads = [
            threading.Thread(target=self.capture.run, args=(stop,), name="capture", daemon=True),
            threading.Thread(target=self._compute_loop, args=(stop,), name="compute", daemon=True),
            threading.Thread(target=self.record.run, name="record", daemon=True),
        ]
        period = self.cfg.runtime.health_period_s
        next_health = time.monotonic()
        notifier: ServiceNotifier | None = None
        try:  # everything started from here on is closed in the finally, also on a failed start
            if self.projector is not None:
                self.projector.open()
                self.projector.follow(self.recording.is_set())
            if self.vehicle is not None:
                self.vehicle.start(self.report)
            self.source.open()
            t0 = time.monotonic()
            self._stamps.update(dict.fromkeys(LOOPS, t0))
            for t in threads:
                t.start()
            notifier = ServiceNotifier.from_env(self.progress)  # None unless under systemd
            if notifier is not None:
                notifier.start()
            while threads[2].is_alive():
                if duration_s is not None and time.monotonic() - t0 >= duration_s:
                    stop.set()
                now = time.monotonic()
                if now >= next_health:
                    next_health = now + period
                    trim()  # the heap's stranded free pages back, once a period (edge.core.memory)
                    self._side_tick()
                    h = self.health_snapshot()
                    self.last_health = h
                    self.health_board.set(h)
                    self.publish("/health", h, h["stamp_ns"])
                    for cb in self.on_health:
                        try:
                            cb(h)
                        except Exception as exc:  # a side loop must not end the run
                            log.warning("health listener failed: %s", exc)
                    if progress is not None:
                        progress(self.summary, h)
                threads[2].join(timeout=min(0.1, max(0.0, next_health - time.monotonic())))
        except KeyboardInterrupt:
            stop.set()
        finally:
            stop.set()
            if notifier is not None:
                notifier.close()  # STOPPING=1: the file's close below is the stop's work
            for t in threads:
                if t.ident is not None:
                    t.join(timeout=30.0)
            self.source.close()
            self.close_side()
            if self.sink is not None:
                h = self.health_snapshot()
                try:
                    self.sink.write_json("/health", h["stamp_ns"], h)
                except Exception as exc:
                    self.fault("recorder", str(exc))
                self.sink.close()
        self.summary.finish(
            time.monotonic() - t0, self.capture_q.dropped, self.record_q.dropped,
            self.frame.median_latency_ms(), self.recording.changes(),
            None if self.sink is None else self.sink.status(),
        )  # fmt: skip
        if self._error is not None:
            raise self._error
        return self.summary


__all__ = ["RunSummary", "Runtime"]
