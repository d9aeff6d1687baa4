"""Side loops of the runtime: the pattern projector and the vehicle link (MAVLink).

Neither sees the :class:`~edge.runtime.app.Runtime`. Each gets a narrow interface:

- what it may *tell*: a :class:`SideReport` (``publish`` a JSON message to the recording,
  set or clear a named ``fault`` in health), both of which only append to a queue;
- what it may *read and ask*: the shared objects of :mod:`edge.runtime.channels` (the
  recording switch, the photo desk, the notice board, the latest health snapshot).

Every call a peer's thread makes into the runtime returns at once; work that can wait on a
line (the projector's retries) runs in a thread of its own.

:class:`ProjectorLoop` keeps the projector's output on exactly while the runtime records.
``follow(on)`` only records the wish; the loop's ``projector-apply`` thread sends it (the
driver's own thread sends keepalives, and the firmware switches off by itself after
``projector.keepalive_s`` of silence, so a crashed host never leaves it on). Its status goes
to ``/projector/status`` and health once per health period. ``port = "emulator"`` serves the
reference firmware on a pty in this process (the simulated rig's projector).

:class:`RuntimeBackend` is the runtime seen by the vehicle link (edge.control's
``CameraBackend``). :class:`VehicleLink` runs the MAVLink loop in its own thread.
"""

from __future__ import annotations

import contextlib
import logging
import math
import threading
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, Protocol

from edge.control.backend import HEALTH_KEYS, PhotoResult
from edge.core.config import MavlinkConfig
from edge.runtime.channels import (
    HealthBoard,
    NoticeBoard,
    PhotoDesk,
    RecordingSwitch,
    utc_text,
)

log = logging.getLogger("edge.runtime")


class SideReport(Protocol):
    """What a side loop may tell the runtime (both calls only queue; thread-safe)."""

    def publish(self, topic: str, obj: dict[str, Any], stamp_ns: int | None = None) -> None: ...

    def fault(self, key: str, message: str | None) -> None: ...


class ProjectorLoop:
    """The projector's output follows the recording state; see the module docstring.

    ``clock_ns``: the runtime's clock (Unix ns): ``/projector/status`` is stamped with it, and
    the driver's monotonic ``stamp_ns`` is converted to it, so the recording has one clock.
    """

    def __init__(
        self,
        port: str,
        intensity_pct: float,
        pattern_id: int,
        keepalive_s: float,
        *,
        report: SideReport,
        clock_ns: Callable[[], int] = time.time_ns,
    ) -> None:
        from firmware_interface.projector import ProjectorDriver

        self.report = report
        self.clock_ns = clock_ns
        self._stack = contextlib.ExitStack()
        if port == "emulator":
            from firmware_interface.projector.emulator import serve_emulator

            emu = self._stack.enter_context(serve_emulator())
            port = emu.port_path
        self.port = port
        self.intensity_pct, self.pattern_id = float(intensity_pct), int(pattern_id)
        self.driver = ProjectorDriver(port, keepalive_s=keepalive_s)
        self._cond = threading.Condition()
        self._want: bool | None = None  # the wish (any thread)
        self._applied: bool | None = None  # what the apply thread last sent (its own)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def open(self) -> None:
        from firmware_interface.projector import ProjectorError

        try:
            self.driver.open(require=False, background=True)
        except ProjectorError as exc:
            self.report.fault("projector", str(exc))
        self._thread = threading.Thread(target=self._apply_loop, name="projector-apply",
                                        daemon=True)  # fmt: skip
        self._thread.start()

    def follow(self, recording: bool) -> None:
        """Output on while recording: a wish, applied by the loop's thread; returns at once."""
        with self._cond:
            if self._want != recording:
                self._want = recording
                self._cond.notify()

    def _apply_loop(self) -> None:
        from firmware_interface.projector import ProjectorError

        while not self._stop.is_set():
            with self._cond:
                self._cond.wait_for(
                    lambda: self._stop.is_set() or self._want != self._applied, timeout=1.0
                )
                want = self._want
            if self._stop.is_set() or want is None or want == self._applied:
                continue
            try:  # may take the driver's retries (seconds): only this thread waits
                self.driver.set_output(want, self.intensity_pct, self.pattern_id)
                self.report.fault("projector", None)
            except ProjectorError as exc:  # remembered by the driver, applied on reconnect
                self.report.fault("projector", str(exc))
            self._applied = want

    def publish(self) -> dict[str, Any]:
        """Status to ``/projector/status`` (and the projector's fault); the health summary."""
        st = self.driver.status().as_dict()
        now = self.clock_ns()
        if st.get("stamp_ns"):  # the driver's monotonic read time -> the runtime's clock
            st["stamp_ns"] = now - (time.monotonic_ns() - int(st["stamp_ns"]))
        self.report.publish("/projector/status", st, now)
        if st.get("connected"):
            self.report.fault("projector", None)
        else:
            self.report.fault("projector", f"not connected ({st.get('last_error') or self.port})")
        return {
            "connected": st.get("connected"),
            "output_on": st.get("output_on"),
            "led_temp_c": st.get("led_temp_c"),
            "faults": st.get("faults"),
        }

    def close(self) -> None:
        self._stop.set()
        with self._cond:
            self._cond.notify_all()
        if self._thread is not None:
            self._thread.join(timeout=10.0)
        try:
            self.driver.close(turn_off=True)
        finally:
            self._stack.close()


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

    def request_photo(self, token: int) -> None:
        self._photos.request(token)

    def poll_photos(self) -> list[PhotoResult]:
        return self._photos.poll()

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


__all__ = ["ProjectorLoop", "RuntimeBackend", "SideReport", "VehicleLink", "link_health"]
