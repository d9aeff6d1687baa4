"""A camera that goes away and comes back, through the runtime's own capture loop: a real
cv2.VideoCapture (a video file taken as a camera) is lost, cannot be reopened while it is
gone, and delivers again once it is back, without restarting; the fault clears."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from edge.camera.sources import OpenCVSource
from edge.core.config import Config, with_overrides
from edge.runtime.compose import build_runtime

H, W = 120, 160


def _camera_file(path: Path, frames: int) -> None:
    """Side-by-side MJPG: a textured left half and the same shifted by 6 px on the right."""
    rng = np.random.default_rng(5)
    left = rng.integers(0, 256, (H // 4, W // 4, 3), dtype=np.uint8).repeat(4, 0).repeat(4, 1)
    frame = np.concatenate([left, np.roll(left, -6, axis=1)], axis=1)
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (2 * W, H))
    assert vw.isOpened()
    for _ in range(frames):
        vw.write(frame)
    vw.release()


def _wait(what: str, cond: Callable[[], bool], deadline_s: float = 90.0) -> None:
    deadline = time.monotonic() + deadline_s
    while not cond():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.05)


def test_lost_camera_is_reopened_and_frames_flow_again(tmp_path: Path) -> None:
    path = tmp_path / "video0.avi"
    _camera_file(path, 30)  # 3 s at 10 fps, then the "camera" stops delivering
    src = OpenCVSource(
        str(path), "", (H, W), fps=10.0, pair_tolerance_ms=10.0, stall_s=5.0, playback=False
    )
    cfg = with_overrides(
        Config(),
        {"stereo.cost": "census", "stereo.segment": False, "stereo.max_disp": 32,
         "camera.width": W, "camera.height": H, "projector.port": "",
         "runtime.health_period_s": 0.1},
    )  # fmt: skip
    rt = build_runtime(cfg, source=src)
    healths: list[dict[str, Any]] = []
    rt.on_health.append(healths.append)
    stop = threading.Event()
    result: list[Any] = []
    runner = threading.Thread(target=lambda: result.append(rt.run(stop)), name="run")
    runner.start()
    try:
        _wait("the first frames", lambda: rt.summary.frames_processed >= 3)
        path.rename(tmp_path / "unplugged.avi")  # the open capture plays on to its end
        _wait(
            "a failed reopen",
            lambda: any("cannot open" in h["faults"].get("camera", "") for h in healths),
        )
        assert src.losses >= 1 and rt.summary.frames_captured > 0
        gone_at, h_at = rt.summary.frames_captured, len(healths)
        (tmp_path / "unplugged.avi").rename(path)  # plugged back in
        _wait(
            "frames after the reopen",
            lambda: (
                rt.summary.frames_processed >= gone_at + 3
                and any("camera" not in h["faults"] for h in healths[h_at:])
            ),
        )
        assert src.reopens >= 1
    finally:
        stop.set()
        runner.join(60.0)
    assert not runner.is_alive() and result, "the run did not end"
    summary = result[0]
    assert summary.frames_processed >= gone_at + 3
    # every camera fault names the device, and a long outage is one fault, not one per retry
    camera = [f for f in summary.faults if f.startswith("camera:")]
    assert camera and all(str(path) in f for f in camera)
    assert len(camera) <= 2 + 2 * (src.losses + src.reopens)
