"""Side loops of the runtime: the capture policy and the vehicle link (MAVLink camera).

The runtime builds ``VehicleLinkLoop(cfg.mavlink, backend, resolution_px=...)`` (the config
tree's ``[mavlink]`` table as it is) with a ``CameraBackend`` of its own and runs it with
``start_thread(loop, stop)``.
"""

from edge.control.backend import HEALTH_KEYS, CameraBackend, PhotoResult
from edge.control.policy import CapturePolicy, CapturePolicyConfig, Decision, PolicyInputs
from edge.control.vehicle_link import (
    ImageIndexStore,
    VehicleLinkLoop,
    start_thread,
)

__all__ = [
    "HEALTH_KEYS",
    "CameraBackend",
    "CapturePolicy",
    "CapturePolicyConfig",
    "Decision",
    "ImageIndexStore",
    "PhotoResult",
    "PolicyInputs",
    "VehicleLinkLoop",
    "start_thread",
]
