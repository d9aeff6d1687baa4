"""The vehicle's main job: capture -> compute -> record, in fixed memory, until stopped.

    rt = Runtime(cfg, frames=60, output=Path("recordings/x.mcap"))   # everything allocated here
    summary = rt.run(stop=threading.Event())                          # blocks; SIGINT-safe

Threads. *capture* reads the source into a free slot of the pool and queues it (drop-oldest
for live sources, counted); *compute* (one thread: the Numba kernels and ONNX Runtime use
the cores themselves) runs rectify -> segment -> features -> cost -> SGM -> LR check ->
points into the slot; *record* hands slots and JSON messages to the recorder and returns the
slots to the pool. The caller's thread supervises: health at 1 Hz (to ``/health`` and to
``on_health`` listeners such as the vehicle link), progress, the end of the run. Errors are
caught at loop level only: a stalled camera, a full disk or a failed write become faults in
health and the other loops keep going; a fault in compute ends the run cleanly (the file is
closed) and is re-raised.

Determinism: compute is a pure function of the config and the frame, so a replay of the
recorded frames with the same config gives the same disparity bit for bit. Finite sources
(files, mcap, the sim with ``realtime = false``) are pulled at the pipeline's pace and lose
nothing, so a run of them is reproducible as a whole.
"""

from __future__ import annotations

import logging
import statistics
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from edge.camera import EndOfStream, PinholeRig, SourceError, StereoSource
from edge.core.config import Config, to_dict
from edge.runtime.health import HealthMonitor, rss_mb
from edge.runtime.pool import FrameSlot, SlotPool, SlotQueue
from edge.stereo.postprocess import masked_median

if TYPE_CHECKING:
    from edge.runtime.side import ProjectorLoop, VehicleLink

log = logging.getLogger("edge.runtime")

STAGES = ("rectify", "grey", "segment", "features", "match", "points")


class FrameSink(Protocol):
    """Where frames and JSON messages go (the MCAP recorder, or nothing)."""

    def write_frame(
        self, slot: FrameSlot, calibration: PinholeRig, pose: Any = None, *, durable: bool = False
    ) -> bool: ...  # True only if the frame is in the file; durable: its chunk is written

    def write_json(self, topic: str, stamp_ns: int, obj: dict[str, Any]) -> None: ...

    def poll(self) -> None: ...  # called when idle: ends a chunk that is old enough

    def status(self) -> dict[str, Any]: ...

    def close(self) -> None: ...


@dataclass
class RunSummary:
    frames_captured: int = 0
    frames_processed: int = 0
    frames_recorded: int = 0
    dropped_capture: int = 0
    dropped_record: int = 0
    wall_s: float = 0.0
    fps: float = 0.0
    latency_ms: dict[str, float] = field(default_factory=dict)  # median per stage and total
    peak_rss_mb: float | None = None
    files: list[str] = field(default_factory=list)
    faults: list[str] = field(default_factory=list)
    recorder: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


def open_source(cfg: Config, frames: int | None = None) -> StereoSource:
    """The frame source named by ``cfg.camera.source``; ``frames`` limits finite sources
    (a live source is stopped by the runtime after that many processed frames)."""
    cam = cfg.camera
    size = (cam.height, cam.width)
    if cam.source == "sim":
        from edge.camera.sources import SimSource

        s = cam.sim
        return SimSource(
            size,
            fps=cam.fps,
            seed=s.seed,
            kind=s.target,
            bubbles=s.bubbles,
            depth_range_m=(s.depth_min_m, s.depth_max_m),
            backgrounds=s.backgrounds or None,
            baseline_m=s.baseline_m,
            realtime=s.realtime,
            frames=None if s.realtime else frames,
        )
    if cam.source == "files":
        from edge.camera.sources import FilesSource

        return FilesSource(cam.path, size, fps=cam.fps, loop=cam.loop, frames=frames)
    if cam.source == "opencv":
        from edge.camera.sources import OpenCVSource

        o = cam.opencv
        return OpenCVSource(
            o.left,
            o.right,
            size,
            fps=cam.fps,
            pair_tolerance_ms=o.pair_tolerance_ms,
            stall_s=o.timeout_s,
        )
    from edge.camera.mcap_source import McapSource

    return McapSource(cam.path, size, frames=frames)


