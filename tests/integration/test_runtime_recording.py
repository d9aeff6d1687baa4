"""What gets recorded is decided by capture time, and only what is in the file counts."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
from fakeclock import FakeClock

from edge.camera import SourceDefaults
from edge.core.config import Config, with_overrides
from edge.log.reader import open_recording
from edge.log.recorder import Recorder
from edge.log.schemas import DISPARITY
from edge.runtime.compose import build_runtime
from edge.runtime.pool import FrameSlot
from edge.runtime.sink import McapSink, open_sink


def _cfg(tmp_path: Path) -> Config:
    return with_overrides(
        Config(),
        {"stereo.cost": "census", "stereo.segment": False, "stereo.max_disp": 16,
         "stereo.median": 0, "camera.width": 64, "camera.height": 64,
         "camera.sim.realtime": False, "projector.port": "",
         "recorder.directory": str(tmp_path), "runtime.queue_frames": 3},
    )  # fmt: skip


def test_the_recording_window_is_applied_at_capture_time(tmp_path: Path) -> None:
    cfg = _cfg(tmp_path)
    out = tmp_path / "w.mcap"
    sink = open_sink(cfg, out)
    rt = build_runtime(cfg, sink=sink, frames=30)
    rt.set_recording(False, "before the window")
    captured: dict[int, int] = {}
    marks: dict[str, int] = {}

    def captured_up_to(seq: int) -> None:  # the queue holds frames captured before the switch
        deadline = time.monotonic() + 30.0
        while rt.capture.seq <= seq and time.monotonic() < deadline:
            time.sleep(0.005)

    def on_frame(slot: FrameSlot) -> None:  # compute thread: frames captured long before
        captured[slot.seq] = slot.captured_ns
        if slot.seq == 8:
            captured_up_to(11)
            rt.set_recording(True, "window opens")
            marks["on"] = rt.clock_ns()
        elif slot.seq == 20:
            captured_up_to(23)
            rt.set_recording(False, "window closes")
            marks["off"] = rt.clock_ns()

    rt.on_frame.append(on_frame)
    summary = rt.run()
    rec = open_recording(next(tmp_path.glob("w*.mcap")))
    seqs = sorted(f.seq for f in rec.frames({DISPARITY}))
    want = sorted(s for s, t in captured.items() if marks["on"] <= t < marks["off"])
    assert seqs == want, (seqs, want)
    # frames already queued when the window opened (captured before it) are not in it, and
    # those captured before it closed are, although they reached the recorder after
    assert seqs[0] > 11 and seqs[-1] >= 23
    assert summary.frames_recorded == len(seqs)


def test_frames_recorded_counts_only_frames_in_the_file(tmp_path: Path) -> None:
    """A sink that refuses writes (the recorder stopped): nothing is counted as recorded."""
    cfg = _cfg(tmp_path)

    class Refusing(McapSink):
        def write_frame(self, slot: Any, calibration: Any, pose: Any = None, *,
                        durable: bool = False) -> bool:  # fmt: skip
            return False

    sink = Refusing(
        Recorder(cfg.recorder, tmp_path, "r"),
        mount_xyz_m=cfg.camera.mount_xyz_m,
        mount_rpy_deg=cfg.camera.mount_rpy_deg,
    )
    summary = build_runtime(cfg, sink=sink, frames=5).run()
    assert summary.frames_processed == 5
    assert summary.frames_recorded == 0


def test_without_a_calibration_no_metric_output_is_made_up(tmp_path: Path) -> None:
    """A files (or live) source without calibration.file: disparity only, health says so."""
    import shutil

    from edge.log.schemas import LEFT_CALIBRATION, POINTS

    pairs = tmp_path / "pairs"
    cones = Path(__file__).resolve().parents[2] / "edge" / "data" / "middlebury2003_cones"
    for d in ("left", "right"):
        (pairs / d).mkdir(parents=True)
        for i in range(3):
            shutil.copy(cones / f"{d}.png", pairs / d / f"{i:03d}.png")
    cfg = with_overrides(
        _cfg(tmp_path),
        {"camera.source": "files", "camera.path": str(pairs), "camera.width": 450,
         "camera.height": 375, "stereo.max_disp": 64},
    )  # fmt: skip
    sink = open_sink(cfg, tmp_path / "u.mcap")
    rt = build_runtime(cfg, sink=sink)
    assert not rt.calibrated
    assert rt.notices.drain() == [(4, "uncalibrated: disparity only, no ranges")]
    points: list[int] = []
    rt.on_frame.append(lambda slot: points.append(slot.n_points))
    summary = rt.run()
    assert summary.frames_recorded == 3 and points == [0, 0, 0]
    assert rt.last_health["calibrated"] is False
    assert rt.last_health["target_range_m"] is None
    rec = open_recording(next(tmp_path.glob("u*.mcap")))
    frames = list(rec.frames({DISPARITY, POINTS, LEFT_CALIBRATION}))
    assert len(frames) == 3
    assert all(f.disparity is not None for f in frames)
    assert all(f.calibration is None for f in frames)  # no invented focal length or baseline
    assert all(f.points is None or len(f.points) == 0 for f in frames)


def test_the_simulated_rig_is_calibrated_by_construction(tmp_path: Path) -> None:
    cfg = with_overrides(_cfg(tmp_path), {"camera.width": 160, "camera.height": 120,
                                          "stereo.max_disp": 32})  # fmt: skip
    rt = build_runtime(cfg, frames=3)
    points: list[int] = []
    rt.on_frame.append(lambda slot: points.append(slot.n_points))
    rt.run()
    assert rt.calibrated and rt.notices.drain() == []
    assert min(points) > 0


def test_the_runtime_takes_the_penalty_rule_from_its_config(tmp_path: Path) -> None:
    """`stereo.penalties = "guided"`: the runtime's matcher runs MC-CNN's image-guided rule
    with the cost's tuned settings (edge.pipeline.default_params), and it changes the map."""
    from edge.pipeline import default_params

    maps = {}
    for rule in ("uniform", "guided"):
        over = {"stereo.penalties": rule, "camera.width": 160, "camera.height": 120,
                "stereo.max_disp": 32}  # fmt: skip
        cfg = with_overrides(_cfg(tmp_path), over)
        rt = build_runtime(cfg, frames=2)
        assert rt.pipeline.matcher.params == default_params("census", rule)
        out: list[Any] = []
        rt.on_frame.append(lambda slot, out=out: out.append(slot.disparity.copy()))
        rt.run()
        maps[rule] = out[-1]
    assert maps["uniform"].shape == maps["guided"].shape
    assert not np.array_equal(maps["uniform"], maps["guided"], equal_nan=True)


