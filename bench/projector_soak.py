"""Projector soak: N commands over a real pty whose line corrupts and drops bytes.

    .venv/bin/python -m bench.projector_soak [--commands 10000] [--corrupt 0.01] [--drop 0.005]
        [--seed 1] [--subprocess]

The reference firmware is served on a pty (in a thread, or with ``--subprocess`` as
``python -m firmware_interface.projector.emulator`` in its own process) with the fault
injection applied to every byte in both directions. The driver (default settings) sends a
mix of SET_OUTPUT (9 in 10) and GET_STATUS (1 in 10) back to back; its background thread
polls and keeps alive as in the runtime. Prints one JSON object: commands acked and failed
after retries, p50/p99/max latency (ms), wall time, driver and line counters.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import signal
import subprocess
import sys
import time
from typing import Any

from firmware_interface.projector import ProjectorDriver, ProjectorError, ProjectorTimeout
from firmware_interface.projector.emulator import FaultSpec, serve_emulator


def _pct(sorted_ms: list[float], q: float) -> float:
    return sorted_ms[min(len(sorted_ms) - 1, int(q * len(sorted_ms)))]


def _run(drv: ProjectorDriver, commands: int) -> dict[str, Any]:
    lat_ms: list[float] = []
    acked = failed = other = 0
    messages: list[str] = []
    t0 = time.perf_counter()
    for i in range(commands):
        t = time.perf_counter()
        try:
            if i % 10 == 9:
                drv.refresh_status()
            else:
                drv.set_output(True, float(i % 101), i % 4)
            acked += 1
        except ProjectorTimeout as exc:
            failed += 1
            messages.append(str(exc))
        except ProjectorError as exc:  # NACK, link down: not expected on this line
            other += 1
            messages.append(str(exc))
        lat_ms.append((time.perf_counter() - t) * 1e3)
    wall_s = time.perf_counter() - t0
    lat_ms.sort()
    return {
        "commands": commands,
        "acked": acked,
        "failed": failed,
        "other_errors": other,
        "latency_ms": {
            "p50": round(_pct(lat_ms, 0.50), 3),
            "p99": round(_pct(lat_ms, 0.99), 3),
            "max": round(lat_ms[-1], 3),
            "mean": round(sum(lat_ms) / len(lat_ms), 3),
        },
        "wall_s": round(wall_s, 2),
        "failure_messages": sorted(set(messages))[:5],
        "driver": dataclasses.asdict(drv.status().counters),
    }


def soak(
    commands: int = 10_000, corrupt: float = 0.01, drop: float = 0.005, seed: int = 1
) -> dict[str, Any]:
    """The soak with the emulator in this process; returns the report dict."""
    with serve_emulator(FaultSpec(corrupt=corrupt, drop=drop, seed=seed)) as emu:
        with ProjectorDriver(emu.port_path) as drv:
            report = _run(drv, commands)
        report["line"] = dataclasses.asdict(emu.counters)
        st = emu.state
        report["firmware"] = {"executed": st.executed, "duplicates": st.duplicates,
                              "rx_errors": st.rx_errors}  # fmt: skip
    report["faults"] = {"corrupt": corrupt, "drop": drop, "seed": seed, "emulator": "thread"}
    return report


def soak_subprocess(commands: int, corrupt: float, drop: float, seed: int) -> dict[str, Any]:
    """The soak with the emulator in its own process (its CLI)."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "firmware_interface.projector.emulator",
         "--fault", f"corrupt={corrupt}", "--fault", f"drop={drop}", "--seed", str(seed)],
        stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        assert proc.stdout is not None
        path = proc.stdout.readline().strip()
        with ProjectorDriver(path) as drv:
            report = _run(drv, commands)
    finally:
        proc.send_signal(signal.SIGTERM)
        out, _ = proc.communicate(timeout=30)
    emu = json.loads(out.strip().splitlines()[-1])
    report["line"], report["firmware"] = emu["line"], emu["firmware"]
    report["faults"] = {"corrupt": corrupt, "drop": drop, "seed": seed, "emulator": "process"}
    return report


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--commands", type=int, default=10_000)
    p.add_argument("--corrupt", type=float, default=0.01)
    p.add_argument("--drop", type=float, default=0.005)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--subprocess", action="store_true", help="emulator in its own process")
    a = p.parse_args()
    run = soak_subprocess if a.subprocess else soak
    print(json.dumps(run(a.commands, a.corrupt, a.drop, a.seed), indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
