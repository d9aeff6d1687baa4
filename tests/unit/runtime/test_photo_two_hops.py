"""A photo request crosses two objects, the MAVLink camera component and the runtime's photo
desk, and has one timeout, the camera's ``photo_timeout_s`` (issue 27 item 4).

Real parts: the Camera Protocol state machine, the PhotoDesk and the record thread
(RecordLoop.run in its own thread) on one injected clock; the sink is a writer that takes
as long as the test says on that clock. Before, the desk failed a request no frame had
served after 4 s of its own while the camera waited 5: a frame captured at 4.5 s was "no
frame" to the ground station. These fail if a second timeout comes back anywhere on the way.
"""

from __future__ import annotations

import shutil
import threading
import time
from collections import deque
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest
from fakeclock import FakeClock

from edge.camera import FrameInfo
from edge.runtime.channels import NoticeBoard, PhotoDesk, RecordingSwitch
from edge.runtime.pool import FrameSlot, SlotPool, SlotQueue
from edge.runtime.record import RecordLoop
from firmware_interface.mavlink import messages as M
from firmware_interface.mavlink.camera import CameraConfig, CameraProtocol

T0 = 1_800_000_000 * 10**9  # the runtime's clock (Unix ns) at the command
CONFIG = CameraConfig(component_id=100)
OLD_DESK_TIMEOUT_S = 4.0  # the desk's own timeout before issue 27


class _Device:
    """Storage of a real folder; continuous recording is not what is tested here."""

    def __init__(self, root: Path) -> None:
        self.root = root

    def storage(self) -> M.StorageInfo:
        du, mib = shutil.disk_usage(self.root), 2**20
        return M.StorageInfo(du.total / mib, du.used / mib, du.free / mib)

    def start_video(self) -> None: ...

    def stop_video(self) -> None: ...


class _SlowSink:
    """A FrameSink whose write takes ``write_s`` on the injected clock (a slow disk)."""

    def __init__(self, clock: FakeClock, file: Path) -> None:
        self.clock, self.file = clock, file
        self.write_s = 0.0
        self.writes: list[tuple[int, bool]] = []  # (seq, durable)

    def write_frame(self, slot: FrameSlot, calibration: Any, pose: Any = None, *,
                    durable: bool = False) -> bool:  # fmt: skip
        self.clock.advance(self.write_s)
        self.writes.append((slot.seq, durable))
        return True

    def write_json(self, topic: str, stamp_ns: int, obj: dict[str, Any]) -> None: ...

    def poll(self) -> None: ...

    def status(self) -> dict[str, Any]:
        return {"state": "recording", "file": str(self.file)}

    def close(self) -> None: ...


class _Rig:
    """Camera -> desk <- record thread, all on one FakeClock."""

    def __init__(self, tmp: Path) -> None:
        self.clock = FakeClock(T0)
        self.desk = PhotoDesk(self.clock)
        self.cam = CameraProtocol(_Device(tmp), photos=self.desk, config=CONFIG)
        self.sink = _SlowSink(self.clock, tmp / "run.mcap")
        self.pool = SlotPool(3, (8, 8), 4)
        self.queue = SlotQueue(2, self.pool, drop_oldest=False)
        self.stamps: dict[str, float] = {"record": time.monotonic()}
        self.published: list[tuple[str, dict[str, Any]]] = []
        self.record = RecordLoop(
            self.sink, self.queue, self.pool, photos=self.desk,
            recording=RecordingSwitch(False, self.clock),  # photos only
            notices=NoticeBoard(), json_topics=deque(),
            report=SimpleNamespace(publish=lambda t, o, s=None: self.published.append((t, o)),
                                   fault=lambda k, m: None),
            summary=SimpleNamespace(frames_recorded=0), stamps=self.stamps,
            rig_of=lambda _slot: None, pose_at=lambda _ns: None,
        )  # fmt: skip
        self.thread = threading.Thread(target=self.record.run, daemon=True)
        self.thread.start()

    def now_s(self) -> float:
        return self.clock.seconds()

    def go_round(self, times: int = 2) -> None:
        """Let the record thread go round its loop (where a desk timeout would run)."""
        for _ in range(times):
            seen = self.stamps["record"]
            deadline = time.monotonic() + 30.0
            while self.stamps["record"] == seen:
                assert time.monotonic() < deadline, "the record thread does not go round"
                time.sleep(0.01)

    def frame(self, seq: int, captured_ns: int) -> None:
        slot = self.pool.get(timeout_s=5.0)
        assert slot is not None
        slot.seq, slot.captured_ns = seq, captured_ns
        slot.info = FrameInfo(captured_ns, seq)
        assert self.queue.put(slot, timeout_s=5.0)

    def settle(self) -> None:
        """Wait until the record thread handed every slot back (each frame dealt with)."""
        deadline = time.monotonic() + 30.0
        while len(self.queue) or len(self.pool._free) < len(self.pool.slots):
            assert time.monotonic() < deadline, "the record thread does not take the frames"
            time.sleep(0.01)

    def photos(self) -> list[M.CameraImageCaptured]:
        """The camera's ticks until it reports a photo (it polls the desk itself)."""
        deadline = time.monotonic() + 30.0
        while True:
            out = self.cam.tick(self.now_s())
            got = [o for o in out if isinstance(o, M.CameraImageCaptured)]
            if got or time.monotonic() > deadline:
                return got
            time.sleep(0.01)

    def close(self) -> None:
        self.queue.close()
        self.thread.join(timeout=30.0)
        assert not self.thread.is_alive()


