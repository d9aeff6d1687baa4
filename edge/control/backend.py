"""The seam between the vehicle link and the runtime (recorder, supervisor).

The runtime implements ``CameraBackend`` and hands it to ``VehicleLinkLoop``; the loop
calls it from its own thread, so each method must be quick and thread-safe.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Protocol

from firmware_interface.mavlink.messages import PhotoRecord, StorageInfo
from firmware_interface.mavlink.vehicle import Pose, VehicleState

HEALTH_KEYS = ("fps", "latency_ms", "valid_ratio", "target_range_m", "cpu_temp_c", "disk_free_mb")

__all__ = ["HEALTH_KEYS", "CameraBackend", "PhotoRecord", "Pose", "Projector", "StorageInfo",
           "VehicleState"]  # fmt: skip


@dataclass(frozen=True, slots=True)
class PhotoResult:
    token: int
    ok: bool
    file_url: str = ""
    stamp_ns: int = 0
    time_utc_us: int = 0
    reason: str = ""


class CameraBackend(Protocol):
    def healthy(self) -> bool: ...
    def storage(self) -> StorageInfo: ...
    def recording(self) -> bool: ...
    def set_recording(self, on: bool, reason: str) -> None: ...
    def request_photo(self, token: int) -> None: ...
    def poll_photos(self) -> list[PhotoResult]: ...
    def notices(self) -> list[tuple[int, str]]: ...
    def health(self) -> Mapping[str, float]: ...
    def on_vehicle_state(self, state: VehicleState) -> None: ...


class Projector(Protocol):  # provisional until the link branch lands
    def set_on(self, on: bool) -> None: ...
