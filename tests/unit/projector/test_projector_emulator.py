"""Emulator: fault parsing, unplug/replug of the pty and its symlink, the CLI entry point."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from firmware_interface.projector import ProjectorDriver
from firmware_interface.projector.emulator import FaultSpec, parse_faults, serve_emulator


def test_parse_faults() -> None:
    f = parse_faults(["corrupt=0.01", "drop=0.005", "delay=0.1:20", "reboot=30", "overheat",
                      "lowbatt"], seed=4)  # fmt: skip
    assert f == FaultSpec(0.01, 0.005, 0.1, 20.0, 30.0, True, True, 4)
    assert f.firmware_config().thermal_tau_s == 3.0
    assert f.firmware_config().battery_drain_v_per_s == 0.5
    for bad in ("corrupt=2", "drop=x", "bogus", "overheat=1"):
        with pytest.raises(ValueError, match="bad --fault"):
            parse_faults([bad])


def test_unplug_removes_link_and_replug_gives_new_pty() -> None:
    with serve_emulator() as emu:
        link, pts = emu.port_path, emu.pts_path
        assert os.path.realpath(link) == pts and emu.plugged
        emu.unplug()
        assert not os.path.lexists(link) and not emu.plugged
        emu.replug()
        assert os.path.realpath(link) == emu.pts_path and emu.counters.plugs == 2
    assert not os.path.lexists(link)


def test_low_battery_fault_cuts_off_within_seconds() -> None:
    with serve_emulator(FaultSpec(low_battery=True)) as emu:
        with ProjectorDriver(emu.port_path) as d:
            d.set_output(True, 100.0)
            emu.set_environment(battery_v=12.6)  # start near the end; drains 0.5 V/s
            t0 = emu.state.uptime_s
            while "LOW_BATTERY" not in emu.state.faults and emu.state.uptime_s - t0 < 10:
                time.sleep(0.05)
            assert 0.5 < emu.state.uptime_s - t0 < 10
            assert "LOW_BATTERY" in emu.state.faults and not emu.state.output_on


def test_cli_prints_path_first_and_counters_on_sigterm() -> None:
    proc = subprocess.Popen(
        [sys.executable, "-m", "firmware_interface.projector.emulator", "--fault",
         "corrupt=0.001", "--seed", "1"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        assert proc.stdout is not None
        path = proc.stdout.readline().strip()
        assert path.startswith("/dev/pts/")
        with ProjectorDriver(path) as d:
            d.set_output(True, 30.0)
            assert d.refresh_status().output_on
    finally:
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=10)
    assert proc.returncode == 0, err
    report = json.loads(out.strip().splitlines()[-1])
    assert report["firmware"]["executed"] >= 3 and report["line"]["bytes_in"] > 0


def test_cli_rejects_bad_fault() -> None:
    r = subprocess.run([sys.executable, "-m", "firmware_interface.projector.emulator",
                        "--fault", "melt"], capture_output=True, text=True, timeout=30)  # fmt: skip
    assert r.returncode == 2 and "bad --fault 'melt'" in r.stderr
