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


def test_faulty_line_every_command_resolved() -> None:
    """1 % corrupted and 0.5 % dropped bytes (both directions): every command is ACKed or
    fails with a clear ProjectorError after its retries; none hangs."""
    r = soak(commands=400, corrupt=0.01, drop=0.005, seed=11)
    print(r)  # shown with -s: p50/p99 latency
    assert r["acked"] + r["failed"] == 400 and r["other_errors"] == 0
    assert r["acked"] >= 390  # at ~30 % loss per attempt, 6 attempts fail ~1e-3 of the time
    assert r["line"]["corrupted"] > 50 and r["line"]["dropped"] > 20  # the faults were real
    assert r["latency_ms"]["max"] < 5000  # bounded by the retry budget, never a hang
    assert all(e.startswith("projector did not answer") for e in r["failure_messages"])


def test_unplug_replug_driver_back_within_2_s() -> None:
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
    with serve_emulator() as emu:
        host = subprocess.Popen([sys.executable, "-c", HOST, emu.port_path],
                                stdout=subprocess.PIPE, text=True)  # fmt: skip
        try:
            assert host.stdout is not None
            assert host.stdout.readline().strip() == "ON"
            time.sleep(2.5)  # the host's keepalives hold the output on past the 2 s limit
            assert emu.state.output_on and emu.state.watchdog_trips == 0
            t_kill = time.monotonic()
            os.kill(host.pid, signal.SIGKILL)
            host.wait(timeout=10)
        finally:
            if host.poll() is None:
                host.kill()
                host.wait(timeout=10)
            if host.stdout is not None:
                host.stdout.close()
        assert _wait(lambda: not emu.state.output_on, 4.0)
        state = emu.state
        assert state.last_off_s is not None and "WATCHDOG" in state.faults
        off_after_s = state.last_off_s - t_kill
        print(f"output off {off_after_s * 1e3:.0f} ms after kill -9 (keepalive 2 s)")
        # off within the keepalive time of the host's last frame, which was <= 0.5 s before
        # the kill; 0.3 s slack for a loaded CPU (the emulator ticks every 5 ms)
        assert 0.0 < off_after_s <= 2.0 + 0.3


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