class _Camera(SourceDefaults):
    """A live camera driven by the test: each frame comes with its capture stamp, and the
    runtime's clock reads its arrival time once it is delivered (a frame that waited in a
    driver's buffer arrives after it was captured)."""

    name, live, calibrated = "scripted", True, False
    stall_s = Config().camera.opencv.timeout_s  # the runtime's (camera.opencv.timeout_s)

    def __init__(self, size: tuple[int, int], clock: FakeClock) -> None:
        import queue

        from edge.camera import PinholeRig

        self.size, self.clock = size, clock
        self.calibration = PinholeRig.default(size)
        self.frames: queue.Queue[tuple[np.ndarray, int, int] | None] = queue.Queue()
        self.n = 0

    def open(self) -> None: ...

    def close(self) -> None: ...

    def read(self, left: np.ndarray, right: np.ndarray, timeout_s: float,
             colour: np.ndarray | None = None) -> Any:  # fmt: skip
        import queue

        from edge.camera import EndOfStream, FrameInfo, grey_to_colour

        try:
            item = self.frames.get(timeout=timeout_s)
        except queue.Empty:
            return None
        if item is None:
            raise EndOfStream
        img, stamp_ns, arrives_ns = item
        left[...] = img
        right[...] = np.roll(img, -4, axis=1)
        grey_to_colour(left, colour)
        self.clock.t_ns = arrives_ns
        self.n += 1
        return FrameInfo(stamp_ns, self.n - 1)


def test_a_photo_is_the_first_frame_captured_after_the_command(tmp_path: Path) -> None:
    """Issue 25 item 5: a frame captured 0.23 s before the command and delivered after it is
    not the photo; the next frame, captured after the command, is (explicit stamps and an
    injected clock: no race with the wall clock)."""
    cfg = _cfg(tmp_path)
    t0 = 1_800_000_000 * 10**9
    clock = FakeClock(t0)  # the runtime's clock (Unix ns)
    cam = _Camera((64, 64), clock)
    rt = build_runtime(cfg, source=cam, sink=open_sink(cfg, tmp_path / "p.mcap"), clock_ns=clock)
    rt.set_recording(False, "photos only")
    asked = t0 + 10**9
    clock.t_ns = asked
    rt.photos.request_photo(7)  # stamped by the runtime's clock: when the command came
    img = np.random.default_rng(0).integers(0, 256, (64, 64), dtype=np.uint8)
    ms = 10**6
    cam.frames.put((img, asked - 230 * ms, asked + 20 * ms))  # captured before, arrives after
    cam.frames.put((img, asked + 50 * ms, asked + 60 * ms))  # captured after the command
    cam.frames.put(None)
    summary = rt.run()
    (result,) = rt.photos.poll_photos()
    assert result.ok, result
    assert result.stamp_ns == asked + 50 * ms >= asked  # the moment asked, or after it
    assert result.file_url.endswith("#seq=1")
    rec = open_recording(summary.files[0])
    assert [(f.seq, f.stamp_ns) for f in rec.frames({DISPARITY})] == [(1, asked + 50 * ms)]
    assert summary.frames_processed == 2 and summary.frames_recorded == 1
