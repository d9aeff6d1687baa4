"""Vehicle state from the autopilot's telemetry: attitude, position, depth, armed, clocks.

Pure: ``VehicleTracker.feed(msg, now_ns)`` takes decoded messages (``messages``) and the
local receive time; ``pose_at(stamp_ns)`` returns the pose nearest in time from a small
fixed ring buffer. Stamps are on the caller's clock (ns; the link loop's monotonic clock,
which never steps). Autopilot times (``time_boot_ms``) are mapped onto it with the offset
from TIMESYNC when known, else from SYSTEM_TIME, else the receive time is used;
``VehicleState.on_clock`` moves a state onto another clock (the recording's Unix ns).

TIMESYNC: a reply to a request sent at local ``t0`` and received at ``t3`` puts the offset
in ``[tc1 - t3, tc1 - t0]``, within half the round trip of its midpoint, however the delay
splits between the two ways. So the offset taken is the midpoint of the reply with the
shortest round trip among the last ``TIMESYNC_SAMPLES``: a reply that waited seconds in a
busy queue (a loaded companion computer, a saturated radio) cannot move it. A first reply
longer than ``TIMESYNC_TRUSTED_RTT_NS`` waits for ``TIMESYNC_SETTLE`` of them (the loop asks
again at once meanwhile; ``timesync_settled``). A reply whose interval does not overlap the
held one means the autopilot's clock restarted (a reboot): the history starts again.

Depth, in this order:

1. ArduSub's own: ``-GLOBAL_POSITION_INT.relative_alt``. ArduSub's EKF takes its height
   from the depth sensor (the primary baro, with the surface pressure it calibrated and
   its ``BARO_SPEC_GRAV``) and ArduSub puts home on the water's surface, so relative_alt is
   minus the depth the pilot sees (VFR_HUD.alt is not: it is the altitude above mean sea
   level, 0 without an EKF origin). It wins while one came in the last ``AUTOPILOT_DEPTH_S``.
2. Otherwise SCALED_PRESSURE2 (the external sensor's raw pressure):
   ``depth_m = (press_abs_hpa - surface_hpa) * 100 / (density_kg_m3 * 9.80665)``, with
   ``surface_hpa`` the median of the first ``SURFACE_SAMPLES`` readings (auv-edge starts at
   the surface, as ArduSub calibrates at boot), or ``surface_pressure_hpa`` when given. A
   start reading above ``MAX_AIR_HPA`` cannot be air (a restart under water): the standard
   1013.25 hPa is taken then (``surface_assumed``). Until the surface is known: NaN.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, replace

from firmware_interface.mavlink.messages import (
    MAV_AUTOPILOT_INVALID,
    MAV_TYPE_CAMERA,
    MAV_TYPE_GCS,
    MAV_TYPE_ONBOARD_CONTROLLER,
    Attitude,
    GlobalPositionInt,
    Heartbeat,
    Inbound,
    ScaledPressure2,
    SystemTime,
    Timesync,
    VfrHud,
)

G = 9.80665
STANDARD_HPA = 1013.25
MAX_AIR_HPA = 1085.0  # above the highest sea-level air pressure ever recorded (1084.8)
SURFACE_SAMPLES = 5
AUTOPILOT_DEPTH_S = 3.0
TIMESYNC_SAMPLES = 8  # TIMESYNC replies kept: the offset is the shortest round trip's
TIMESYNC_TRUSTED_RTT_NS = 250_000_000  # a first reply within this is taken (offset +-125 ms)
TIMESYNC_SETTLE = 3  # ... else the shortest of this many replies is
TIMESYNC_MAX_RTT_NS = 10_000_000_000  # a reply 10 s late says nothing useful
TIMESYNC_DRIFT_NS = 10_000_000  # two crystals over the samples' span: still one clock


@dataclass(frozen=True, slots=True)
class Pose:
    """Vehicle pose at ``stamp_ns`` (local clock). Angles rad, positions deg / m."""

    stamp_ns: int
    roll_rad: float = math.nan
    pitch_rad: float = math.nan
    yaw_rad: float = math.nan
    lat_deg: float = math.nan
    lon_deg: float = math.nan
    alt_m: float = math.nan  # above mean sea level (negative under water)
    relative_alt_m: float = math.nan
    depth_m: float = math.nan

    def quaternion(self) -> tuple[float, float, float, float]:
        """(w, x, y, z) from roll, pitch, yaw (ZYX); NaNs when attitude is unknown."""
        r, p, y = self.roll_rad / 2, self.pitch_rad / 2, self.yaw_rad / 2
        cr, sr = math.cos(r), math.sin(r)
        cp, sp = math.cos(p), math.sin(p)
        cy, sy = math.cos(y), math.sin(y)
        return (
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        )


@dataclass(frozen=True, slots=True)
class VehicleState:
    """The latest of everything; ``link_ok`` is False after ``heartbeat_timeout_s``."""

    stamp_ns: int
    autopilot_sysid: int
    link_ok: bool
    armed: bool
    pose: Pose
    heading_deg: float = math.nan
    climb_m_s: float = math.nan
    water_temp_c: float = math.nan
    clock_offset_ns: int | None = None  # autopilot boot clock minus local clock
    time_unix_usec: int = 0

    def on_clock(self, shift_ns: int) -> VehicleState:
        """This state on another clock: ``shift_ns`` is that clock minus the local one (at
        the same moment). Every stamp moves by it (a pose stamp 0, none yet, stays 0), and
        ``clock_offset_ns`` then maps an autopilot time onto that clock:
        ``stamp_ns = time_boot_ms * 10**6 - clock_offset_ns``."""
        offset = self.clock_offset_ns
        pose_ns = self.pose.stamp_ns
        return replace(
            self,
            stamp_ns=self.stamp_ns + shift_ns,
            pose=replace(self.pose, stamp_ns=pose_ns + shift_ns if pose_ns else 0),
            clock_offset_ns=None if offset is None else offset - shift_ns,
        )


class VehicleTracker:
    """Tracks one autopilot. Feed it every decoded message; it keeps what it needs.

    ``autopilot_sysid`` 0 means "learn it from the first autopilot heartbeat" (a heartbeat
    from component 1 whose type is neither GCS, camera nor onboard controller).
    ``heartbeat_timeout_s`` and ``water_density_kg_m3`` are the runtime's settings
    (``mavlink.heartbeat_timeout_s``, the density of ``mavlink.water``), with no default here.
    """

    def __init__(
        self,
        *,
        heartbeat_timeout_s: float,
        water_density_kg_m3: float,
        autopilot_sysid: int = 0,
        ring_size: int = 256,
        surface_pressure_hpa: float | None = None,
    ) -> None:
        if ring_size < 1:
            raise ValueError(f"ring_size must be >= 1, got {ring_size}")
        if not 900.0 <= water_density_kg_m3 <= 1100.0:
            raise ValueError(f"water density must be 900..1100 kg/m^3, got {water_density_kg_m3}")
        if heartbeat_timeout_s <= 0:
            raise ValueError(f"heartbeat_timeout_s must be > 0, got {heartbeat_timeout_s}")
        self.autopilot_sysid = autopilot_sysid
        self.heartbeat_timeout_s = heartbeat_timeout_s
        self.water_density_kg_m3 = water_density_kg_m3
        self._timeout_ns = int(heartbeat_timeout_s * 1e9)
        self.surface_hpa: float | None = surface_pressure_hpa
        self.surface_assumed = False
        self._surface_samples: list[float] = []
        self._autopilot_depth_ns: int | None = None
        self.depth_source = ""  # "autopilot" | "pressure" | "" (none yet)
        self._ring: list[Pose | None] = [None] * ring_size
        self._head = 0  # next slot to write
        self._count = 0
        self._last_hb_ns: int | None = None
        self._armed = False
        self._pose = Pose(stamp_ns=0)
        self._heading = math.nan
        self._climb = math.nan
        self._temp_c = math.nan
        self._offset_ns: int | None = None  # autopilot boot ns - local ns
        self._offset_from_timesync = False
        self._ts_samples: deque[tuple[int, int]] = deque(maxlen=TIMESYNC_SAMPLES)  # (rtt, offset)
        self._unix_us = 0
        self._link_was_ok = False

    # --- feeding ---------------------------------------------------------------------------
    def is_autopilot(self, sysid: int, compid: int) -> bool:
        return self.autopilot_sysid != 0 and sysid == self.autopilot_sysid and compid == 1

    def feed(self, msg: Inbound, now_ns: int) -> bool:
        """Take one message; True if it changed the pose (a new ring entry was written)."""
        if isinstance(msg, Heartbeat):
            self._heartbeat(msg, now_ns)
            return False
        if not self.is_autopilot(msg.sysid, msg.compid):
            return False
        if isinstance(msg, Attitude):
            stamp = self._local_ns(msg.time_boot_ms, now_ns)
            att = dict(roll_rad=msg.roll, pitch_rad=msg.pitch, yaw_rad=msg.yaw)
            self._push(replace(self._pose, stamp_ns=stamp, **att))
            return True
        if isinstance(msg, GlobalPositionInt):
            stamp = self._local_ns(msg.time_boot_ms, now_ns)
            rel = msg.relative_alt / 1000.0
            self._autopilot_depth_ns = now_ns
            self.depth_source = "autopilot"
            depth = max(0.0, -rel)
            self._push(
                replace(
                    self._pose,
                    stamp_ns=stamp,
                    lat_deg=msg.lat / 1e7,
                    lon_deg=msg.lon / 1e7,
                    alt_m=msg.alt / 1000.0,
                    relative_alt_m=rel,
                    depth_m=depth,
                )
            )
            return True
        if isinstance(msg, ScaledPressure2):
            self._temp_c = msg.temperature_cdeg / 100.0
            depth = self.pressure_depth_m(msg.press_abs_hpa)
            recent = self._autopilot_depth_ns is not None and (
                now_ns - self._autopilot_depth_ns <= AUTOPILOT_DEPTH_S * 1e9
            )
            if recent or math.isnan(depth):
                return False
            self.depth_source = "pressure"
            stamp = self._local_ns(msg.time_boot_ms, now_ns)
            self._push(replace(self._pose, stamp_ns=stamp, depth_m=depth))
            return True
        if isinstance(msg, VfrHud):
            self._heading = float(msg.heading)
            self._climb = msg.climb
            return False
        if isinstance(msg, SystemTime):
            self._unix_us = msg.time_unix_usec
            if not self._offset_from_timesync and msg.time_boot_ms:
                self._offset_ns = msg.time_boot_ms * 1_000_000 - now_ns
            return False
        if isinstance(msg, Timesync):
            return False  # replies are resolved by timesync_reply(); requests by the loop
        return False

    def pressure_depth_m(self, press_abs_hpa: float) -> float:
        """Depth (m) of an absolute pressure (hPa); learns the surface from the first ones."""
        if self.surface_hpa is None:
            self._surface_samples.append(press_abs_hpa)
            if len(self._surface_samples) < SURFACE_SAMPLES:
                return math.nan
            first = sorted(self._surface_samples)[len(self._surface_samples) // 2]
            self.surface_assumed = first > MAX_AIR_HPA
            self.surface_hpa = STANDARD_HPA if self.surface_assumed else first
        return (press_abs_hpa - self.surface_hpa) * 100.0 / (self.water_density_kg_m3 * G)

    def timesync_reply(self, msg: Timesync, now_ns: int) -> None:
        """A TIMESYNC reply to our request sent at local ``msg.ts1`` ns, received at
        ``now_ns``: one sample of the offset (the module's docstring says which is kept)."""
        if msg.tc1 == 0 or msg.ts1 <= 0 or msg.ts1 > now_ns:
            return
        rtt = now_ns - msg.ts1
        if rtt > TIMESYNC_MAX_RTT_NS:
            return
        offset = msg.tc1 - (msg.ts1 + rtt // 2)
        if self._ts_samples:
            best_rtt, best = min(self._ts_samples)
            if abs(offset - best) > (rtt + best_rtt) // 2 + TIMESYNC_DRIFT_NS:
                self._ts_samples.clear()  # disjoint intervals: the autopilot's clock restarted
        self._ts_samples.append((rtt, offset))
        best_rtt, best = min(self._ts_samples)
        if best_rtt <= TIMESYNC_TRUSTED_RTT_NS or len(self._ts_samples) >= TIMESYNC_SETTLE:
            self._offset_ns = best
            self._offset_from_timesync = True

    @property
    def timesync_settled(self) -> bool:
        """True once a TIMESYNC offset is held from a reply within the trusted round trip
        (the loop then asks at its normal period, not again at once)."""
        return bool(self._ts_samples) and min(self._ts_samples)[0] <= TIMESYNC_TRUSTED_RTT_NS

    def _heartbeat(self, msg: Heartbeat, now_ns: int) -> None:
        if msg.compid != 1 or msg.autopilot == MAV_AUTOPILOT_INVALID:
            return
        if msg.type in (MAV_TYPE_GCS, MAV_TYPE_CAMERA, MAV_TYPE_ONBOARD_CONTROLLER):
            return
        if self.autopilot_sysid == 0:
            self.autopilot_sysid = msg.sysid
        if msg.sysid != self.autopilot_sysid:
            return
        self._last_hb_ns = now_ns
        self._armed = msg.armed

    def _local_ns(self, time_boot_ms: int, now_ns: int) -> int:
        if self._offset_ns is None or time_boot_ms <= 0:
            return now_ns
        local = time_boot_ms * 1_000_000 - self._offset_ns
        # a stale offset (autopilot rebooted) must not put samples in the future
        return local if abs(local - now_ns) < 2_000_000_000 else now_ns

    def _push(self, pose: Pose) -> None:
        self._pose = pose
        self._ring[self._head] = pose
        self._head = (self._head + 1) % len(self._ring)
        self._count = min(self._count + 1, len(self._ring))

    # --- reading ---------------------------------------------------------------------------
    @property
    def last_heartbeat_ns(self) -> int | None:
        """Local receive time of the autopilot's last heartbeat; None before the first."""
        return self._last_hb_ns

    def link_ok(self, now_ns: int) -> bool:
        return self._last_hb_ns is not None and now_ns - self._last_hb_ns <= self._timeout_ns

    def state(self, now_ns: int) -> VehicleState:
        return VehicleState(
            stamp_ns=now_ns,
            autopilot_sysid=self.autopilot_sysid,
            link_ok=self.link_ok(now_ns),
            armed=self._armed and self.link_ok(now_ns),
            pose=self._pose,
            heading_deg=self._heading,
            climb_m_s=self._climb,
            water_temp_c=self._temp_c,
            clock_offset_ns=self._offset_ns,
            time_unix_usec=self._unix_us,
        )

    def pose_at(self, stamp_ns: int) -> Pose | None:
        """The ring entry nearest in time to ``stamp_ns``; None before any telemetry."""
        best: Pose | None = None
        best_dt = 0
        for p in self._ring:
            if p is None:
                continue
            dt = abs(p.stamp_ns - stamp_ns)
            if best is None or dt < best_dt:
                best, best_dt = p, dt
        return best
