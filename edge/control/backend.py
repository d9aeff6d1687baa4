"""The seam between the vehicle link and the runtime (recorder, supervisor).

The runtime implements ``CameraBackend`` and hands it to ``VehicleLinkLoop``; the loop
calls it from its own thread, so each method must be thread-safe and return at once: no
waiting on compute, disk or peers. Work the link asks for (a photo, recording on or off)
is a request that the runtime serves in its own threads; the loop collects the outcome on
later rounds (``recording``, ``notices``). Photos go straight from the camera component to
the backend's ``photo_desk`` (firmware_interface.mavlink.camera.PhotoService): two objects,
and the camera owns the request's one timeout.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Protocol

from firmware_interface.mavlink.camera import PhotoResult, PhotoService
from firmware_interface.mavlink.messages import StorageInfo
from firmware_interface.mavlink.vehicle import Pose, VehicleState

# every key health() may carry (each optional; units in the names, cpu_load_pct 0-100 over
# all cores, calibrated 1/0)
HEALTH_KEYS = (
    "fps",
    "latency_ms",
    "valid_ratio",
    "target_range_m",
    "cpu_temp_c",
    "disk_free_mb",
    "cpu_load_pct",
    "ram_used_mib",
    "ram_total_mib",
    "calibrated",
)

__all__ = [
    "HEALTH_KEYS",
    "CameraBackend",
    "PhotoResult",
    "PhotoService",
    "Pose",
    "StorageInfo",
    "VehicleState",
]


class CameraBackend(Protocol):
    """What the vehicle link may read and ask of the runtime. Every method returns at once."""

    def healthy(self) -> bool:
        """True while the pipeline runs as it should (the camera HEARTBEAT is sent only then)."""
        ...

    def storage(self) -> StorageInfo:
        """Total / used / available MiB of the recording disk (real figures)."""
        ...

    def recording(self) -> bool:
        """Continuous recording is on (as applied by the runtime, not as last asked)."""
        ...

    def set_recording(self, on: bool, reason: str) -> None:
        """Ask for continuous recording on or off (``reason``: the capture policy's, for the
        log); the runtime applies it (and the projector follows). Idempotent."""
        ...

    @property
    def photo_desk(self) -> PhotoService:
        """Where the camera component asks for photos itself (the runtime's PhotoDesk)."""
        ...

    def notices(self) -> list[tuple[int, str]]:
        """(MAVLink severity, text) the runtime wants sent as STATUSTEXT, since the last call
        (e.g. "recorder stopped: disk full", "uncalibrated")."""
        ...

    def health(self) -> Mapping[str, float]:
        """Keys of HEALTH_KEYS that have a real value now (never NaN; a value with no sensor
        behind it is left out)."""
        ...

    def on_vehicle_state(self, state: VehicleState) -> None:
        """The latest vehicle state, on every new pose sample (for /vehicle/state and /tf),
        on the recording's clock: its stamps are Unix ns, and ``clock_offset_ns`` maps an
        autopilot time to them (``VehicleState.on_clock``)."""
        ...