class Runtime:
    """Builds every stage from ``cfg`` at construction (all buffers), then ``run()``."""

    def __init__(
        self,
        cfg: Config,
        *,
        source: StereoSource | None = None,
        sink: FrameSink | None = None,
        frames: int | None = None,
        clock_ns: Callable[[], int] = time.time_ns,
    ) -> None:
        from edge.runtime.memory import pin_malloc

        pin_malloc()  # large blocks from mmap: the heap does not creep (see edge.runtime.memory)
        self.cfg = cfg
        self.summary = RunSummary()
        self._faults: dict[str, str] = {}
        self.clock_ns = clock_ns
        self.source = source if source is not None else open_source(cfg, frames)
        self.projector: ProjectorLoop | None = None
        self.vehicle: VehicleLink | None = None
        try:
            self._build(cfg, sink, frames)
        except BaseException:
            # a bad model, calibration or port after the source started: end what was
            # started (the sim's process and shared memory), then say why
            self._close_side()
            if source is None:
                self.source.close()
            raise

    def _build(self, cfg: Config, sink: FrameSink | None, frames: int | None) -> None:
        from edge.pipeline import StereoPipeline
        from edge.stereo.points import PointCloudBuilder

        self.frames = frames  # stop after this many processed frames (None: until stopped)
        H, W = self.source.size
        st = cfg.stereo
        self.pipeline = StereoPipeline(
            (H, W),
            st.max_disp,
            st.min_disp,
            cost=st.cost,
            model=st.model,
            paths=st.paths,
            median=st.median,
            threads=st.threads,
            tile_rows=st.tile_rows,
            workspace_mb=st.workspace_mb,
            segment=st.segment,
            seg_model=st.seg_model,
        )
        self.state: dict[str, Any] = {}  # extra health fields (band, projector, link, ...)
        self.last_health: dict[str, Any] = {}
        # recording: always on without a vehicle link; with one, the capture policy decides
        self.recording = threading.Event()
        if not cfg.mavlink.url:
            self.recording.set()
        self._photos: deque[dict[str, Any]] = deque()
        self._photo_lock = threading.Lock()
        if cfg.projector.port:
            from edge.runtime.side import ProjectorLoop

            pc = cfg.projector
            try:
                self.projector = ProjectorLoop(
                    self, pc.port, pc.intensity_pct, pc.pattern_id, pc.keepalive_s
                )
            except (OSError, ValueError) as exc:  # no pty, a bad URL: run without it
                self.fault("projector", f"{pc.port}: {exc}")
        if cfg.mavlink.url:
            from edge.runtime.side import VehicleLink

            self.vehicle = VehicleLink(self)
        self._setup_calibration(cfg, (H, W))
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
        rt = cfg.runtime
        count = rt.queue_frames + rt.record_queue_frames + 2  # + one capturing, one computing
        self.pool = SlotPool(count, (H, W), self.points.xyz.shape[0])
        live = self.source.live
        self.capture_q = SlotQueue(rt.queue_frames, self.pool, drop_oldest=live)
        self.record_q = SlotQueue(rt.record_queue_frames, self.pool, drop_oldest=live)
        self.sink = sink
        self.health = HealthMonitor(cfg.recorder.directory, self.clock_ns)
        self.on_health: list[Callable[[dict[str, Any]], None]] = []
        self.on_frame: list[Callable[[FrameSlot], None]] = []  # in the compute thread
        self.json_topics: deque[tuple[str, int, dict[str, Any]]] = deque(maxlen=1024)
        self._lat: dict[str, deque[float]] = {k: deque(maxlen=4096) for k in (*STAGES, "total")}
        self._recent: deque[tuple[float, float | None, float]] = deque(maxlen=64)
        self._seq = 0
        self._error: BaseException | None = None
        self._capture_done = threading.Event()

    def _setup_calibration(self, cfg: Config, shape: tuple[int, int]) -> None:
        """Depth-band rectification (edge.geometry) when ``calibration.file`` is set: all
        bands' maps are built here; the band follows the target's median depth."""
        self.rectifier = self.selector = None
        self.band_rigs: list[PinholeRig] = []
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
        self.state["band"] = self.selector.band

    def rig(self) -> PinholeRig:
        """The rectified rig in use: the current band's, or the source's."""
        if self.selector is not None:
            return self.band_rigs[self.selector.band]
        return self.source.calibration

    # -- loops ---------------------------------------------------------------------------

    def fault(self, key: str, message: str | None) -> None:
        """Set (or clear with None) a named fault; it shows in health until cleared."""
        old = self._faults.get(key)
        if message is None:
            if old is not None:
                log.info("%s: recovered", key)
                self._faults.pop(key, None)
            return
        if old != message:
            log.warning("%s: %s", key, message)
            self.summary.faults.append(f"{key}: {message}")
        self._faults[key] = message

    def set_recording(self, on: bool, reason: str) -> None:
        """Continuous recording on or off (the vehicle link's video commands, the policy)."""
        if on != self.recording.is_set():
            log.info("recording %s (%s)", "on" if on else "off", reason)
            if on:
                self.recording.set()
            else:
                self.recording.clear()
            if self.projector is not None:
                self.projector.follow(on)

    def request_photo(self, timeout_s: float) -> tuple[str, int, int] | None:
        """Record the next frame that reaches the recorder, whatever the recording state;
        -> (file, seq, stamp_ns) once written, None if no frame came within ``timeout_s``."""
        req: dict[str, Any] = {"done": threading.Event()}
        with self._photo_lock:
            self._photos.append(req)
        if req["done"].wait(timeout_s):
            return req.get("result")
        with self._photo_lock:
            if req in self._photos:
                self._photos.remove(req)
                return None
        req["done"].wait(1.0)  # taken just now: being written
        return req.get("result")

    def _capture(self, stop: threading.Event) -> None:
        src = self.source
        last_frame = time.monotonic()
        stall_s = getattr(src, "stall_s", 2.0)
        try:
            while not stop.is_set():
                slot = self.pool.get(timeout_s=0.5)
                if slot is None:
                    continue
                try:
                    info = src.read(slot.left, slot.right, timeout_s=0.5)
                except EndOfStream:
                    self.pool.put(slot)
                    return
                except SourceError as exc:
                    self.pool.put(slot)
                    self.fault("camera", str(exc))
                    if not src.live:
                        raise
                    stop.wait(1.0)  # then try to reopen the device
                    try:
                        src.close()
                        src.open()
                    except SourceError as exc2:
                        self.fault("camera", str(exc2))
                    continue
                if info is None:
                    self.pool.put(slot)
                    idle = time.monotonic() - last_frame
                    self.state["camera_idle_s"] = round(idle, 1)
                    if idle > stall_s:
                        self.fault("camera", f"no frame for over {stall_s:.1f} s")
                    continue
                last_frame = time.monotonic()
                self.state["camera_idle_s"] = 0.0
                self.fault("camera", None)
                slot.info = info
                slot.seq = self._seq
                self._seq += 1
                self.summary.frames_captured += 1
                while not self.capture_q.put(slot, timeout_s=0.5):
                    if stop.is_set():
                        self.pool.put(slot)
                        return
        except BaseException as exc:  # pragma: no cover - reported by the supervisor
            self._error = exc
        finally:
            self.capture_q.close()
            self._capture_done.set()

    def compute(self, slot: FrameSlot) -> None:
        """Run the stereo stages on one captured slot (in place). Pure given the slot."""
        t0 = time.perf_counter()
        pipe = self.pipeline
        left, right = slot.left, slot.right
        band = None
        if self.rectifier is not None and self.selector is not None:
            band = self.selector.band
            left, right = self._rect
            self.rectifier.rectify(slot.left, slot.right, band, left, right)
        t_rect = time.perf_counter() - t0
        disp = pipe.process(left, right)
        t1 = time.perf_counter()
        np.copyto(slot.disparity, disp)
        cal = self.rig()
        slot.n_points = self.points.build(
            slot.disparity, left, cal.focal_px, cal.cx, cal.cy, cal.baseline_m
        )
        n = slot.n_points
        slot.xyz[:n] = self.points.xyz[:n]
        slot.rgb[:n] = self.points.rgb[:n]
        t2 = time.perf_counter()
        tm = pipe.timings
        timings = {
            "rectify": t_rect,
            "grey": tm.grey,
            "segment": tm.segment,
            "features": tm.features,
            "match": tm.match,
            "points": t2 - t1,
            "total": t2 - t0,
        }
        # the target's median disparity from a histogram: no per-frame copy of the selection
        mask = pipe.last_mask if pipe.last_mask is not None else self._no_mask
        masked = pipe.last_mask is not None and bool(mask.any())
        dm, n = masked_median(slot.disparity, mask, masked, float(pipe.min_disp), self._hist)
        denom = float(np.count_nonzero(mask)) if masked else float(slot.disparity.size)
        valid_ratio = n / denom
        target_m = cal.focal_px * cal.baseline_m / dm if n and dm > 0 else None
        if self.selector is not None:
            new_band = self.selector.update(target_m)
            slot.stats["band"] = band
            if new_band != band:
                b = self.calibration_set.bands[new_band]
                self.state["band"] = new_band
                self.publish(
                    "/stereo/band",
                    {"band": new_band, "previous": band, "distance_m": b.distance_m,
                     "median_depth_m": self.selector.median_depth_m, "seq": slot.seq},
                )  # fmt: skip
        slot.stats = {
            **slot.stats,
            "timings_ms": {k: round(v * 1e3, 2) for k, v in timings.items()},
            "valid_ratio": round(valid_ratio, 4),
            "target_range_m": None if target_m is None else round(target_m, 3),
            "points": n,
        }
        for k, v in timings.items():
            self._lat[k].append(v)
        self._recent.append((time.monotonic(), target_m, valid_ratio))

    def _compute_loop(self, stop: threading.Event) -> None:
        """Until the capture queue is closed and drained (capture ends on stop), or the
        frame count is reached. Every processed frame is handed to the recorder."""
        try:
            while True:
                slot = self.capture_q.get(timeout_s=0.5)
                if slot is None:
                    if self.capture_q.closed:
                        return
                    continue
                self.compute(slot)
                for cb in self.on_frame:
                    cb(slot)
                self.summary.frames_processed += 1
                while not self.record_q.put(slot, timeout_s=0.5):
                    pass  # the recorder drains; a live run drops its oldest instead
                if self.frames is not None and self.summary.frames_processed >= self.frames:
                    stop.set()
                    return
        except BaseException as exc:
            self._error = exc
            stop.set()
        finally:
            self.record_q.close()

    def _record_loop(self) -> None:
        while True:
            self._drain_json()
            slot = self.record_q.get(timeout_s=0.2)
            if slot is None:
                if self.record_q.closed:
                    self._drain_json()
                    return
                if self.sink is not None:
                    self.sink.poll()
                continue
            with self._photo_lock:
                photos = list(self._photos)
                self._photos.clear()
            try:
                if self.sink is not None and (self.recording.is_set() or photos):
                    band = slot.stats.get("band")
                    cal = self.source.calibration if band is None else self.band_rigs[band]
                    assert slot.info is not None
                    pose = (
                        None if self.vehicle is None else self.vehicle.pose_at(slot.info.stamp_ns)
                    )
                    self.sink.write_frame(slot, cal, pose)
                    self.summary.frames_recorded += 1
                    st = self.sink.status()
                    for req in photos:
                        req["result"] = (st.get("file") or "", slot.seq, slot.info.stamp_ns)
                        self.publish(
                            "/camera/capture",
                            {
                                "seq": slot.seq,
                                "file": st.get("file"),
                                "stamp_ns": slot.info.stamp_ns,
                            },
                        )
            except Exception as exc:  # the recorder reports its own state; keep computing
                self.fault("recorder", f"{type(exc).__name__}: {exc}")
            finally:
                for req in photos:
                    req["done"].set()
                self.pool.put(slot)

    def _drain_json(self) -> None:
        while self.json_topics:
            topic, stamp, obj = self.json_topics.popleft()
            if self.sink is not None:
                try:
                    self.sink.write_json(topic, stamp, obj)
                except Exception as exc:
                    self.fault("recorder", f"{type(exc).__name__}: {exc}")

    def publish(self, topic: str, obj: dict[str, Any], stamp_ns: int | None = None) -> None:
        """Queue a JSON message for the recorder (thread-safe; oldest dropped when full)."""
        self.json_topics.append((topic, self.clock_ns() if stamp_ns is None else stamp_ns, obj))

    # -- supervision ---------------------------------------------------------------------

    def health_snapshot(self) -> dict[str, Any]:
        now = time.monotonic()
        recent = [r for r in self._recent if now - r[0] <= 5.0]
        fps = (len(recent) - 1) / (recent[-1][0] - recent[0][0]) if len(recent) >= 2 else 0.0
        lat = {k: round(1e3 * self._lat[k][-1], 1) if self._lat[k] else None for k in self._lat}
        ranges = [r[1] for r in recent if r[1] is not None]
        runtime = {
            "fps": round(fps, 3),
            "latency_ms": lat,
            "frames": self.summary.frames_processed,
            "dropped_capture": self.capture_q.dropped,
            "dropped_record": self.record_q.dropped,
            "valid_ratio": round(recent[-1][2], 4) if recent else None,
            "target_range_m": round(float(np.median(ranges)), 3) if ranges else None,
            "faults": dict(self._faults),
        }
        if self.sink is not None:
            runtime["recorder"] = self.sink.status()
        runtime.update(self.state)
        return self.health.snapshot(runtime)

    def _side_tick(self) -> None:
        if self.projector is not None:
            self.projector.follow(self.recording.is_set())
            self.state["projector"] = self.projector.publish()
        if self.vehicle is not None:
            self.state["link"] = self.vehicle.status()
        self.state["recording"] = self.recording.is_set()

    def _close_side(self) -> None:
        for part in (self.vehicle, self.projector):
            if part is None:
                continue
            try:
                part.close()
            except Exception as exc:  # closing must not hide the run's result
                log.warning("closing %s failed: %s", type(part).__name__, exc)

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
        self.publish("/run/config", to_dict(self.cfg))
        if self.projector is not None:
            self.projector.open()
            self.projector.follow(self.recording.is_set())
        if self.vehicle is not None:
            self.vehicle.start()
        self.source.open()
        t0 = time.monotonic()
        threads = [
            threading.Thread(target=self._capture, args=(stop,), name="capture", daemon=True),
            threading.Thread(target=self._compute_loop, args=(stop,), name="compute", daemon=True),
            threading.Thread(target=self._record_loop, name="record", daemon=True),
        ]
        for t in threads:
            t.start()
        period = self.cfg.runtime.health_period_s
        next_health = time.monotonic()
        try:
            while threads[2].is_alive():
                if duration_s is not None and time.monotonic() - t0 >= duration_s:
                    stop.set()
                now = time.monotonic()
                if now >= next_health:
                    next_health = now + period
                    self._side_tick()
                    h = self.health_snapshot()
                    self.last_health = h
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
            for t in threads:
                t.join(timeout=30.0)
            self.source.close()
            self._close_side()
            if self.sink is not None:
                h = self.health_snapshot()
                try:
                    self.sink.write_json("/health", h["stamp_ns"], h)
                except Exception as exc:
                    self.fault("recorder", str(exc))
                self.sink.close()
        s = self.summary
        s.wall_s = time.monotonic() - t0
        s.dropped_capture = self.capture_q.dropped
        s.dropped_record = self.record_q.dropped
        s.fps = s.frames_processed / s.wall_s if s.wall_s > 0 else 0.0
        s.latency_ms = {
            k: round(1e3 * statistics.median(v), 1) for k, v in self._lat.items() if len(v)
        }
        s.peak_rss_mb = rss_mb()[1]
        if self.sink is not None:
            st = self.sink.status()
            s.recorder = st
            s.files = list(st.get("files", []))
        if self._error is not None:
            raise self._error
        return s


__all__ = ["STAGES", "FrameSink", "RunSummary", "Runtime", "open_source"]
