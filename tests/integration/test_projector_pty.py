"""The projector over a real pty: a faulty line, unplug/replug, a killed host.

The 10,000-command soak is ``bench/projector_soak.py``; here a shorter run of the same loop.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest
from fakeclock import FakeClock

from firmware_interface.projector import ProjectorDriver, ProjectorError
from firmware_interface.projector.emulator import serve_emulator

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "..", "bench"))
from projector_soak import soak


def _wait(cond, timeout_s: float) -> bool:
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        if cond():
            return True
        time.sleep(0.01)
    return cond()


def _request_budget_s(drv: ProjectorDriver) -> float:
    """The longest one request may take on a dead line: the reply timeouts of its attempts."""
    total, timeout = 0.0, drv.timeout_s
    for _ in range(drv.retries + 1):
        total += timeout
        timeout = min(drv.max_timeout_s, timeout * drv.backoff)
    return total


@pytest.mark.realtime
def test_faulty_line_every_command_resolved() -> None:
    """1 % corrupted and 0.5 % dropped bytes (both directions): every command is ACKed or
    fails with a clear ProjectorError after its retries; none hangs."""
    r = soak(commands=400, corrupt=0.01, drop=0.005, seed=11)
    # a command's own retries, after waiting for the driver's poll (a status request and a
    # re-assert) to leave the line: 3 budgets (8.25 s with the soak's defaults), 3x slack
    # (measured: 104 ms the most, beside 2 CPU-bound processes)
    bound_ms = 3 * 3 * _request_budget_s(ProjectorDriver("loop://")) * 1000
    print(r)  # shown with -s: p50/p99 latency
    assert r["acked"] + r["failed"] == 400 and r["other_errors"] == 0
    assert r["acked"] >= 390  # at ~30 % loss per attempt, 6 attempts fail ~1e-3 of the time
    assert r["line"]["corrupted"] > 50 and r["line"]["dropped"] > 20  # the faults were real
    assert r["latency_ms"]["max"] < bound_ms  # bounded by the retry budget, never a hang
    assert all(e.startswith("projector did not answer") for e in r["failure_messages"])


@pytest.mark.realtime
def test_unplug_replug_driver_back_within_2_s() -> None:
    """Reconnect attempts at most ``reconnect_max_s`` = 0.5 s apart, then a handshake of a
    few ms: back within 0.5 s; 2 s is 4x that (measured: 129 ms beside 2 CPU-bound
    processes)."""
    with serve_emulator() as emu:
        with ProjectorDriver(emu.port_path) as drv:
            drv.set_output(True, 60.0, 2)
            emu.unplug()
            assert _wait(lambda: not drv.status().connected, 3.0), "unplug not noticed"
            time.sleep(0.7)  # unplugged for a while: reconnect attempts fail meanwhile
            assert drv.status().counters.reconnects == 0
            t0 = time.monotonic()
            emu.replug()
            assert _wait(lambda: drv.status().counters.reconnects == 1, 4.0)
            back_s = time.monotonic() - t0
            assert back_s < 2.0, f"driver back after {back_s:.2f} s"
            assert drv.status().connected and drv.status().counters.link_drops == 1
            # same runtime, same driver object: output re-applied, commands work again
            assert _wait(lambda: emu.state.output_on, 2.0) and emu.state.pattern_id == 2
            drv.set_output(True, 20.0, 1)
            assert emu.state.intensity_pct == 20.0
        print(f"driver back {back_s * 1e3:.0f} ms after replug")


def test_set_output_while_unplugged_is_link_down_then_applied() -> None:
    with serve_emulator() as emu:
        with ProjectorDriver(emu.port_path) as drv:
            emu.unplug()
            assert _wait(lambda: not drv.status().connected, 3.0)
            with pytest.raises(ProjectorError, match="down"):
                drv.set_output(True, 33.0, 1)
            emu.replug()
            assert _wait(lambda: emu.state.output_on and emu.state.intensity_pct == 33.0, 4.0)


HOST = textwrap.dedent(
    """
    import sys, time
    from firmware_interface.projector import ProjectorDriver
    drv = ProjectorDriver(sys.argv[1], keepalive_s=2.0)
    drv.open()
    drv.set_output(True, 100.0, 0)
    print("ON", flush=True)
    time.sleep(120)
    """
)


def test_host_killed_output_off_within_keepalive() -> None:
    """A host killed with SIGKILL sends no more keepalives: the firmware turns the output off
    once it has heard nothing for the keepalive time (2 s), not before. The pty, the host
    process, its keepalives and the kill are real; the emulator runs on a FakeClock the test
    moves, so the bound is exact whatever the load (issue 27: no wall-clock slack)."""
    clock = FakeClock.at(100.0)
    with serve_emulator(clock=clock.seconds) as emu:
        host = subprocess.Popen([sys.executable, "-c", HOST, emu.port_path],
                                stdout=subprocess.PIPE, text=True)  # fmt: skip
        try:
            assert host.stdout is not None
            assert host.stdout.readline().strip() == "ON"
            # 2.5 s of the firmware's time in 0.5 s steps, a frame from the host heard in
            # each: its keepalives hold the output on past the 2 s limit
            for _ in range(5):
                heard = emu.state.rx_frames
                clock.advance(0.5)
                assert _wait(lambda heard=heard: emu.state.rx_frames > heard, 30.0), "no frame"
            assert emu.state.output_on and emu.state.watchdog_trips == 0
            os.kill(host.pid, signal.SIGKILL)
            host.wait(timeout=10)
        finally:
            if host.poll() is None:
                host.kill()
                host.wait(timeout=10)
            if host.stdout is not None:
                host.stdout.close()
        last_heard_s = clock.seconds()  # the clock has not moved since the last frame came
        clock.set(last_heard_s + 2.0)  # silent for exactly the keepalive: still on
        time.sleep(0.3)  # the emulator ticks every 5 ms
        assert emu.state.output_on and emu.state.watchdog_trips == 0
        clock.advance(0.001)  # silent for longer than the keepalive: off at the next tick
        assert _wait(lambda: not emu.state.output_on, 30.0)
        state = emu.state
        assert state.watchdog_trips == 1 and "WATCHDOG" in state.faults
        assert state.last_off_s == pytest.approx(last_heard_s + 2.001, abs=1e-6)


def test_emulator_subprocess_with_cli_faults() -> None:
    emu = subprocess.Popen(
        [sys.executable, "-m", "firmware_interface.projector.emulator",
         "--fault", "corrupt=0.01", "--fault", "drop=0.005", "--fault", "delay=0.05:30",
         "--seed", "3"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        assert emu.stdout is not None
        path = emu.stdout.readline().strip()
        ok = 0
        with ProjectorDriver(path) as drv:
            for i in range(100):
                try:
                    drv.set_output(True, float(i % 100), i % 4)
                    ok += 1
                except ProjectorError:
                    pass
        assert ok >= 97
    finally:
        emu.send_signal(signal.SIGTERM)
        emu.communicate(timeout=10)
