"""The vehicle link (MAVLink) as a side loop of the runtime (the projector's is
edge.control.projector).

It never sees the :class:`~edge.runtime.app.Runtime`. It gets a narrow interface:

- what it may *tell*: an edge.control.report.SideReport (``publish`` a JSON message to the
  recording, set or clear a named ``fault`` in health), both of which only append to a queue;
- what it may *read and ask*: the shared objects of :mod:`edge.runtime.channels` (the
  recording switch, the photo desk, the notice board, the latest health snapshot).

Every call a peer's thread makes into the runtime returns at once.

:class:`RuntimeBackend` is the runtime seen by the vehicle link (edge.control's
``CameraBackend``); its ``photo_desk`` is the runtime's PhotoDesk, which the camera
component asks directly. :class:`VehicleLink` runs the MAVLink loop in its own thread.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from edge.control.backend import HEALTH_KEYS
from edge.control.report import SideReport
from edge.core.config import MavlinkConfig
from edge.runtime.channels import (
    HealthBoard,
    NoticeBoard,
    PhotoDesk,
    RecordingSwitch,
    utc_text,
)

log = logging.getLogger("edge.runtime")


def link_health(h: Mapping[str, Any]) -> dict[str, float]:
    """The /health snapshot as the link's figures: only keys with a real value (no NaN)."""
    out: dict[str, float] = {}
    for key in HEALTH_KEYS:  # the same names in /health, but for these two below
        v = h.get(key)
        if key in ("latency_ms", "calibrated"):
            continue
        if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v):
            out[key] = float(v)
    lat = (h.get("latency_ms") or {}).get("total")
    if isinstance(lat, (int, float)) and math.isfinite(lat):
        out["latency_ms"] = float(lat)
    if "calibrated" in h:
        out["calibrated"] = 1.0 if h["calibrated"] else 0.0
    return out


class RuntimeBackend:
    """edge.control.backend.CameraBackend over the runtime's shared objects; every method
    returns at once (the link's thread calls them)."""

    def __init__(
        self,
        *,
        switch: RecordingSwitch,
        photos: PhotoDesk,
        notices: NoticeBoard,
        health: HealthBoard,
        report: SideReport,
        healthy: Callable[[], bool],
        recording_dir: str | Path,
    ) -> None:
        self._switch = switch
        self._photos = photos
        self._notices = notices
        self._health = health
        self._report = report
        self._healthy = healthy
        self.recording_dir = Path(recording_dir)
        self._last_state_ns = 0

    def healthy(self) -> bool:
        return self._healthy()

    def storage(self) -> Any:
        from edge.runtime.health import disk_usage
        from firmware_interface.mavlink.messages import StorageInfo

        u = disk_usage(self.recording_dir)
        mib = 2**20
        return StorageInfo(u.total / mib, (u.total - u.free) / mib, u.free / mib)

    def recording(self) -> bool:
        return self._switch.is_set()

    def set_recording(self, on: bool, reason: str) -> None:
        if self._switch.set(on, reason):
            log.info("recording %s (%s)", "on" if on else "off", reason)

    @property
    def photo_desk(self) -> PhotoDesk:
        return self._photos

    def notices(self) -> list[tuple[int, str]]:
        return self._notices.drain()

    def health(self) -> Mapping[str, float]:
        return link_health(self._health.get())

    def on_vehicle_state(self, state: Any) -> None:
        now = time.monotonic_ns()
        if now - self._last_state_ns < 100_000_000:  # /vehicle/state at most 10 Hz
            return
        self._last_state_ns = now
        p = state.pose
        self._report.publish(
            "/vehicle/state",
            {
                "autopilot_sysid": state.autopilot_sysid,
                "link_ok": state.link_ok,
                "armed": state.armed,
                "roll_rad": p.roll_rad,
                "pitch_rad": p.pitch_rad,
                "yaw_rad": p.yaw_rad,
                "lat_deg": p.lat_deg,
                "lon_deg": p.lon_deg,
                "alt_m": p.alt_m,
                "depth_m": p.depth_m,
                "heading_deg": state.heading_deg,
                "climb_m_s": state.climb_m_s,
                "water_temp_c": state.water_temp_c,
                "clock_offset_ns": state.clock_offset_ns,
            },
        )


