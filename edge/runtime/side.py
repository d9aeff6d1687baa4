"""Side loops of the runtime: the pattern projector and the vehicle link (MAVLink).

:class:`ProjectorLoop` keeps the projector's output on exactly while the runtime records
(the driver sends keepalives; the firmware switches off by itself if this process dies),
and publishes its status to ``/projector/status`` and health once per health period.
``port = "emulator"`` serves the reference firmware on a pty in this process (the
simulated rig's projector). Faults (unplugged, no answer) go to health; the driver
reconnects by itself.

:class:`RuntimeBackend` is the runtime seen by the vehicle link (edge.control's
``CameraBackend``): recording on/off, photos (the next frame recorded with its disparity
and points, announced on ``/camera/capture``), storage figures of the recording disk,
health, and the vehicle state into ``/vehicle/state``.
"""

from __future__ import annotations

import contextlib
import logging
import math
import threading
import time
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from edge.runtime.app import Runtime

log = logging.getLogger("edge.runtime")


class ProjectorLoop:
    def __init__(self, runtime: Runtime, port: str, intensity_pct: float, pattern_id: int,
                 keepalive_s: float) -> None:  # fmt: skip
        from firmware_interface.projector import ProjectorDriver

        self.runtime = runtime
        self._stack = contextlib.ExitStack()
        if port == "emulator":
            from firmware_interface.projector.emulator import serve_emulator

            emu = self._stack.enter_context(serve_emulator())
            port = emu.port_path
        self.port = port
        self.intensity_pct, self.pattern_id = float(intensity_pct), int(pattern_id)
        self.driver = ProjectorDriver(port, keepalive_s=keepalive_s)
        self._want: bool | None = None
        self._opened = False

    def open(self) -> None:
        from firmware_interface.projector import ProjectorError

        try:
            self.driver.open(require=False, background=True)
        except ProjectorError as exc:
            self.runtime.fault("projector", str(exc))
        self._opened = True

    def follow(self, recording: bool) -> None:
        """Output on while recording (called from the supervisor at 1 Hz and on changes;
        before ``open`` it only waits for the first supervisor tick)."""
        from firmware_interface.projector import ProjectorError

        if recording == self._want or not self._opened:
            return
        try:
            self.driver.set_output(recording, self.intensity_pct, self.pattern_id)
            self._want = recording
            self.runtime.fault("projector", None)
        except ProjectorError as exc:  # remembered by the driver, applied on reconnect
            self._want = recording
            self.runtime.fault("projector", str(exc))

    def publish(self) -> dict[str, Any]:
        st = self.driver.status().as_dict()
        self.runtime.publish("/projector/status", st)
        if st.get("connected"):
            self.runtime.fault("projector", None)
        else:
            self.runtime.fault("projector", f"not connected ({st.get('last_error') or self.port})")
        return {
            "connected": st.get("connected"),
            "output_on": st.get("output_on"),
            "led_temp_c": st.get("led_temp_c"),
            "faults": st.get("faults"),
        }

    def close(self) -> None:
        try:
            self.driver.close(turn_off=True)
        finally:
            self._stack.close()


class RuntimeBackend:
    """edge.control.backend.CameraBackend over a Runtime (called from the link's thread)."""

    def __init__(self, runtime: Runtime, recording_dir: str | Path) -> None:
        self.runtime = runtime
        self.recording_dir = Path(recording_dir)
        self._last_state_ns = 0

    def healthy(self) -> bool:
        return self.runtime.healthy()

    def storage(self) -> Any:
        from edge.runtime.health import disk_usage
        from firmware_interface.mavlink.messages import StorageInfo

        u = disk_usage(self.recording_dir)
        mib = 2**20
        return StorageInfo(u.total / mib, (u.total - u.free) / mib, u.free / mib)

    def start_video(self) -> None:
        self.runtime.set_recording(True, "video start")

    def stop_video(self) -> None:
        self.runtime.set_recording(False, "video stop")

    def recording(self) -> bool:
        return self.runtime.recording.is_set()

    def take_photo(self) -> Any:
        from firmware_interface.mavlink.messages import PhotoRecord

        shot = self.runtime.request_photo(timeout_s=1.5)
        if shot is None:
            return None
        path, seq, stamp_ns = shot
        return PhotoRecord(
            file_url=f"file://{Path(path).resolve()}#seq={seq}",
            stamp_ns=stamp_ns,
            time_utc_us=time.time_ns() // 1000,
        )

    def health(self) -> Mapping[str, float]:
        h = self.runtime.last_health
        lat = (h.get("latency_ms") or {}).get("total")
        out = {
            "fps": h.get("fps"),
            "latency_ms": lat,
            "valid_ratio": h.get("valid_ratio"),
            "target_range_m": h.get("target_range_m"),
            "cpu_temp_c": h.get("cpu_temp_c"),
            "disk_free_mb": h.get("disk_free_mb"),
        }
        return {k: (math.nan if v is None else float(v)) for k, v in out.items()}

    def on_vehicle_state(self, state: Any) -> None:
        now = time.monotonic_ns()
        if now - self._last_state_ns < 100_000_000:  # /vehicle/state at most 10 Hz
            return
        self._last_state_ns = now
        p = state.pose
        self.runtime.publish(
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
    """The MAVLink loop (edge.control.VehicleLinkLoop) in its own thread."""

    def __init__(self, runtime: Runtime) -> None:
        from edge.control.vehicle_link import VehicleLinkConfig, VehicleLinkLoop
        from firmware_interface.mavlink.camera import CameraConfig

        cfg = runtime.cfg
        m = cfg.mavlink
        h, w = runtime.source.size
        link_cfg = VehicleLinkConfig(
            url=m.url,
            component_id=m.component_id,
            system_id=m.system_id,
            allowed_sysids=m.allowed_system_ids,
            command_rate_hz=m.command_rate_hz,
            heartbeat_timeout_s=m.heartbeat_timeout_s,
            index_path=m.index_file or None,
            signing_key_path=m.signing_key_file or None,
            signing_timestamp_path=m.signing_timestamp_file or None,
            camera=CameraConfig(component_id=m.component_id, resolution_h_px=w, resolution_v_px=h),
            policy=m.capture,
        )
        self.backend = RuntimeBackend(runtime, cfg.recorder.directory)
        self.loop = VehicleLinkLoop(link_cfg, self.backend, projector=None)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        from edge.control.vehicle_link import start_thread

        self.loop.open()
        self._thread = start_thread(self.loop, self._stop)

    def pose_at(self, stamp_ns: int) -> Any:
        return self.loop.tracker.pose_at(stamp_ns)

    def status(self) -> dict[str, Any]:
        st = self.loop.tracker.state(time.monotonic_ns())
        return {"link_ok": st.link_ok, "autopilot_sysid": st.autopilot_sysid,
                "dropped": self.loop.dropped()}  # fmt: skip

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        self.loop.close()


__all__ = ["ProjectorLoop", "RuntimeBackend", "VehicleLink"]
