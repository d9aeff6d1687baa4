"""Health of the companion computer and the runtime, sampled at 1 Hz.

:class:`HealthMonitor` reads the machine (CPU load from /proc/loadavg, temperature from
/sys/class/thermal where present, this process's RSS and peak RSS from /proc/self/status,
free space of the recording disk) and merges the runtime's own figures (frame rate, stage
latency, drops, valid-disparity ratio, target range, projector and link state, faults) into
one flat JSON-able dict: the ``/health`` message, and what the vehicle link sends as
NAMED_VALUE_FLOAT. Reading is cheap (a few small files) and never raises: a missing source
gives None.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

THERMAL = Path("/sys/class/thermal")


def rss_mb() -> tuple[float | None, float | None]:
    """(current RSS, peak RSS) of this process in MiB, from /proc/self/status (Linux)."""
    cur = peak = None
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                cur = int(line.split()[1]) / 1024
            elif line.startswith("VmHWM:"):
                peak = int(line.split()[1]) / 1024
    except OSError:
        pass
    if peak is None:
        try:
            import resource

            peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        except (ImportError, OSError):
            pass
    return cur, peak


def cpu_temp_c(root: Path = THERMAL) -> float | None:
    """Highest temperature of the thermal zones (deg C), None where there are none."""
    best = None
    try:
        zones = list(root.glob("thermal_zone*/temp"))
    except OSError:
        return None
    for z in zones:
        try:
            t = int(z.read_text().strip()) / 1000.0
        except (OSError, ValueError):
            continue
        best = t if best is None else max(best, t)
    return best


def disk_usage(path: str | Path) -> shutil._ntuple_diskusage:
    """shutil.disk_usage of ``path``, or of its nearest existing parent (a recording folder
    not created yet). Raises OSError."""
    p = Path(path)
    while not p.exists() and p != p.parent:
        p = p.parent
    return shutil.disk_usage(p)


def disk_free_mb(path: str | Path) -> float | None:
    try:
        return disk_usage(path).free / 2**20
    except OSError:
        return None


def memory_mib(path: Path = Path("/proc/meminfo")) -> tuple[float | None, float | None]:
    """(used, total) RAM of the machine in MiB (used = total - available), Linux."""
    info: dict[str, int] = {}
    try:
        for line in path.read_text().splitlines():
            key, _, rest = line.partition(":")
            if key in ("MemTotal", "MemAvailable"):
                info[key] = int(rest.split()[0])
    except (OSError, ValueError, IndexError):
        return None, None
    if "MemTotal" not in info or "MemAvailable" not in info:
        return None, None
    return (info["MemTotal"] - info["MemAvailable"]) / 1024, info["MemTotal"] / 1024


class CpuLoad:
    """Busy share of all cores (0-100 %) between two calls, from /proc/stat's first line."""

    def __init__(self, path: Path = Path("/proc/stat")) -> None:
        self.path = path
        self._last = self._read()

    def _read(self) -> tuple[int, int] | None:
        try:
            f = [int(x) for x in self.path.read_text().split("\n", 1)[0].split()[1:]]
        except (OSError, ValueError):
            return None
        if len(f) < 4:
            return None
        idle = f[3] + (f[4] if len(f) > 4 else 0)  # idle + iowait
        return sum(f[:8]), idle  # user..steal (guest is inside user)

    def pct(self) -> float | None:
        now = self._read()
        last, self._last = self._last, now
        if now is None or last is None or now[0] <= last[0]:
            return None
        total, idle = now[0] - last[0], now[1] - last[1]
        return round(100.0 * (total - idle) / total, 1)


class HealthMonitor:
    """``snapshot(extra)`` -> the /health dict; ``recording_dir`` is where free space counts.
    One caller (the supervisor): the CPU load is the share since the previous snapshot."""

    def __init__(self, recording_dir: str | Path, clock_ns: Callable[[], int]) -> None:
        self.recording_dir = Path(recording_dir)
        self.clock_ns = clock_ns
        self.ncpu = os.cpu_count() or 1
        self.cpu = CpuLoad()

    def snapshot(self, runtime: dict[str, Any]) -> dict[str, Any]:
        try:
            load1 = os.getloadavg()[0]
        except OSError:
            load1 = None
        cur, peak = rss_mb()
        used, total = memory_mib()
        out: dict[str, Any] = {
            "stamp_ns": self.clock_ns(),
            "cpu_load": None if load1 is None else round(load1 / self.ncpu, 3),
            "cpu_load_pct": self.cpu.pct(),
            "ram_used_mib": None if used is None else round(used, 1),
            "ram_total_mib": None if total is None else round(total, 1),
            "cpu_temp_c": cpu_temp_c(),
            "rss_mb": None if cur is None else round(cur, 1),
            "peak_rss_mb": None if peak is None else round(peak, 1),
            "disk_free_mb": (lambda v: None if v is None else round(v, 1))(
                disk_free_mb(self.recording_dir)
            ),
        }
        out.update(runtime)
        return out


__all__ = [
    "CpuLoad",
    "HealthMonitor",
    "cpu_temp_c",
    "disk_free_mb",
    "disk_usage",
    "memory_mib",
    "rss_mb",
]
