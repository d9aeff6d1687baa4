"""pymavlink messages <-> the plain records of ``messages``.

``decode(m)`` takes a decoded pymavlink message and returns a record, or None for the
types this package does not use. ``encode(out, mav)`` builds the pymavlink message with
the ``*_encode`` methods of a ``pymavlink`` MAVLink object (so it needs no import here).
"""

from __future__ import annotations

import math
from typing import Any

from firmware_interface.mavlink.messages import (
    NAMED_VALUE_MAX_CHARS,
    STATUSTEXT_MAX_CHARS,
    Attitude,
    CameraCaptureStatus,
    CameraImageCaptured,
    CameraInformation,
    CameraSettings,
    CommandAck,
    CommandLong,
    GlobalPositionInt,
    Heartbeat,
    HeartbeatOut,
    Inbound,
    NamedValueFloat,
    OnboardComputerStatus,
    Outbound,
    ScaledPressure2,
    StatusText,
    StorageInformation,
    SystemTime,
    Timesync,
    TimesyncOut,
    VfrHud,
)

UINT8_MAX = 0xFF
UINT16_MAX = 0xFFFF
UINT32_MAX = 0xFFFFFFFF
INT8_MAX = 0x7F


def _src(m: Any) -> tuple[int, int]:
    return int(m.get_srcSystem()), int(m.get_srcComponent())


def decode(m: Any) -> Inbound | None:
    """A pymavlink message as a record (None: a type we do not use, or bad data)."""
    t = m.get_type()
    if t == "COMMAND_LONG":
        s, c = _src(m)
        params = (m.param1, m.param2, m.param3, m.param4, m.param5, m.param6, m.param7)
        return CommandLong(
            s, c, m.target_system, m.target_component, m.command,
            tuple(float(p) for p in params),  # type: ignore[arg-type]
            confirmation=m.confirmation, signed=bool(getattr(m, "_signed", False)),
        )  # fmt: skip
    if t == "COMMAND_INT":
        s, c = _src(m)
        params = (m.param1, m.param2, m.param3, m.param4, float(m.x), float(m.y), m.z)
        return CommandLong(
            s, c, m.target_system, m.target_component, m.command,
            tuple(float(p) for p in params),  # type: ignore[arg-type]
            signed=bool(getattr(m, "_signed", False)),
        )  # fmt: skip
    if t == "HEARTBEAT":
        s, c = _src(m)
        return Heartbeat(s, c, m.type, m.autopilot, m.base_mode, m.custom_mode, m.system_status)
    if t == "ATTITUDE":
        s, c = _src(m)
        return Attitude(s, c, m.time_boot_ms, m.roll, m.pitch, m.yaw)
    if t == "GLOBAL_POSITION_INT":
        s, c = _src(m)
        return GlobalPositionInt(s, c, m.time_boot_ms, m.lat, m.lon, m.alt, m.relative_alt, m.hdg)
    if t == "VFR_HUD":
        s, c = _src(m)
        return VfrHud(s, c, m.heading, m.alt, m.climb, m.groundspeed)
    if t == "SCALED_PRESSURE2":
        s, c = _src(m)
        return ScaledPressure2(s, c, m.time_boot_ms, m.press_abs, m.temperature)
    if t == "SYSTEM_TIME":
        s, c = _src(m)
        return SystemTime(s, c, m.time_unix_usec, m.time_boot_ms)
    if t == "TIMESYNC":
        s, c = _src(m)
        return Timesync(
            s, c, m.tc1, m.ts1,
            getattr(m, "target_system", 0), getattr(m, "target_component", 0),
        )  # fmt: skip
    return None


def _fixed(text: str, n: int) -> list[int]:
    raw = text.encode("utf-8")[:n]
    return list(raw) + [0] * (n - len(raw))


def _ascii(text: str, n: int) -> bytes:
    return text.encode("ascii", "replace")[:n]


def _u8(values: list[int], n: int, fill: int = UINT8_MAX) -> list[int]:
    return (values + [fill] * n)[:n]


def encode(out: Outbound, mav: Any) -> Any:
    """The pymavlink message for ``out`` (``mav``: a pymavlink ``MAVLink`` object)."""
    if isinstance(out, CommandAck):
        return mav.command_ack_encode(
            out.command, out.result, out.progress, out.result_param2,
            out.target_system, out.target_component,
        )  # fmt: skip
    if isinstance(out, HeartbeatOut):
        return mav.heartbeat_encode(
            out.type, out.autopilot, out.base_mode, out.custom_mode, out.system_status
        )
    if isinstance(out, CameraImageCaptured):
        return mav.camera_image_captured_encode(
            out.time_boot_ms, out.time_utc_us, 0, out.lat, out.lon, out.alt, out.relative_alt,
            list(out.q), out.image_index, out.capture_result, _ascii(out.file_url, 205),
        )  # fmt: skip
    if isinstance(out, CameraCaptureStatus):
        return mav.camera_capture_status_encode(
            out.time_boot_ms, out.image_status, out.video_status, out.image_interval_s,
            out.recording_time_ms, out.available_mib, out.image_count,
        )  # fmt: skip
    if isinstance(out, CameraInformation):
        return mav.camera_information_encode(
            out.time_boot_ms, _fixed(out.vendor_name, 32), _fixed(out.model_name, 32),
            out.firmware_version, out.focal_length_mm, out.sensor_size_h_mm,
            out.sensor_size_v_mm, out.resolution_h_px, out.resolution_v_px, 0, out.flags,
            out.cam_definition_version, _ascii(out.cam_definition_uri, 140),
        )  # fmt: skip
    if isinstance(out, CameraSettings):
        return mav.camera_settings_encode(
            out.time_boot_ms, out.mode_id, out.zoom_level, out.focus_level
        )
    if isinstance(out, StorageInformation):
        return mav.storage_information_encode(
            out.time_boot_ms, out.storage_id, out.storage_count, out.status, out.total_mib,
            out.used_mib, out.available_mib, math.nan, math.nan, out.type,
            _ascii(out.name, 32), out.usage,
        )  # fmt: skip
    if isinstance(out, StatusText):
        return mav.statustext_encode(out.severity, _ascii(out.text, STATUSTEXT_MAX_CHARS))
    if isinstance(out, NamedValueFloat):
        return mav.named_value_float_encode(
            out.time_boot_ms, _ascii(out.name, NAMED_VALUE_MAX_CHARS), out.value
        )
    if isinstance(out, OnboardComputerStatus):
        return mav.onboard_computer_status_encode(
            out.time_usec, out.uptime_ms, 0,
            _u8([], 8), _u8(list(out.cpu_combined_pct), 10),  # per core: not measured
            _u8([], 4), _u8([], 10),
            out.temperature_board_c, [INT8_MAX] * 8, [0] * 4,
            out.ram_usage_mib, out.ram_total_mib,
            [0] * 4, [out.storage_usage_mib, 0, 0, 0], [out.storage_total_mib, 0, 0, 0],
            [0] * 6, [0] * 6, [0] * 6, [0] * 6, [0] * 6,
        )  # fmt: skip
    if isinstance(out, TimesyncOut):
        return mav.timesync_encode(out.tc1, out.ts1)  # ardupilotmega: no target fields
    raise TypeError(f"no encoder for {type(out).__name__}")


def clamp_int(v: float, lo: int, hi: int, default: int) -> int:
    """``v`` as an int in [lo, hi]; ``default`` for NaN (for ONBOARD_COMPUTER_STATUS)."""
    if math.isnan(v):
        return default
    return int(min(hi, max(lo, round(v))))


__all__ = ["clamp_int", "decode", "encode"]
