"""edge.runtime.notify: the READY / STATUS / WATCHDOG decisions on a hand-made progress and
clock, and the sd_notify socket from the environment (a real AF_UNIX datagram socket)."""

from __future__ import annotations

import math
import os
import socket
from pathlib import Path

import pytest
from fakeclock import FakeClock

from edge.runtime.notify import Progress, ServiceNotifier


def _notifier(snap: list[Progress], clock: FakeClock, watchdog_s: float | None = 4.0):
    sent: list[str] = []
    n = ServiceNotifier(lambda: snap[0], sent.append, watchdog_s=watchdog_s, clock=clock.seconds)
    return n, sent


def test_ready_once_after_the_first_frame_then_pings_while_all_loops_progress() -> None:
    clock = FakeClock.at(100.0)
    fresh = dict.fromkeys(("capture", "compute", "record"), 100.0)
    snap = [Progress(fresh, 0)]
    n, sent = _notifier(snap, clock)
    assert n.period_s == 2.0  # half the interval
    d = n.step()
    assert not d.ready and not d.ping
    assert sent[-1] == "STATUS=starting: waiting for the first frame"
    snap[0] = Progress(fresh, 1)
    clock.set(101.0)
    assert n.step().ready and sent[-1].split("\n")[0] == "READY=1"
    assert sent[-1].endswith("WATCHDOG=1")
    snap[0] = Progress(fresh, 11)
    clock.set(103.0)
    d = n.step()
    assert not d.ready and d.ping  # READY only once
    assert "STATUS=running: 3.67 frames/s, 11 frames" in sent[-1]  # 11 frames in 3 s


def test_a_stale_loop_stops_the_pings_and_an_ended_one_never_does() -> None:
    clock = FakeClock.at(100.0)
    stamps = {"capture": 100.0, "compute": 100.0, "record": 100.0}
    snap = [Progress(stamps, 5)]
    n, sent = _notifier(snap, clock)
    clock.set(104.0)  # exactly the interval: still fresh
    assert n.step().ping
    clock.set(104.5)
    d = n.step()
    assert not d.ping and d.stale == ["capture", "compute", "record"]
    assert "WATCHDOG=1" not in sent[-1]
    # capture ended (a finite source at its end), the others work on
    snap[0] = Progress({"capture": math.inf, "compute": 104.0, "record": 104.4}, 6)
    assert n.step().ping
    snap[0] = Progress({"capture": math.inf, "compute": 100.2, "record": 104.4}, 6)
    assert n.step().stale == ["compute"]


def test_without_a_watchdog_only_ready_and_status() -> None:
    clock = FakeClock.at(100.0)
    snap = [Progress({"capture": 0.0, "compute": 0.0, "record": 0.0}, 1)]
    n, sent = _notifier(snap, clock, watchdog_s=None)
    assert n.period_s == 1.0
    d = n.step()
    assert d.ready and not d.ping and "WATCHDOG=1" not in sent[-1]


def test_from_env_needs_notify_socket_and_sends_on_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    snap = Progress({"capture": 0.0, "compute": 0.0, "record": 0.0}, 0)
    monkeypatch.delenv("NOTIFY_SOCKET", raising=False)
    assert ServiceNotifier.from_env(lambda: snap) is None
    path = tmp_path / "notify"
    with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as server:
        server.bind(str(path))
        server.settimeout(5)
        monkeypatch.setenv("NOTIFY_SOCKET", str(path))
        monkeypatch.setenv("WATCHDOG_USEC", "3000000")
        n = ServiceNotifier.from_env(lambda: snap)
        assert n is not None and n.watchdog_s == 3.0
        n.step()
        assert server.recv(1024).startswith(b"STATUS=starting")
        n.close()
        assert server.recv(1024) == b"STOPPING=1"
        # another process's watchdog (WATCHDOG_PID): READY and STATUS only
        monkeypatch.setenv("WATCHDOG_PID", str(os.getpid() + 1))
        n = ServiceNotifier.from_env(lambda: snap)
        assert n is not None and n.watchdog_s is None
        n.close()


def test_a_socket_nobody_listens_on_is_no_notifier(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("NOTIFY_SOCKET", str(tmp_path / "absent"))
    snap = Progress({}, 0)
    assert ServiceNotifier.from_env(lambda: snap) is None


def test_bad_interval_is_refused() -> None:
    with pytest.raises(ValueError, match="watchdog_s"):
        ServiceNotifier(lambda: Progress({}, 0), print, watchdog_s=0.0)
