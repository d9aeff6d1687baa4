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

Determinism: compute is a pure function of the config, the frame and its hint (what it took
from the frames before it: the target window's band, the depth band; edge.pipeline.FrameHint,
recorded with the frame), so a replay of any recorded frames with the same config gives the
same disparity bit for bit, whichever frames around them were not recorded. Finite sources
(files, mcap, the sim with ``realtime = false``) are pulled at the pipeline's pace and lose
nothing, so a run of them is reproducible as a whole.

Who owns what (every object shared between threads has one owner or a lock):

==================  ===========  ============================================================
object              owner        how others reach it
==================  ===========  ============================================================
source              capture      its ``losses`` / ``reopens`` ints, read by health
pipeline, points,   compute      results travel in the slot; figures in ``_recent`` and
selector, hist                   ``_lat`` (``_stats_lock``)
sink (recorder)     record       ``_sink_status``: a dict replaced after every write
slots               pool         one thread holds a slot at a time (capture -> compute ->
                                 record -> pool), handed over through the queues
faults, state       (lock)       ``fault()`` and ``_set_state()`` from any thread
recording switch,   (own lock)   edge.runtime.channels; the side loops see only these, the
photo desk,                      ``SideReport`` (publish, fault) and the health board
notices, health
json_topics         (deque)      append / popleft are atomic; the record thread drains it
on_record, on_json  record       taps called in the record thread (edge.live copies into its
                                 own mailbox: a pointer swap under its lock, never a wait)
_stamps             each loop    one key per loop, written only by that loop; ``progress()``
                                 copies them (edge.runtime.notify, the watchdog)
