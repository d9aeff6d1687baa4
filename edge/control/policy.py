"""The autonomous capture policy: when to record continuously. Pure.

``CapturePolicy(config).step(inputs) -> Decision``. Recording is on when

- an operator or a mission item asked for it (``inputs.commanded``), or
- ``mode == "auto"``, the vehicle is armed (unless ``require_armed`` is off) and its depth is
  inside ``[min_depth_m, max_depth_m]`` (left only ``depth_hysteresis_m`` beyond an edge),

and no stop condition holds: surfacing (depth < ``surface_depth_m``), low disk
(< ``low_disk_mib``), over-temperature (> ``max_cpu_temp_c``), lost autopilot link; each
can be switched off. A stop condition also cancels a commanded recording (the operator
asks again). ``Decision.changed`` marks the steps where ``record`` or the reason changed;
those go to STATUSTEXT with ``Decision.severity``. The projector follows ``record``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from edge.core.config import CaptureConfig
from firmware_interface.mavlink.messages import (
    SEVERITY_CRITICAL,
    SEVERITY_INFO,
    SEVERITY_NOTICE,
    SEVERITY_WARNING,
)

Mode = Literal["command", "auto"]


# the one definition lives in the config tree ([mavlink.capture]); this is its name here
CapturePolicyConfig = CaptureConfig


@dataclass(frozen=True, slots=True)
class PolicyInputs:
    """One look at the world. NaN: unknown (an unknown never stops or starts anything)."""

    armed: bool = False
    depth_m: float = math.nan
    link_ok: bool = True
    disk_free_mib: float = math.nan
    cpu_temp_c: float = math.nan
    commanded: bool = False


@dataclass(frozen=True, slots=True)
class Decision:
    record: bool
    reason: str
    changed: bool = False
    cancel_command: bool = False  # a stop condition overrode the operator's request
    severity: int = SEVERITY_INFO

    @property
    def projector_on(self) -> bool:
        return self.record


class CapturePolicy:
    def __init__(self, config: CapturePolicyConfig | None = None) -> None:
        self.config = config or CapturePolicyConfig()
        self._in_window = False
        self._surfaced = False
        self._hot = False
        self._last: tuple[bool, str] | None = None

    def step(self, i: PolicyInputs) -> Decision:
        c = self.config
        d = i.depth_m
        if not math.isnan(d):
            if self._surfaced:
                self._surfaced = d < c.surface_depth_m + c.depth_hysteresis_m
            else:
                self._surfaced = d < c.surface_depth_m
            lo, hi = c.min_depth_m, c.max_depth_m
            if self._in_window:
                h = c.depth_hysteresis_m
                self._in_window = lo - h <= d <= hi + h
            else:
                self._in_window = lo <= d <= hi
        if not math.isnan(i.cpu_temp_c):
            limit = c.max_cpu_temp_c - (c.temp_hysteresis_c if self._hot else 0.0)
            self._hot = i.cpu_temp_c > limit

        stop: tuple[str, int] | None = None
        if c.stop_on_over_temp and self._hot:
            stop = ("over temperature", SEVERITY_CRITICAL)
        elif c.stop_on_low_disk and i.disk_free_mib < c.low_disk_mib:  # NaN compares False
            stop = ("low disk", SEVERITY_WARNING)
        elif c.stop_on_link_lost and not i.link_ok:
            stop = ("autopilot link lost", SEVERITY_WARNING)
        elif c.stop_on_surface and self._surfaced and not math.isnan(d):
            stop = ("surfaced", SEVERITY_NOTICE)

        if stop is not None:
            record, reason, sev = False, stop[0], stop[1]
        elif i.commanded:
            record, reason, sev = True, "commanded", SEVERITY_INFO
        elif c.mode == "auto" and (i.armed or not c.require_armed) and self._in_window:
            record, reason, sev = True, "armed in depth window", SEVERITY_INFO
        else:
            record, reason, sev = False, "idle", SEVERITY_INFO
        changed = self._last != (record, reason)
        self._last = (record, reason)
        return Decision(record, reason, changed, bool(stop and i.commanded), sev)
