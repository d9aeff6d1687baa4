"""The seam between the vehicle link and the runtime (recorder, supervisor).

The runtime implements ``CameraBackend`` and hands it to ``VehicleLinkLoop``; the loop
calls it from its own thread, so each method must be quick and thread-safe.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Protocol

from firmware_interface.mavlink.messages import PhotoRecord, StorageInfo
from firmware_interface.mavlink.vehicle import Pose, VehicleState

HEALTH_KEYS = ("fps", "latency_ms", "valid_ratio", "target_range_m", "cpu_temp_c", "disk_free_mb")

__all__ = ["HEALTH_KEYS", "CameraBackend", "PhotoRecord", "Pose", "Projector", "StorageInfo",
           "VehicleState"]  # fmt: skip


class CameraBackend(Protocol):
    def healthy(self) -> bool:
        """True while the pipeline runs as it should (the camera HEARTBEAT is sent only then)."""
        ...

    def storage(self) -> StorageInfo:
        """Total / used / available MiB of the recording disk (real figures)."""
        ...

    def start_video(self) -> None:
        """Continuous recording on (idempotent)."""
        ...

    def stop_video(self) -> None:
        """Continuous recording off (idempotent)."""
        ...

    def recording(self) -> bool: ...

    def take_photo(self) -> PhotoRecord | None:
        """Record the next stereo frame with its disparity and points; None if it cannot.
        Should return within ~0.3 s (the loop waits for it)."""
        ...

    def health(self) -> Mapping[str, float]:
        """Keys of HEALTH_KEYS (missing or NaN: unknown): fps, latency_ms, valid_ratio,
        target_range_m, cpu_temp_c, disk_free_mb."""
        ...

    def on_vehicle_state(self, state: VehicleState) -> None:
        """The latest vehicle state, on every new pose sample (for /vehicle/state and /tf)."""
        ...


class Projector(Protocol):
    def set_on(self, on: bool) -> None: ...