@pytest.fixture
def rig(tmp_path: Path) -> Any:
    r = _Rig(tmp_path)
    yield r
    r.close()


def _ask(rig: _Rig) -> None:
    shot = M.CommandLong(255, 190, 1, 100, M.CMD_IMAGE_START_CAPTURE, (0, 0, 1, 1, 0, 0, 0))
    acks = [o.result for o in rig.cam.handle(shot, rig.now_s()) if isinstance(o, M.CommandAck)]
    assert acks == [M.RESULT_ACCEPTED]
    assert rig.cam.tick(rig.now_s()) == [] and rig.desk.pending() == 1  # asked the desk itself


@pytest.mark.parametrize(
    ("frame_after_s", "write_s"),
    [(4.5, 0.0), (0.1, 4.5)],  # a frame that comes late; a write that takes long
    ids=["late-frame", "slow-write"],
)
def test_a_photo_done_before_the_one_timeout_succeeds(
    rig: _Rig, frame_after_s: float, write_s: float
) -> None:
    assert frame_after_s + write_s > OLD_DESK_TIMEOUT_S
    assert frame_after_s + write_s < CONFIG.photo_timeout_s  # the one timeout
    _ask(rig)
    rig.clock.advance(frame_after_s)
    rig.go_round()  # a timeout of the record side's own would have fired by now
    assert rig.cam.tick(rig.now_s()) == [] and rig.desk.pending() == 1
    rig.sink.write_s = write_s
    rig.frame(42, rig.clock())
    (p,) = rig.photos()
    assert (p.capture_result, p.image_index) == (1, 0)
    assert p.file_url == f"file://{rig.sink.file.resolve()}#seq=42"
    assert rig.sink.writes == [(42, True)]  # durably written before it was reported
    assert rig.published[0][0] == "/camera/capture" and rig.cam.next_index == 1


def test_no_frame_within_the_one_timeout_fails_and_no_later_frame_serves_it(
    rig: _Rig,
) -> None:
    _ask(rig)
    rig.clock.advance(CONFIG.photo_timeout_s - 0.01)
    rig.go_round()
    assert rig.cam.tick(rig.now_s()) == [] and rig.desk.pending() == 1
    rig.clock.advance(0.01)
    out = rig.cam.tick(rig.now_s())
    assert [(o.capture_result, o.image_index) for o in out
            if isinstance(o, M.CameraImageCaptured)] == [(0, -1)]  # fmt: skip
    assert [o.text for o in out if isinstance(o, M.StatusText)] == [
        "auv-edge photo failed: no frame"
    ]
    assert rig.desk.pending() == 0  # the camera cancelled it at the desk
    rig.frame(43, rig.clock() + 1)
    rig.settle()
    assert rig.sink.writes == [] and rig.desk.poll_photos() == []  # not a photo after all
    assert rig.cam.tick(rig.now_s()) == [] and rig.cam.next_index == 0
