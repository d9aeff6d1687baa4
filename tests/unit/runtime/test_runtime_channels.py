"""edge.runtime.channels: the objects the runtime shares with its side loops."""

from __future__ import annotations

import threading

from fakeclock import FakeClock

from edge.runtime.channels import NoticeBoard, PhotoDesk, RecordingSwitch


def test_switch_answers_by_capture_time() -> None:
    clock = FakeClock(100)
    seen: list[bool] = []
    sw = RecordingSwitch(False, clock, on_change=seen.append)
    assert not sw.at(50) and not sw.is_set()
    clock.t_ns = 200
    assert sw.set(True, "depth window")
    assert not sw.set(True, "again")  # no change, no listener call
    clock.t_ns = 300
    assert sw.set(False, "surfaced")
    assert [sw.at(t) for t in (150, 199, 200, 250, 299, 300, 400)] == [
        False, False, True, True, True, False, False,
    ]  # fmt: skip
    assert seen == [True, False]
    assert sw.reason == "surfaced"


def test_switch_history_is_bounded_and_keeps_the_state_of_old_frames() -> None:
    clock = FakeClock(0)
    sw = RecordingSwitch(True, clock, history=4)
    for i in range(1, 11):  # 10 changes, 4 kept
        clock.t_ns = i * 10
        sw.set(i % 2 == 0, "toggle")
    assert len(sw._since) == 4
    assert sw.at(100) is True and sw.at(95) is False
    assert sw.at(75) is False  # before the kept history: the state the oldest kept change left


def test_photo_desk_serves_frames_captured_after_the_request() -> None:
    clock = FakeClock(1_000)
    desk = PhotoDesk(clock)
    desk.request_photo(7)
    assert desk.take(999) == []  # a frame captured before the request does not serve it
    got = desk.take(1_000)
    assert [r.token for r in got] == [7]
    assert desk.take(2_000) == [] and desk.pending() == 0


def test_photo_desk_has_no_timeout_of_its_own_the_camera_cancels() -> None:
    """The camera component owns a photo's one timeout: the desk keeps a request however
    long no frame comes (hours on its clock), until the camera cancels it; then no frame
    serves it and nothing is reported of it."""
    clock = FakeClock(0)
    desk = PhotoDesk(clock)
    desk.request_photo(1)
    clock.t_ns = 500_000_000
    desk.request_photo(2)
    clock.t_ns = 3600 * 10**9
    assert desk.poll_photos() == [] and desk.pending() == 2  # no "no frame" of its own
    desk.cancel_photo(1)
    desk.cancel_photo(99)  # not (or no longer) pending: nothing to do
    assert desk.pending() == 1 and desk.poll_photos() == []
    assert [r.token for r in desk.take(clock.t_ns)] == [2]  # 1 is served by no frame
    desk.request_photo(3)
    desk.fail_all("recording ended")
    assert [(r.token, r.reason) for r in desk.poll_photos()] == [(3, "recording ended")]
    assert desk.poll_photos() == []


def test_notice_board_is_bounded_and_drains_in_order() -> None:
    nb = NoticeBoard(capacity=3)
    for i in range(5):
        nb.post(6, f"n{i}")
    assert nb.drain() == [(6, "n2"), (6, "n3"), (6, "n4")]
    assert nb.drain() == []


def test_switch_is_safe_under_concurrent_use() -> None:
    import time

    sw = RecordingSwitch(False, time.time_ns, history=8)
    errors: list[BaseException] = []

    def flip() -> None:
        try:
            for i in range(20_000):
                sw.set(i % 2 == 0, "flip")
        except BaseException as exc:  # pragma: no cover - the failure being tested for
            errors.append(exc)

    def read() -> None:
        try:
            for _ in range(20_000):
                sw.at(time.time_ns())
        except BaseException as exc:  # pragma: no cover
            errors.append(exc)

    ts = [threading.Thread(target=flip), threading.Thread(target=read)]
    for t in ts:
        t.start()
    for t in ts:
        t.join()
    assert errors == []


def test_photo_desk_beyond_capacity_fails_at_once() -> None:
    desk = PhotoDesk(FakeClock(0), capacity=2)
    for token in range(4):
        desk.request_photo(token)
    assert desk.pending() == 2
    assert [(r.token, r.ok, r.reason) for r in desk.poll_photos()] == [(2, False, "busy"),
                                                                (3, False, "busy")]  # fmt: skip