==================  ===========  ============================================================
"""

from __future__ import annotations

import logging
import math
import statistics
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from edge.camera import EndOfStream, FrameError, PinholeRig, SourceError, StereoSource
from edge.control.backend import PhotoResult
from edge.core.config import Config, to_dict
from edge.core.memory import release_library_pages, trim
from edge.runtime.channels import (
    WARNING,
    HealthBoard,
    NoticeBoard,
    PhotoDesk,
    RecordingSwitch,
)
from edge.runtime.health import HealthMonitor, rss_mb
from edge.runtime.notify import LOOPS, Progress, ServiceNotifier
from edge.runtime.pool import FrameSlot, SlotPool, SlotQueue
from edge.stereo.postprocess import masked_median

if TYPE_CHECKING:
    from edge.core.config import StereoConfig
    from edge.pipeline import FrameHint, StereoPipeline
    from edge.runtime.side import ProjectorLoop, VehicleLink

log = logging.getLogger("edge.runtime")

# with stereo.levels >= 2, "match" is itemised in coarse_match, ranges and fine (StageTimes)
STAGES = ("rectify", "grey", "segment", "features", "match", "coarse_match", "ranges", "fine",
          "points")  # fmt: skip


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


@dataclass
class RunSummary:
    frames_captured: int = 0
    frames_processed: int = 0
    frames_recorded: int = 0
    dropped_capture: int = 0
    dropped_record: int = 0
    frames_skipped: int = 0  # frames the source could not deliver (FrameError), each a fault
    wall_s: float = 0.0
    fps: float = 0.0
    latency_ms: dict[str, float] = field(default_factory=dict)  # median per stage and total
    peak_rss_mb: float | None = None
    files: list[str] = field(default_factory=list)
    faults: list[str] = field(default_factory=list)
    recorder: dict[str, Any] = field(default_factory=dict)
    recording: list[str] = field(default_factory=list)  # on/off changes, when and why

    def as_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


def open_source(cfg: Config, frames: int | None = None) -> StereoSource:
    """The frame source named by ``cfg.camera.source``; ``frames`` limits finite sources
    (a live source is stopped by the runtime after that many processed frames)."""
    cam = cfg.camera
    size = (cam.height, cam.width)
    if cam.source == "sim":
        from edge.camera.sources import SimSource, rig_params

        s = cam.sim
        return SimSource(
            size,
            **rig_params(s, cam.fps),
            realtime=s.realtime,
            frames=None if s.realtime else frames,
            clip=s.clip,
        )
    if cam.source == "files":
        from edge.camera.sources import FilesSource

        # the folder's own size (its first readable pair's): camera.width / height unused
        return FilesSource(cam.path, fps=cam.fps, loop=cam.loop, frames=frames)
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


def build_pipeline(
    st: StereoConfig, shape: tuple[int, int], strips: int | None = None
) -> StereoPipeline:
    """The stereo stages of ``[stereo]`` for frames of ``shape`` (H, W): models read and
    checked, every buffer allocated (seconds with the CNN: build once, reuse). ``strips``:
    the SGM strips (None: ``stereo.strips``, whose 0 is Numba's thread count)."""
    from edge.pipeline import StereoPipeline

    return StereoPipeline(
        shape,
        st.max_disp,
        st.min_disp,
        cost=st.cost,
        penalties=st.penalties,
        model=st.model,
        paths=st.paths,
        median=st.median,
        threads=st.threads,
        tile_rows=st.tile_rows,
        workspace_mb=st.workspace_mb,
        segment=st.segment,
        seg_model=st.seg_model,
        window=st.window,
        strips=strips or st.strips or None,
        levels=st.levels,
        fine_cost=st.fine_cost,
        fine_radius=st.fine_radius,
        edge_radius=st.edge_radius,
        range_max_width=st.range_max_width,
        range_mean_width=st.range_mean_width,
    )


def warm_kernels(st: StereoConfig) -> None:
    """Load (or compile) the Numba kernels of ``[stereo]``'s pipeline and run its ONNX
    sessions once, on a small random pair of the same range: a kernel is compiled per type,
    not per size, so the runtime's own pipeline finds them loaded. Its buffers are freed on
    return."""
    h, w = 64, 64 * -(-(st.max_disp - st.min_disp + 64) // 64)  # room for the whole range
    pipe = build_pipeline(st, (h, w))
    left = np.random.default_rng(0).integers(0, 256, (h, w), np.uint8)
    pipe.process(left, np.ascontiguousarray(np.roll(left, -8, axis=1)))


# the recorder's stop states in a few words (STATUSTEXT); health keeps the full reason
_STOPPED = {"stopped_low_disk": "disk full", "stopped_error": "write error",
            "closed": "recording closed"}  # fmt: skip


class _Report:
    """The side loops' way to tell the runtime something (edge.runtime.side.SideReport)."""

    def __init__(self, rt: Runtime) -> None:
        self.publish = rt.publish
        self.fault = rt.fault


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
        pipeline: StereoPipeline | None = None,
    ) -> None:
        """``pipeline``: one built by :func:`build_pipeline` from this config's ``[stereo]``
        for the source's size, kept across runs (a fleet worker's: its ONNX sessions and
        matcher are built once); None builds it here."""
        from edge.core.memory import pin_malloc

        pin_malloc()  # large blocks from mmap: the heap does not creep (see edge.core.memory)
        self.cfg = cfg
        self.summary = RunSummary()
        self._lock = threading.Lock()  # guards _faults, state and summary.faults
        self._faults: dict[str, str] = {}
        self.state: dict[str, Any] = {}  # extra health fields (band, projector, link, ...)
        self.clock_ns = clock_ns
        self.json_topics: deque[tuple[str, int, dict[str, Any]]] = deque(maxlen=1024)
        self.source = source if source is not None else open_source(cfg, frames)
        self.projector: ProjectorLoop | None = None
        self.vehicle: VehicleLink | None = None
        try:
            self._build(cfg, sink, frames, pipeline)
        except BaseException:
            # a bad model, calibration or port after the source started: end what was
            # started (the sim's process and shared memory), then say why
            self._close_side()
            if source is None:
                self.source.close()
            raise

    def _build(
        self,
        cfg: Config,
        sink: FrameSink | None,
        frames: int | None,
        pipeline: StereoPipeline | None,
    ) -> None:
        from edge.core.errors import ConfigError, ShapeMismatchError
        from edge.stereo.points import PointCloudBuilder

        self.frames = frames  # stop after this many processed frames (None: until stopped)
        H, W = self.source.size
        st = cfg.stereo
        if st.max_disp - st.min_disp > W:  # the frames' width: a files folder's own, say
            raise ConfigError(
                "stereo.max_disp",
                f"{st.max_disp - st.min_disp} disparities exceed the {W} px wide frames of "
                f"the {self.source.name} source; set stereo.max_disp <= {W + st.min_disp}",
            )
        if pipeline is None:
            # the kernels loaded before the buffers exist, and LLVM's pages (70-100 MB from
            # Numba's import, ~55 more from loading them) released: the start-up peak is the
            # buffers', not the buffers' plus the compiler's (edge.core.memory)
            try:
                warm_kernels(cfg.stereo)
                release_library_pages()
                pipeline = build_pipeline(cfg.stereo, (H, W))
            except ValueError as exc:  # the kernels' own check (a workspace too small): say so
                raise ConfigError("stereo", f"cannot match {W}x{H} frames: {exc}") from exc
        elif tuple(pipeline.shape) != (H, W):
            raise ShapeMismatchError("the given pipeline vs the source", pipeline.shape, (H, W))
        pipeline.reset_feedback()  # a kept pipeline (a fleet worker's) starts as a new one
        if st.levels == 0:
            log.info("stereo: %d levels for %dx%d x %d (stereo.levels = 0: by the frame)",
                     pipeline.levels, W, H, st.max_disp - st.min_disp)  # fmt: skip
        self.pipeline = pipeline
        self.last_health: dict[str, Any] = {}
        self.health_board = HealthBoard()
        self.notices = NoticeBoard()
        self.photos = PhotoDesk(self.clock_ns)
        # recording: always on without a vehicle link; with one, the capture policy decides
        self.recording = RecordingSwitch(
            not cfg.mavlink.url, self.clock_ns, on_change=self._recording_changed
        )
        report = _Report(self)
        if cfg.projector.port:
            from edge.runtime.side import ProjectorLoop

            pc = cfg.projector
            try:
                self.projector = ProjectorLoop(
                    pc.port, pc.intensity_pct, pc.pattern_id, pc.keepalive_s,
                    report=report, clock_ns=self.clock_ns,
                )  # fmt: skip
            except (OSError, ValueError) as exc:  # no pty, a bad URL: run without it
                self.fault("projector", f"{pc.port}: {exc}")
        if cfg.mavlink.url:
            from edge.runtime.side import RuntimeBackend, VehicleLink

            backend = RuntimeBackend(
                switch=self.recording,
                photos=self.photos,
                notices=self.notices,
                health=self.health_board,
                report=report,
                healthy=self.healthy,
                recording_dir=cfg.recorder.directory,
            )
            self.vehicle = VehicleLink(cfg.mavlink, (H, W), backend, clock_ns=self.clock_ns)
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
        rt = cfg.runtime
        count = rt.queue_frames + rt.record_queue_frames + 2  # + one capturing, one computing
        self.pool = SlotPool(count, (H, W), self.points.xyz.shape[0])
        live = self.source.live
        self.capture_q = SlotQueue(rt.queue_frames, self.pool, drop_oldest=live)
        self.record_q = SlotQueue(rt.record_queue_frames, self.pool, drop_oldest=live)
        self.sink = sink
        self._sink_status: dict[str, Any] = sink.status() if sink is not None else {}
        self.health = HealthMonitor(cfg.recorder.directory, self.clock_ns)
        self.on_health: list[Callable[[dict[str, Any]], None]] = []
        self.on_frame: list[Callable[[FrameSlot], None]] = []  # in the compute thread
        # taps that must not wait (edge.live's mailbox): in the record thread, every frame
        # before its slot is freed, every JSON message; health_parts merge into health
        self.on_record: list[Callable[[FrameSlot], None]] = []
        self.on_json: list[Callable[[str, int, dict[str, Any]], None]] = []
        self.health_parts: list[Callable[[], dict[str, Any]]] = []
        self._stats_lock = threading.Lock()  # _lat and _recent: compute writes, health reads
        self._lat: dict[str, deque[float]] = {k: deque(maxlen=4096) for k in (*STAGES, "total")}
        self._recent: deque[tuple[float, float | None, float]] = deque(maxlen=64)
        self._seq = 0
        self._error: BaseException | None = None
        self._capture_done = threading.Event()
        # each loop's last unit of work (time.monotonic(); inf once it ended): the watchdog's
        self._stamps: dict[str, float] = dict.fromkeys(LOOPS, time.monotonic())
        self._set_state("calibrated", self.calibrated)
        if not self.calibrated:
            self.notices.post(WARNING, "uncalibrated: disparity only, no ranges")

    def _setup_calibration(self, cfg: Config, shape: tuple[int, int]) -> None:
        """Depth-band rectification (edge.geometry) when ``calibration.file`` is set: all
        bands' maps are built here; the band follows the target's median depth.

        Metric output (points, ranges) needs a real calibration: the file, or a source that
        knows its own rig (the simulator; a recording made calibrated). Without one the
        runtime records disparity only, and health says ``calibrated: false``."""
        self.rectifier = self.selector = None
        self.band_rigs: list[PinholeRig] = []
        self.calibrated = bool(cfg.calibration.file) or bool(
            getattr(self.source, "calibrated", False)
        )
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
        self._set_state("band", self.selector.band)

    def _band_of(self, slot: FrameSlot) -> int:
        """The band to rectify ``slot`` with when it has no recorded hint: the selector's,
        or, in a replay of a recording made before hints, the band whose rectified pinhole
        matches the frame's calibration record (the first such band, when bands share one)."""
        assert self.selector is not None and slot.info is not None
        recorded = getattr(self.source, "recorded_calibration", None)
        cal = recorded(slot.info.index) if recorded is not None else None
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
            if "hint" not in self._faults:  # once: a --set that misfits misfits every frame
                self.fault("hint", f"seq {slot.info.index}: {exc}; the frames before decide")
            return own
        # a depth band only where this config rectifies (and the recording did)
        depth = own.depth_band if rec.depth_band is None or sel is None else rec.depth_band
        return replace(rec, depth_band=depth)

    # -- shared state (any thread) -------------------------------------------------------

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

    def _set_state(self, key: str, value: Any) -> None:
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

    # -- loops ---------------------------------------------------------------------------

    def _reopen(self, stop: threading.Event, reason: str) -> None:
        """A live camera failed: say so, wait, close and open it again (counted)."""
        self.fault("camera", reason)
        stop.wait(1.0)
        if stop.is_set():
            return
        src = self.source
        try:
            src.close()
            src.open()
        except SourceError as exc:
            self.fault("camera", str(exc))

    def _capture(self, stop: threading.Event) -> None:
        src = self.source
        last_frame = time.monotonic()
        stall_s = getattr(src, "stall_s", self.cfg.camera.opencv.timeout_s)
        try:
            while not stop.is_set():
                self._stamps["capture"] = time.monotonic()  # a read returned (frame or not)
                slot = self.pool.get(timeout_s=0.5)
                if slot is None:
                    continue
                try:
                    info = src.read(slot.left, slot.right, timeout_s=0.5, colour=slot.colour)
                except EndOfStream:
                    self.pool.put(slot)
                    return
                except FrameError as exc:  # one bad frame (an unreadable file): skip it
                    self.pool.put(slot)
                    self.summary.frames_skipped += 1
                    n = self.summary.frames_skipped
                    self.fault("frames", f"{n} skipped, the last: {exc.reason}")
                    continue
                except SourceError as exc:
                    self.pool.put(slot)
                    if not src.live:
                        self.fault("camera", str(exc))
                        raise
                    self._reopen(stop, str(exc))
                    last_frame = time.monotonic()
                    continue
                if info is None:
                    self.pool.put(slot)
                    idle = time.monotonic() - last_frame
                    self._set_state("camera_idle_s", round(idle, 1))
                    if idle > stall_s:
                        self.fault("camera", f"no frame for over {stall_s:.1f} s")
                    continue
                last_frame = time.monotonic()
                self._set_state("camera_idle_s", 0.0)
                self.fault("camera", None)
                slot.info = info
                # when it was captured (the recording switch and photos go by it): a live
                # camera's own stamp, never later than now (a frame can wait in a driver's
                # buffer after a photo was asked); a file or a replay is captured when read
                now = self.clock_ns()
                slot.captured_ns = min(info.stamp_ns, now) if src.live else now
                slot.seq = self._seq
                self._seq += 1
                self.summary.frames_captured += 1
                while not self.capture_q.put(slot, timeout_s=0.5):
                    self._stamps["capture"] = time.monotonic()  # waiting on compute
                    if stop.is_set():
                        self.pool.put(slot)
                        return
        except BaseException as exc:  # pragma: no cover - reported by the supervisor
            self._error = exc
        finally:
            self._stamps["capture"] = math.inf  # ended: never stale
            self.capture_q.close()
            self._capture_done.set()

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
                self._set_state("band", new_band)
                self.publish(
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
        self._set_state("window", window["window"])
        self._set_state("window_px", window["window_px"])
        self._set_state("window_disp", window["window_disp"])
        slot.stats = {
            **slot.stats,
            **window,
            "timings_ms": {k: round(v * 1e3, 2) for k, v in timings.items()},
            "valid_ratio": round(valid_ratio, 4),
            "target_range_m": None if target_m is None else round(target_m, 3),
            "points": slot.n_points,
        }
        with self._stats_lock:
            for k, v in timings.items():
                self._lat.setdefault(k, deque(maxlen=4096)).append(v)
            self._recent.append((time.monotonic(), target_m, valid_ratio))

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
                self.compute(slot)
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

    def _record_loop(self) -> None:
        """The recorder's one thread: frames, JSON, photos. A frame is written when recording
        was on at its capture time, or when a photo asked before its capture waits for it
        (written durably: the photo is reported only once it is in the file)."""
        while True:
            self._stamps["record"] = time.monotonic()  # a frame written, or an idle wait
            self._drain_json()
            self.photos.expire()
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
                self.fault("taps", f"{type(exc).__name__}: {exc}")

    def _record(self, slot: FrameSlot) -> None:
        assert slot.info is not None
        photos = self.photos.take(slot.captured_ns)
        if self.sink is None:
            self.photos.finish([PhotoResult(r.token, False, reason="not recording")
                                for r in photos])  # fmt: skip
            return
        if not (photos or self.recording.at(slot.captured_ns)):
            return
        band = slot.stats.get("band")
        cal: PinholeRig | None = None
        if self.calibrated:
            cal = self.source.calibration if band is None else self.band_rigs[band]
        pose = None if self.vehicle is None else self.vehicle.pose_at(slot.info.stamp_ns)
        ok = False
        try:
            ok = bool(self.sink.write_frame(slot, cal, pose, durable=bool(photos)))
        except Exception as exc:  # the recorder reports its own state; keep computing
            self.fault("recorder", f"{type(exc).__name__}: {exc}")
        self._note_sink_status()
        st = self._sink_status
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
            self.publish("/camera/capture", capture)
        if results:
            self.photos.finish(results)

    def _sink_call(self, fn: Callable[[], Any]) -> None:
        try:
            fn()
        except Exception as exc:
            self.fault("recorder", f"{type(exc).__name__}: {exc}")
        self._note_sink_status()

    def _note_sink_status(self) -> None:
        """Refresh the recorder's status (record thread only); a stop becomes a notice."""
        assert self.sink is not None
        old = self._sink_status
        st = self.sink.status()
        self._sink_status = st
        state = st.get("state")
        if state != old.get("state") and state not in ("recording", "closed", None):
            self.notices.post(WARNING, f"recorder stopped: {_STOPPED.get(str(state), state)}")
            self.fault("recorder", f"{state}: {st.get('reason')}")

    def _drain_json(self) -> None:
        while self.json_topics:
            topic, stamp, obj = self.json_topics.popleft()
            if self.sink is not None:
                try:
                    self.sink.write_json(topic, stamp, obj)
                except Exception as exc:
                    self.fault("recorder", f"{type(exc).__name__}: {exc}")
            self._tap(self.on_json, topic, stamp, obj)

    # -- supervision ---------------------------------------------------------------------

    def health_snapshot(self) -> dict[str, Any]:
        now = time.monotonic()
        with self._stats_lock:
            recent = [r for r in self._recent if now - r[0] <= 5.0]
            lat = {k: round(1e3 * v[-1], 1) if v else None for k, v in self._lat.items()}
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
        for key in ("losses", "reopens"):  # a live camera's (edge.camera.sources.OpenCVSource)
            if hasattr(self.source, key):
                runtime[f"camera_{key}"] = int(getattr(self.source, key))
        if self.sink is not None:
            runtime["recorder"] = self._sink_status
        runtime.update(state)
        for part in self.health_parts:
            runtime.update(part())
        return self.health.snapshot(runtime)

    def _side_tick(self) -> None:
        if self.projector is not None:
            self.projector.follow(self.recording.is_set())
            self._set_state("projector", self.projector.publish())
        if self.vehicle is not None:  # sets and clears the link's faults too
            self._set_state("link", self.vehicle.supervise())

    def _close_side(self) -> None:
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
            threading.Thread(target=self._capture, args=(stop,), name="capture", daemon=True),
            threading.Thread(target=self._compute_loop, args=(stop,), name="compute", daemon=True),
            threading.Thread(target=self._record_loop, name="record", daemon=True),
        ]
        period = self.cfg.runtime.health_period_s
        next_health = time.monotonic()
        notifier: ServiceNotifier | None = None
        try:  # everything started from here on is closed in the finally, also on a failed start
            if self.projector is not None:
                self.projector.open()
                self.projector.follow(self.recording.is_set())
            if self.vehicle is not None:
                self.vehicle.start(_Report(self))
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
        s.recording = self.recording.changes()
        if self.sink is not None:
            st = self.sink.status()
            s.recorder = st
            s.files = list(st.get("files", []))
        if self._error is not None:
            raise self._error
        return s


__all__ = [
    "STAGES",
    "FrameSink",
    "RunSummary",
    "Runtime",
    "build_pipeline",
    "open_source",
    "warm_kernels",
]