class VehicleLink:
    """The MAVLink loop (edge.control.VehicleLinkLoop) in its own thread.

    ``mavlink``: the config tree's ``[mavlink]`` table; ``size``: (H, W) of the camera;
    ``clock_ns``: the runtime's clock (Unix ns), the recording's: photo stamps, vehicle
    states (``/vehicle/state.clock_offset_ns``) and the link's faults are on it.

    A lost link is a fault in health, set and cleared by ``supervise`` (the supervisor, once
    per health period): ``link`` while the transport is down (the address, since when, its
    first error), ``autopilot`` while a heard autopilot's heartbeats are missing (its system
    id, its last heartbeat's time, the address). When it comes back the fault clears, the
    log says after how long, and health's ``link.last_outage`` keeps what was lost and when.
    """

    def __init__(
        self,
        mavlink: MavlinkConfig,
        size: tuple[int, int],
        backend: RuntimeBackend,
        *,
        clock_ns: Callable[[], int] = time.time_ns,
    ) -> None:
        from edge.control.vehicle_link import VehicleLinkLoop

        h, w = size
        self.backend = backend
        self.loop = VehicleLinkLoop(
            mavlink, backend, resolution_px=(w, h), wall_clock=lambda: clock_ns() / 1e9
        )
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._report: SideReport | None = None
        # supervise()'s own (one thread): the outages going on,
        # key -> (since on the loop's clock, the same in Unix ns, the fault's text)
        self._lost: dict[str, tuple[int, int, str]] = {}
        self.outages = 0
        self.last_outage: str | None = None

    def start(self, report: SideReport) -> None:
        """Open the link and start its thread. Where we connect out (``tcp:``, ``udpout:``,
        ``serial:``), a peer not there yet (the autopilot's TCP server not up, a USB serial
        device re-plugging) is a fault in health, not a failed start: the loop keeps
        reopening with back-off. Where we bind (``udpin:``, ``tcpin:``), a port that cannot be
        bound is another program's, a set-up error: LinkError."""
        from edge.control.vehicle_link import start_thread
        from edge.core.errors import LinkError

        self._report = report
        try:
            self.loop.open()
        except LinkError:
            if self.loop.mavlink.url.split(":", 1)[0] in ("udpin", "tcpin"):
                raise
            self.supervise()  # the "link" fault at once, as the supervisor words it
        self._thread = start_thread(self.loop, self._stop)

    def pose_at(self, stamp_ns: int) -> Any:
        """The vehicle pose nearest to a frame's capture time (Unix ns)."""
        return self.loop.pose_at_unix(stamp_ns)

    def status(self) -> dict[str, Any]:
        st = self.loop.tracker.state(self.loop.now_ns())
        d = self.loop.decision  # the policy's latest (replaced whole): why it records or not
        return {"open": self.loop.link.is_open, "link_ok": st.link_ok,
                "autopilot_sysid": st.autopilot_sysid, "dropped": self.loop.dropped(),
                "outages": self.outages, "last_outage": self.last_outage,
                "capture": None if d is None else d.message}  # fmt: skip

    def supervise(self) -> dict[str, Any]:
        """Set or clear the link's faults (the class docstring); the status for health.
        Reads the loop's state (plain attributes the link thread replaces whole)."""
        loop, url = self.loop, self.loop.mavlink.url
        now = loop.now_ns()
        lost: dict[str, int] = {}  # key -> since (the loop's clock)
        if loop.down_since_ns is not None and not loop.link.is_open:
            lost["link"] = loop.down_since_ns
        last_hb = loop.tracker.last_heartbeat_ns
        if loop.tracker.autopilot_sysid and last_hb is not None and not loop.tracker.link_ok(now):
            lost["autopilot"] = last_hb
        for key, (since, unix, what) in list(self._lost.items()):
            if lost.get(key) != since:  # back (or back and lost again since the last look)
                del self._lost[key]
                back = loop.unix_ns(now)
                took = (back - unix) / 1e9
                self.last_outage = f"{what}; back at {utc_text(back)} after {took:.1f} s"
                log.info("%s back after %.1f s: %s", key, took, url)
        for key, since in lost.items():
            if key not in self._lost:  # worded once per outage: the fault stays one entry
                self.outages += 1
                unix = loop.unix_ns(since)
                if key == "link":
                    what = f"{url} down since {utc_text(unix)}: {loop.down_reason}"
                else:
                    sysid = loop.tracker.autopilot_sysid
                    what = f"no heartbeat from autopilot {sysid} since {utc_text(unix)} on {url}"
                self._lost[key] = (since, unix, what)
        if self._report is not None:
            for key in ("link", "autopilot"):
                self._report.fault(key, self._lost[key][2] if key in self._lost else None)
        return self.status()

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        self.loop.close()


__all__ = ["RuntimeBackend", "VehicleLink", "link_health"]
