"""Plain MAVLink message records, in and out, and the protocol numbers this package uses.

The camera state machine and the vehicle tracker speak only these frozen dataclasses, so
they are tested without pymavlink or sockets; ``codec`` converts to and from pymavlink.
Field units follow MAVLink (``time_boot_ms`` ms, ``lat`` degE7, ``alt`` mm, angles rad)
unless a name says otherwise. Numbers are from the MAVLink ``common.xml`` definitions
(``tests/unit/mavlink`` checks them against pymavlink's ardupilotmega dialect).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

# --- message ids -------------------------------------------------------------------------
MSG_HEARTBEAT = 0
MSG_SYSTEM_TIME = 2
MSG_ATTITUDE = 30
MSG_GLOBAL_POSITION_INT = 33
MSG_VFR_HUD = 74
MSG_COMMAND_INT = 75
MSG_COMMAND_LONG = 76
MSG_COMMAND_ACK = 77
MSG_TIMESYNC = 111
MSG_SCALED_PRESSURE2 = 137
MSG_NAMED_VALUE_FLOAT = 251
MSG_STATUSTEXT = 253
MSG_CAMERA_INFORMATION = 259
MSG_CAMERA_SETTINGS = 260
MSG_STORAGE_INFORMATION = 261
MSG_CAMERA_CAPTURE_STATUS = 262
MSG_CAMERA_IMAGE_CAPTURED = 263
MSG_ONBOARD_COMPUTER_STATUS = 390

# --- commands ------------------------------------------------------------------------------
CMD_REQUEST_MESSAGE = 512
CMD_REQUEST_CAMERA_INFORMATION = 521  # superseded by REQUEST_MESSAGE; old GCSs still send it
CMD_REQUEST_CAMERA_SETTINGS = 522
CMD_REQUEST_STORAGE_INFORMATION = 525
CMD_STORAGE_FORMAT = 526
CMD_REQUEST_CAMERA_CAPTURE_STATUS = 527
CMD_RESET_CAMERA_SETTINGS = 529
CMD_SET_CAMERA_MODE = 530
CMD_IMAGE_START_CAPTURE = 2000
CMD_IMAGE_STOP_CAPTURE = 2001
CMD_VIDEO_START_CAPTURE = 2500
CMD_VIDEO_STOP_CAPTURE = 2501

# --- enums ---------------------------------------------------------------------------------
RESULT_ACCEPTED = 0
RESULT_TEMPORARILY_REJECTED = 1
RESULT_DENIED = 2
RESULT_UNSUPPORTED = 3
RESULT_FAILED = 4

MAV_TYPE_GCS = 6
MAV_TYPE_CAMERA = 30
MAV_TYPE_ONBOARD_CONTROLLER = 18
MAV_AUTOPILOT_INVALID = 8
MAV_STATE_STANDBY = 3
MAV_STATE_ACTIVE = 4
MAV_MODE_FLAG_SAFETY_ARMED = 128
MAV_COMP_ID_AUTOPILOT1 = 1
MAV_COMP_ID_CAMERA = 100

CAMERA_MODE_IMAGE = 0
CAMERA_MODE_VIDEO = 1
CAMERA_CAP_FLAGS_CAPTURE_VIDEO = 1
CAMERA_CAP_FLAGS_CAPTURE_IMAGE = 2
CAMERA_CAP_FLAGS_CAN_CAPTURE_IMAGE_IN_VIDEO_MODE = 8
CAMERA_CAP_FLAGS_CAN_CAPTURE_VIDEO_IN_IMAGE_MODE = 16

STORAGE_STATUS_READY = 2
STORAGE_TYPE_OTHER = 254
STORAGE_USAGE_FLAG_SET = 1
STORAGE_USAGE_FLAG_PHOTO = 2
STORAGE_USAGE_FLAG_VIDEO = 4

SEVERITY_EMERGENCY = 0
SEVERITY_ALERT = 1
SEVERITY_CRITICAL = 2
SEVERITY_ERROR = 3
SEVERITY_WARNING = 4
SEVERITY_NOTICE = 5
SEVERITY_INFO = 6
SEVERITY_DEBUG = 7

COMMAND_MESSAGE_IDS = frozenset({MSG_COMMAND_LONG, MSG_COMMAND_INT})
STATUSTEXT_MAX_CHARS = 50
NAMED_VALUE_MAX_CHARS = 10
FILE_URL_MAX_CHARS = 205
UINT8_UNUSED = 0xFF  # ONBOARD_COMPUTER_STATUS: "field unused"
INT8_UNUSED = 0x7F
UINT32_UNUSED = 0xFFFFFFFF


def param_or(value: float, default: float) -> float:
    """A command parameter, or ``default`` when it is NaN ("not set" in MAVLink)."""
    return default if math.isnan(value) else value


# --- inbound -------------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class Heartbeat:
    sysid: int
    compid: int
    type: int
    autopilot: int
    base_mode: int
    custom_mode: int
    system_status: int

    @property
    def armed(self) -> bool:
        return bool(self.base_mode & MAV_MODE_FLAG_SAFETY_ARMED)


@dataclass(frozen=True, slots=True)
class CommandLong:
    """COMMAND_LONG, or COMMAND_INT mapped onto it (x, y as floats in params 5 and 6).

    ``params`` holds param1..param7; NaN means "not set". ``signed`` is True when the
    packet carried a valid MAVLink 2 signature.
    """

    sysid: int
    compid: int
    target_system: int
    target_component: int
    command: int
    params: tuple[float, float, float, float, float, float, float]
    confirmation: int = 0
    signed: bool = False

    def param(self, n: int, default: float = math.nan) -> float:
        """Parameter ``n`` (1-based), or ``default`` when NaN."""
        return param_or(self.params[n - 1], default)


@dataclass(frozen=True, slots=True)
class Attitude:
    sysid: int
    compid: int
    time_boot_ms: int
    roll: float
    pitch: float
    yaw: float


@dataclass(frozen=True, slots=True)
class GlobalPositionInt:
    sysid: int
    compid: int
    time_boot_ms: int
    lat: int
    lon: int
    alt: int
    relative_alt: int
    hdg: int


@dataclass(frozen=True, slots=True)
class VfrHud:
    sysid: int
    compid: int
    heading: int
    alt: float
    climb: float
    groundspeed: float


@dataclass(frozen=True, slots=True)
class ScaledPressure2:
    sysid: int
    compid: int
    time_boot_ms: int
    press_abs_hpa: float
    temperature_cdeg: int


@dataclass(frozen=True, slots=True)
class SystemTime:
    sysid: int
    compid: int
    time_unix_usec: int
    time_boot_ms: int


@dataclass(frozen=True, slots=True)
class Timesync:
    """TIMESYNC: a request has ``tc1 == 0``; a reply echoes the request's ``ts1``. ns."""

    sysid: int
    compid: int
    tc1: int
    ts1: int
    target_system: int = 0
    target_component: int = 0


