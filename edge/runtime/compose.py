"""The composition root: a runtime built from a config, the one way every command builds it.

    run = open_run(cfg, output=Path("dive.mcap"), frames=60)   # sink, runtime, live view
    summary = run.run(threading.Event())
    rt = build_runtime(cfg, sink=sink, frames=3)                # tests: a sink of their own

What is built here, from the config's sections:

- the frame source (:func:`open_source`, ``[camera]``; ``auv-edge doctor`` opens the same);
- the stereo pipeline (:func:`build_pipeline`, ``[stereo]``: its kernels loaded first by
  :func:`warm_kernels`), or a kept one (a fleet worker's) checked against the source;
- the :class:`~edge.runtime.app.Runtime` (its threads and their supervision; the compute
  stage, edge.runtime.compute, builds ``[calibration]``, ``[texture]`` and ``[points]``);
- the side loops (``[projector]``: edge.control.projector, ``[mavlink]``: edge.runtime.side),
  which see only the runtime's channels and its report;
- the sink (``[recorder]``: edge.runtime.sink.open_sink) and the live view's taps
  (``[live]``: :func:`attach_live`), in :func:`open_run`.

``auv-edge run`` and ``replay`` (edge.commands.runtime), the fleet worker (edge.fleet.work),
``auv-edge live`` (:func:`live_server`) and ``auv-edge doctor`` (:func:`open_source`) all
build through this module.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from edge.camera import StereoSource
from edge.core.config import Config
from edge.core.memory import release_library_pages
from edge.runtime.app import Runtime
from edge.runtime.record import FrameSink
from edge.runtime.summary import RunSummary

if TYPE_CHECKING:
    from edge.core.config import StereoConfig
    from edge.live.server import LiveServer
    from edge.pipeline import StereoPipeline
    from edge.runtime.sink import McapSink

log = logging.getLogger("edge.runtime")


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
            stall_s=cam.opencv.timeout_s,  # the fault's, as for every live source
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
    st: StereoConfig,
    shape: tuple[int, int],
    strips: int | None = None,
    *,
    measured: bool = False,
) -> StereoPipeline:
    """The stereo stages of ``[stereo]`` for frames of ``shape`` (H, W): models read and
    checked, every buffer allocated (seconds with the CNN: build once, reuse). ``strips``:
    the SGM strips (None: ``stereo.strips``, whose 0 is Numba's thread count).
    ``measured``: the target is measured in the frame (``measure.live``): the stereo
    searches the segmenter's mask grown by ``edge.pipeline.MEASURE_GROW``."""
    from edge.pipeline import MEASURE_GROW, StereoPipeline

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
        target_grow=MEASURE_GROW if measured else 0.0,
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


def _pipeline_for(
    cfg: Config, source: StereoSource, pipeline: StereoPipeline | None
) -> StereoPipeline:
    """``pipeline`` checked against the source, or one built for it; reset either way."""
    from edge.core.errors import ConfigError, ShapeMismatchError

    H, W = source.size
    st = cfg.stereo
    if st.max_disp - st.min_disp > W:  # the frames' width: a files folder's own, say
        raise ConfigError(
            "stereo.max_disp",
            f"{st.max_disp - st.min_disp} disparities exceed the {W} px wide frames of "
            f"the {source.name} source; set stereo.max_disp <= {W + st.min_disp}",
        )
    if pipeline is None:
        # the kernels loaded before the buffers exist, and LLVM's pages (70-100 MB from
        # Numba's import, ~55 more from loading them) released: the start-up peak is the
        # buffers', not the buffers' plus the compiler's (edge.core.memory)
        try:
            warm_kernels(cfg.stereo)
            release_library_pages()
            pipeline = build_pipeline(cfg.stereo, (H, W), measured=cfg.measure.live)
        except ValueError as exc:  # the kernels' own check (a workspace too small): say so
            raise ConfigError("stereo", f"cannot match {W}x{H} frames: {exc}") from exc
    elif tuple(pipeline.shape) != (H, W):
        raise ShapeMismatchError("the given pipeline vs the source", pipeline.shape, (H, W))
    elif (pipeline.target_grow > 0) != cfg.measure.live:
        # a kept pipeline (a fleet worker's) built for the other setting: its disparity
        # would not be this config's (the measured search is grown)
        raise ConfigError(
            "measure.live",
            f"is {str(cfg.measure.live).lower()} but the given pipeline was built with "
            f"target_grow {pipeline.target_grow} (build it with measured={cfg.measure.live})",
        )
    pipeline.reset_feedback()  # a kept pipeline (a fleet worker's) starts as a new one
    if st.levels == 0:
        log.info("stereo: %d levels for %dx%d x %d (stereo.levels = 0: by the frame)",
                 pipeline.levels, W, H, st.max_disp - st.min_disp)  # fmt: skip
    return pipeline


def _side_loops(rt: Runtime, cfg: Config) -> None:
    """The projector and the vehicle link, as ``[projector]`` and ``[mavlink]`` ask; each
    sees the runtime's channels and its report, never the runtime."""
    H, W = rt.source.size
    report = rt.report
    if cfg.projector.port:
        from edge.control.projector import ProjectorLoop

        pc = cfg.projector
        try:
            rt.projector = ProjectorLoop(
                pc.port, pc.intensity_pct, pc.pattern_id, pc.keepalive_s,
                report=report, clock_ns=rt.clock_ns,
            )  # fmt: skip
        except (OSError, ValueError) as exc:  # no pty, a bad URL: run without it
            rt.fault("projector", f"{pc.port}: {exc}")
    if cfg.mavlink.url:
        from edge.runtime.side import RuntimeBackend, VehicleLink

        backend = RuntimeBackend(
            switch=rt.recording,
            photos=rt.photos,
            notices=rt.notices,
            health=rt.health_board,
            report=report,
            healthy=rt.healthy,
            recording_dir=cfg.recorder.directory,
        )
        rt.vehicle = VehicleLink(cfg.mavlink, (H, W), backend, clock_ns=rt.clock_ns)


def build_runtime(
    cfg: Config,
    *,
    source: StereoSource | None = None,
    sink: FrameSink | None = None,
    frames: int | None = None,
    clock_ns: Callable[[], int] = time.time_ns,
    pipeline: StereoPipeline | None = None,
) -> Runtime:
    """A runtime with every stage built from ``cfg`` (all buffers allocated), ready to
    ``run()``. ``source`` None: :func:`open_source`; ``sink`` None: nothing recorded;
    ``frames``: stop after this many processed frames; ``pipeline``: one built by
    :func:`build_pipeline` from this config's ``[stereo]`` for the source's size, kept across
    runs (a fleet worker's: its ONNX sessions and matcher are built once), None builds it.
    On failure what was started is ended (a source opened here is closed), then it raises."""
    from edge.core.memory import pin_malloc

    pin_malloc()  # large blocks from mmap: the heap does not creep (see edge.core.memory)
    src = source if source is not None else open_source(cfg, frames)
    rt: Runtime | None = None
    try:
        pipe = _pipeline_for(cfg, src, pipeline)
        rt = Runtime(cfg, source=src, pipeline=pipe, sink=sink, frames=frames, clock_ns=clock_ns)
        _side_loops(rt, cfg)
    except BaseException:
        # a bad model, calibration or port after the source started: end what was started
        # (the sim's process and shared memory), then say why
        if rt is not None:
            rt.close_side()
        if source is None:
            src.close()
        raise
    return rt


class _Recording:
    """edge.live.server.Commands over the runtime's recording switch (never waits)."""

    def __init__(self, set_recording: Any) -> None:
        self.set_recording = set_recording


def live_server(
    cfg: Config, shape: tuple[int, int], max_disp: float, commands: Any = None
) -> LiveServer:
    """The live view's server (edge.live, ``[live]``) for frames of ``shape`` (H, W)."""
    from edge.live.server import LiveServer

    return LiveServer(cfg.live, shape, max_disp=max_disp, commands=commands)


def attach_live(rt: Runtime, cfg: Config) -> LiveServer:
    """A started :class:`edge.live.server.LiveServer` fed by the runtime ``rt``'s record
    thread (frames, JSON) and reporting into its health; commands (with ``[live]
    allow_commands``) reach only ``rt.set_recording``. The caller closes it."""
    from edge.log.schemas import MEASUREMENT
    from edge.runtime.sink import measurement_bytes

    live = live_server(cfg, rt.source.size, cfg.stereo.max_disp, _Recording(rt.set_recording))
    box = live.mailbox
    measured = cfg.measure.live

    def frame(slot: Any) -> None:
        n = slot.n_points
        stamp = slot.info.stamp_ns if slot.info is not None else slot.captured_ns
        box.put_frame(slot.colour, slot.disparity, slot.xyz[:n], slot.rgb[:n], slot.seq, stamp)
        if measured:  # the frame's axes and lengths, as the recording's /stereo/measurement
            box.put_message(MEASUREMENT, stamp, measurement_bytes(slot, stamp))
        live.notify()

    def message(topic: str, stamp_ns: int, obj: dict[str, Any]) -> None:
        box.put_json(topic, stamp_ns, obj)
        live.notify()

    rt.on_record.append(frame)
    rt.on_json.append(message)
    rt.health_parts.append(live.stats)
    live.start()
    return live


class Run:
    """A built runtime with its sink and live view (:func:`open_run`)."""

    def __init__(self, runtime: Runtime, sink: McapSink | None, live: LiveServer | None) -> None:
        self.runtime, self.sink, self.live = runtime, sink, live

    def run(
        self,
        stop: threading.Event | None = None,
        *,
        duration_s: float | None = None,
        progress: Callable[[RunSummary, dict[str, Any]], None] | None = None,
    ) -> RunSummary:
        """:meth:`Runtime.run`; then the live view is closed. A run that failed before its
        first frame (the source's first read, a port) leaves no file, so a retry can use the
        same ``-o``; a run that captured frames keeps its recording."""
        try:
            return self.runtime.run(stop, duration_s=duration_s, progress=progress)
        except BaseException:
            if self.sink is not None and self.runtime.summary.frames_captured == 0:
                self.sink.remove_if_empty()
            raise
        finally:  # run() closes everything it started, also when starting fails
            if self.live is not None:
                self.live.close()


def open_run(
    cfg: Config,
    *,
    output: Path | None = None,
    record: bool = True,
    source: StereoSource | None = None,
    frames: int | None = None,
    pipeline: StereoPipeline | None = None,
    live: bool | None = None,
) -> Run:
    """The sink (``record``: edge.runtime.sink.open_sink, files where ``output`` says), the
    runtime (:func:`build_runtime`) and, with ``live`` (None: ``[live] enabled``), the live
    view's taps. On failure nothing is left: no file (a retry can use the same name), the
    source closed (also a given one), then it raises."""
    sink = rt = None
    try:
        if record:
            from edge.runtime.sink import open_sink

            sink = open_sink(cfg, output)
        rt = build_runtime(cfg, source=source, sink=sink, frames=frames, pipeline=pipeline)
        server = attach_live(rt, cfg) if (cfg.live.enabled if live is None else live) else None
    except BaseException:  # rt.run() closes what it started; before it, close here
        if sink is not None:
            sink.remove_if_empty()  # a failed start leaves no file (the retry's name)
        src = rt.source if rt is not None else source
        if src is not None:
            src.close()
        raise
    return Run(rt, sink, server)


__all__ = [
    "Run",
    "attach_live",
    "build_pipeline",
    "build_runtime",
    "live_server",
    "open_run",
    "open_source",
    "warm_kernels",
]
