"""kill -9 while recording: the file reads in stream mode up to ~1 s before, recover indexes it."""

from __future__ import annotations

import os
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from edge.core.errors import TruncatedRecordingError
from edge.log.reader import open_recording
from edge.log.recover import recover

CHILD = Path(__file__).with_name("log_kill9_child.py")
REPO = Path(__file__).resolve().parents[3]


@pytest.mark.realtime
def test_kill9_loses_about_one_second(tmp_path: Path) -> None:
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.Popen(
        [sys.executable, str(CHILD), str(tmp_path), "20"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env,
    )  # fmt: skip
    assert proc.stdout is not None
    try:
        ready, _, _ = select.select([proc.stdout], [], [], 60.0)
        if not ready:
            pytest.fail("the recording child did not start within 60 s")
        assert proc.stdout.readline().strip() == b"ready"
        time.sleep(3.0)
        assert proc.poll() is None, proc.stderr.read().decode() if proc.stderr else ""
        kill_ns = time.time_ns()
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=30)
        for pipe in (proc.stdout, proc.stderr):
            if pipe is not None:
                pipe.close()
    assert proc.returncode == -signal.SIGKILL
    (path,) = tmp_path.glob("k*.mcap")
    with pytest.raises(TruncatedRecordingError):
        open_recording(path)
    live = open_recording(path, stream=True)
    frames = list(live.frames(topics=()))
    assert len(frames) >= 10
    loss_s = (kill_ns - frames[-1].stamp_ns) / 1e9
    print(f"kill -9 loss window: {loss_s:.3f} s ({len(frames)} frames kept)")
    # the open chunk (closed once 1 s old, chunk_flush_s in the child) and a frame at 20 Hz:
    # 1.05 s; 3x for a child the scheduler held back just before the kill
    assert loss_s < 3 * 1.05
    rep = recover(path, tmp_path / "fixed.mcap")
    fixed = open_recording(tmp_path / "fixed.mcap")
    assert fixed.indexed
    assert fixed.message_counts() == live.message_counts()
    assert rep.messages == sum(live.message_counts().values())
    assert fixed.config == {"child": True}