Inbound = (
    Heartbeat
    | CommandLong
    | Attitude
    | GlobalPositionInt
    | VfrHud
    | ScaledPressure2
    | SystemTime
    | Timesync
)


# --- outbound ------------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class HeartbeatOut:
    type: int = MAV_TYPE_CAMERA
    autopilot: int = MAV_AUTOPILOT_INVALID
    base_mode: int = 0
    custom_mode: int = 0
    system_status: int = MAV_STATE_ACTIVE


@dataclass(frozen=True, slots=True)
class CommandAck:
    command: int
    result: int
    target_system: int
    target_component: int
    progress: int = 0
    result_param2: int = 0


@dataclass(frozen=True, slots=True)
class CameraInformation:
    time_boot_ms: int
    vendor_name: str
    model_name: str
    firmware_version: int
    focal_length_mm: float
    sensor_size_h_mm: float
    sensor_size_v_mm: float
    resolution_h_px: int
    resolution_v_px: int
    flags: int
    cam_definition_version: int = 0
    cam_definition_uri: str = ""


@dataclass(frozen=True, slots=True)
class CameraSettings:
    time_boot_ms: int
    mode_id: int
    zoom_level: float = math.nan
    focus_level: float = math.nan


@dataclass(frozen=True, slots=True)
class StorageInformation:
    time_boot_ms: int
    storage_id: int
    storage_count: int
    status: int
    total_mib: float
    used_mib: float
    available_mib: float
    type: int = STORAGE_TYPE_OTHER
    name: str = ""
    usage: int = STORAGE_USAGE_FLAG_SET | STORAGE_USAGE_FLAG_PHOTO | STORAGE_USAGE_FLAG_VIDEO


@dataclass(frozen=True, slots=True)
class CameraCaptureStatus:
    time_boot_ms: int
    image_status: int
    video_status: int
    image_interval_s: float
    recording_time_ms: int
    available_mib: float
    image_count: int


@dataclass(frozen=True, slots=True)
class CameraImageCaptured:
    """One photo: where the vehicle was (degE7, mm) and how it was turned (w, x, y, z)."""

    time_boot_ms: int
    time_utc_us: int
    lat: int
    lon: int
    alt: int
    relative_alt: int
    q: tuple[float, float, float, float]
    image_index: int
    capture_result: int
    file_url: str


@dataclass(frozen=True, slots=True)
class StatusText:
    severity: int
    text: str


@dataclass(frozen=True, slots=True)
class NamedValueFloat:
    time_boot_ms: int
    name: str
    value: float


@dataclass(frozen=True, slots=True)
class OnboardComputerStatus:
    """The subset we fill; every other field goes out as its "unused" value.

    ``cpu_combined_pct``: the last 10 one-second slices, newest first (0-100;
    ``UINT8_MAX`` unknown). ``temperature_board_c``: ``INT8_MAX`` unknown. RAM MiB:
    ``UINT32_MAX`` unknown (the values MAVLink defines as "field unused")."""

    time_usec: int
    uptime_ms: int
    cpu_combined_pct: tuple[int, ...]
    temperature_board_c: int
    ram_usage_mib: int
    ram_total_mib: int
    storage_usage_mib: int
    storage_total_mib: int


@dataclass(frozen=True, slots=True)
class TimesyncOut:
    tc1: int
    ts1: int
    target_system: int = 0
    target_component: int = 0


Outbound = (
    HeartbeatOut
    | CommandAck
    | CameraInformation
    | CameraSettings
    | StorageInformation
    | CameraCaptureStatus
    | CameraImageCaptured
    | StatusText
    | NamedValueFloat
    | OnboardComputerStatus
    | TimesyncOut
)


# --- what the camera's device gives back ----------------------------------------------------
@dataclass(frozen=True, slots=True)
class StorageInfo:
    """The recording disk, in MiB."""

    total_mib: float
    used_mib: float
    available_mib: float

    def __post_init__(self) -> None:
        if min(self.total_mib, self.used_mib, self.available_mib) < 0:
            raise ValueError(f"storage figures must be >= 0, got {self}")
