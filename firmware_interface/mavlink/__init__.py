"""MAVLink for auv-edge: the camera component beside ArduSub (Camera Protocol v2), vehicle
state, signing and the pymavlink link. pymavlink is imported only in ``link`` (lazily).

Modules: ``messages`` (plain records + protocol numbers), ``camera`` (Camera Protocol
state machine), ``vehicle`` (telemetry -> pose, ``pose_at``), ``guard`` (allow-list, rate
limit), ``signing`` (key file, persisted timestamps), ``framing`` (header pre-filter),
``codec`` (records <-> pymavlink), ``link`` (URL -> connection).
"""

from firmware_interface.mavlink.camera import (
    CameraConfig,
    CameraDevice,
    CameraProtocol,
    CaptureRefused,
)
from firmware_interface.mavlink.errors import (
    MavlinkError,
    MavlinkIOError,
    MavlinkUnavailableError,
    MavlinkUrlError,
    SigningKeyError,
)
from firmware_interface.mavlink.guard import CommandGuard
from firmware_interface.mavlink.messages import StorageInfo
from firmware_interface.mavlink.signing import SigningSetup, TimestampStore, load_key
from firmware_interface.mavlink.vehicle import Pose, VehicleState, VehicleTracker

__all__ = [
    "CameraConfig",
    "CameraDevice",
    "CameraProtocol",
    "CaptureRefused",
    "CommandGuard",
    "MavlinkError",
    "MavlinkIOError",
    "MavlinkUnavailableError",
    "MavlinkUrlError",
    "Pose",
    "SigningKeyError",
    "SigningSetup",
    "StorageInfo",
    "TimestampStore",
    "VehicleState",
    "VehicleTracker",
    "load_key",
]
