"""The vehicle link loop: our MAVLink camera component beside the autopilot.

``VehicleLinkLoop.step()`` does one round that never waits: (re)open the link when due,
receive, answer the Camera Protocol, track vehicle state; then, whether the link is up or
not, run the camera's tick (it collects photo results from ``backend.photo_desk`` and times
out shots: a photo request goes from the camera component to the desk, two objects), apply
the capture policy (``backend.set_recording``), pass on the runtime's notices, and send HEARTBEAT
(1 Hz, only while ``backend.healthy()``) and health (1 Hz: NAMED_VALUE_FLOAT for each value
the backend has, ONBOARD_COMPUTER_STATUS; STATUSTEXT on changes). ``run(stop)`` repeats it
in the caller's thread (start it in a thread of its own) until ``stop`` is set; I/O errors
close the link and it reopens with back-off.

The autopilot's heartbeat missing for ``mavlink.heartbeat_timeout_s`` (by default one lost
beat of ArduSub's 1 Hz) is "link lost", seen by the policy on the next step even while the
transport is down or reconnecting, so recording stops within 3 s of the last heartbeat.
STATUSTEXT "recording: ..." / "stopped: ..." go out only when the recording request really
changes.

While the link is closed, or listens (``udpin``, ``tcpin``) and no peer has spoken since it
opened, the news (STATUSTEXT, CAMERA_IMAGE_CAPTURED) waits in a short backlog for one and the
rest (heartbeats, health, ACKs: stale by then) is dropped.

The image index is saved in the round that used one; a save that fails (its folder on a
disk that is full, read-only or gone) is a warning to the GCS, once per outage, and is
retried every ``INDEX_RETRY_S``: the round goes on, so heartbeats and answers never stop
for it (they once did: the default index folder did not exist under ``run -o ELSEWHERE``).
"""

from __future__ import annotations

import json
import logging
import math
import os
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TypeVar

from edge.control.backend import CameraBackend
from edge.control.policy import CapturePolicy, Decision, PolicyInputs
from edge.core.config import MavlinkConfig
from edge.core.errors import ConfigError, FormatError, LinkError
from firmware_interface.common.files import atomic_text
from firmware_interface.mavlink.camera import (
    CameraConfig,
    CameraProtocol,
    CaptureRefused,
)
from firmware_interface.mavlink.errors import (
    MavlinkIOError,
    MavlinkUnavailableError,
    MavlinkUrlError,
    SigningKeyError,
)
from firmware_interface.mavlink.guard import CommandGuard
from firmware_interface.mavlink.link import LinkCounters, MavlinkLink, parse_url
from firmware_interface.mavlink.messages import (
    INT8_UNUSED,
    MSG_ATTITUDE,
    MSG_COMMAND_INT,
    MSG_COMMAND_LONG,
    MSG_GLOBAL_POSITION_INT,
    MSG_HEARTBEAT,
    MSG_SCALED_PRESSURE2,
    MSG_SYSTEM_TIME,
    MSG_TIMESYNC,
    MSG_VFR_HUD,
    SEVERITY_INFO,
    SEVERITY_WARNING,
    UINT8_UNUSED,
    UINT32_UNUSED,
    CameraImageCaptured,
    CommandLong,
    Heartbeat,
    HeartbeatOut,
    NamedValueFloat,
    OnboardComputerStatus,
    Outbound,
    StatusText,
    StorageInfo,
    Timesync,
    TimesyncOut,
)
from firmware_interface.mavlink.signing import SigningSetup
from firmware_interface.mavlink.vehicle import Pose, VehicleState, VehicleTracker

TELEMETRY_IDS = frozenset(
    {
        MSG_ATTITUDE,
        MSG_GLOBAL_POSITION_INT,
        MSG_VFR_HUD,
        MSG_SCALED_PRESSURE2,
        MSG_SYSTEM_TIME,
        MSG_TIMESYNC,
    }
)
# NAMED_VALUE_FLOAT names (10 chars at most) for the health snapshot keys
HEALTH_NAMES = {
    "fps": "fps",
    "latency_ms": "latency_ms",
    "valid_ratio": "valid",
    "target_range_m": "range_m",
    "cpu_temp_c": "cpu_temp",
    "disk_free_mb": "disk_mb",
    "cpu_load_pct": "cpu_pct",
    "ram_used_mib": "ram_mib",
    "calibrated": "calibrated",
}
BACKLOG = 32  # news kept while the link is closed
INDEX_RETRY_S = 1.0  # a failed image index save is tried again after this
T = TypeVar("T")
log = logging.getLogger("edge.control")


# The loop's own pacing and limits: no TOML key holds them (the settings are the config
# tree's ``[mavlink]`` table, ``edge.core.config.MavlinkConfig``, which the loop takes as it is)
DEFAULT_SYSTEM_ID = 1  # our system id until the autopilot's heartbeat names its own
ALLOW_OWN_SYSTEM = True  # the vehicle's own system (a mission) may command the camera
ALLOW_UNSIGNED_TELEMETRY = True  # with signing: unsigned non-command messages are read
COMMAND_BURST = 40  # the command guard's bucket per sender (at ``mavlink.command_rate_hz``)
HEARTBEAT_PERIOD_S = 1.0
HEALTH_PERIOD_S = 1.0
TIMESYNC_PERIOD_S = 10.0
TIMESYNC_RETRY_S = 1.0  # ... this after a reply while none came back within the trusted trip
TIMESYNC_PENDING = 4  # requests whose (late) reply is still taken
MAX_READS_PER_STEP = 256
POLL_PERIOD_S = 0.01
THREAD_NICE = 10  # the link thread's niceness above the pipeline's (0: same)


class ImageIndexStore:
    """The next image index, in a small JSON file written atomically (only ever grows)."""

    def __init__(self, path: str | os.PathLike[str] | None) -> None:
        self.path = Path(path) if path else None

    def load(self) -> int:
        if self.path is None or not self.path.exists():
            return 0
        try:
            value = json.loads(self.path.read_text())["next_image_index"]
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise FormatError(str(self.path), f"not an image index file ({exc})") from exc
        if not isinstance(value, int) or value < 0:
            raise FormatError(str(self.path), f"next_image_index must be an int >= 0: {value!r}")
        return value

    def save(self, next_index: int) -> None:
        if self.path is None:
            return
        self.path.parent.mkdir(parents=True, exist_ok=True)  # "recordings/" may not exist yet
        with atomic_text(self.path) as f:
            json.dump({"next_image_index": int(next_index)}, f)


@dataclass(slots=True)
class LoopCounters:
    steps: int = 0
    errors: int = 0
    link_opens: int = 0
    heartbeats_sent: int = 0
    not_for_us: int = 0  # commands for other components
    health_sent: int = 0
    backend_errors: int = 0  # a backend call raised (the round went on without it)
    index_errors: int = 0  # image index saves that failed (retried)
    dropped_while_down: int = 0  # outbound messages dropped while the link was closed
    refused: dict[str, int] = field(default_factory=dict)
    last_error: str = ""


class _PolicyDevice:
    """What the camera state machine drives: the backend, with the policy in the way of
    continuous recording (a command starts it only if no stop condition holds). Every call
    returns at once: recording is a request the runtime serves (photos are not here: the
    camera asks the backend's photo desk itself)."""

    def __init__(self, loop: VehicleLinkLoop) -> None:
        self._loop = loop

    def storage(self) -> StorageInfo:
        return self._loop.backend.storage()

    def start_video(self) -> None:
        loop = self._loop
        loop.commanded = True
        d = loop.apply_policy(loop.now_s())
        if not d.record:
            loop.commanded = False
            loop._status(f"refused: {d.message}", d.severity)
            raise CaptureRefused(d.message)

    def stop_video(self) -> None:
        loop = self._loop
        loop.commanded = False
        loop.apply_policy(loop.now_s())


class VehicleLinkLoop:
    """Owns the MAVLink link; see the module docstring. Not thread-safe: one thread runs it.

    ``mavlink``: the config tree's ``[mavlink]`` table as it is (its defaults and ranges are
    the only ones; ``system_id`` 0: the autopilot's, learned from its heartbeat, and
    ``DEFAULT_SYSTEM_ID`` until then; ``allowed_system_ids`` empty: commands from anyone;
    ``index_file`` "": no image index kept). ``resolution_px``: (width, height) of the camera,
    for CAMERA_INFORMATION. A URL or signing key the link cannot use is a ConfigError naming
    its key (``mavlink.url``, ``mavlink.signing_key_file``).
    ``clock_ns``: the loop's own clock, monotonic ns (periods, timeouts, the pose ring);
    ``wall_clock``: the recording's clock, Unix seconds (the runtime's ``clock_ns``): photo
    stamps come in on it, and vehicle states go out on it (``unix_ns``).
    ``link``: a ready ``MavlinkLink`` (tests), else one is built from ``mavlink``.
    """

    def __init__(
        self,
        mavlink: MavlinkConfig,
        backend: CameraBackend,
        *,
        resolution_px: tuple[int, int] = (0, 0),
        clock_ns: Callable[[], int] = time.monotonic_ns,
        wall_clock: Callable[[], float] = time.time,
        link: MavlinkLink | None = None,
        on_outbound: Callable[[Outbound], bool] | None = None,
    ) -> None:
        m = mavlink
        try:
            parse_url(m.url)
        except MavlinkUrlError as exc:
            raise ConfigError("mavlink.url", exc.reason + f" ({m.url!r})") from exc
        self.mavlink = m
        self.backend = backend
        self._clock_ns = clock_ns
        self._wall = wall_clock
        self._on_outbound = on_outbound  # test hook: return False to drop a message
        self.tracker = VehicleTracker(
            autopilot_sysid=m.system_id,
            heartbeat_timeout_s=m.heartbeat_timeout_s,
            water_density_kg_m3=m.water_density_kg_m3,
        )
        signing = None
        if m.signing_key_file:
            try:
                signing = SigningSetup.from_files(
                    m.signing_key_file,
                    m.signing_timestamp_file or None,
                    allow_unsigned_telemetry=ALLOW_UNSIGNED_TELEMETRY,
                )
            except SigningKeyError as exc:
                raise ConfigError("mavlink.signing_key_file", str(exc)) from exc
        self.link = link or MavlinkLink(
            m.url,
            source_system=m.system_id or DEFAULT_SYSTEM_ID,
            source_component=m.component_id,
            signing=signing,
            keep=self._keep,
            keep_command=self._keep_command,
            wall_clock=wall_clock,
        )
        self.guard = CommandGuard(
            allowed_sysids=m.allowed_system_ids,
            allow_own_system=ALLOW_OWN_SYSTEM,
            require_signed=self.link.signing is not None,
            rate_hz=m.command_rate_hz,
            burst=COMMAND_BURST,
        )
        self.index_store = ImageIndexStore(m.index_file or None)
        self._saved_index = self.index_store.load()
        self._next_index_save = 0.0  # a failed save waits until then
        self._index_failing = False
        t0 = self.now_s()
        self.camera = CameraProtocol(
            _PolicyDevice(self),
            photos=backend.photo_desk,
            config=CameraConfig(
                component_id=m.component_id,
                resolution_h_px=resolution_px[0],
                resolution_v_px=resolution_px[1],
            ),
            next_index=self._saved_index,
            pose_at=self._photo_pose,
            boot_s=t0,
        )
        self.policy = CapturePolicy(m.capture)
        self.commanded = False
        self.counters = LoopCounters()
        self.decision: Decision | None = None
        self._requested: bool | None = None  # the recording state we last asked for
        self._next_hb = t0
        self._next_health = t0
        self._next_timesync = t0
        self._next_open = t0
        self._backoff_s = 0.5
        self._pending_ts: deque[int] = deque(maxlen=TIMESYNC_PENDING)  # requests' ts1, ns
        self._health: Mapping[str, float] = {}
        self._cpu_history: deque[int] = deque(maxlen=10)  # ONBOARD_COMPUTER_STATUS, newest first
        self._boot_s = t0
        self._out: list[Outbound] = []
        self._backlog: deque[Outbound] = deque(maxlen=BACKLOG)
        # the transport's outage: since when (this loop's clock) and its first error
        self.down_since_ns: int | None = None
        self.down_reason = ""

    # --- helpers ---------------------------------------------------------------------------
    def now_s(self) -> float:
        return self._clock_ns() / 1e9

    def now_ns(self) -> int:
        return self._clock_ns()

    def _keep(self, sysid: int, compid: int, msgid: int) -> bool:
        """Header filter: commands and heartbeats from anyone, telemetry from the autopilot."""
        if msgid in (MSG_COMMAND_LONG, MSG_COMMAND_INT, MSG_HEARTBEAT):
            return True
        if msgid in TELEMETRY_IDS:
            return self.tracker.is_autopilot(sysid, compid)
        return False

    def _keep_command(self, target_system: int, target_component: int) -> bool:
        """Payload filter of commands: for our system (or all) and our component (or all);
        the camera protocol still checks broadcasts (``CameraProtocol.addressed``)."""
        own = self.link.system_id if hasattr(self, "link") else 0
        if target_system not in (0, own) and own:
            return False
        return target_component in (0, self.mavlink.component_id)

    def _emit(self, msg: Outbound) -> None:
        self._out.append(msg)

    def _backend(self, fn: Callable[[], T], default: T) -> T:
        """A backend call that must not cost the rest of the round (the policy still runs)."""
        try:
            return fn()
        except Exception as exc:  # a broken backend is reported, never fatal to the link
            self.counters.backend_errors += 1
            self.counters.last_error = f"backend: {type(exc).__name__}: {exc}"
            return default

    def _flush(self, now: float) -> None:
        out, self._out = self._out, []
        if not self.link.has_peer:  # closed, or listening with no one heard since it opened
            for msg in out:
                if isinstance(msg, (StatusText, CameraImageCaptured)):
                    if len(self._backlog) == self._backlog.maxlen:
                        self.counters.dropped_while_down += 1
                    self._backlog.append(msg)
                else:
                    self.counters.dropped_while_down += 1
            return
        if self._backlog:
            out = [*self._backlog, *out]
            self._backlog.clear()
        try:
            for msg in out:
                if self._on_outbound is not None and not self._on_outbound(msg):
                    continue
                self.link.send(msg)
        except MavlinkIOError as exc:
            self._fail(now, str(exc))

    @property
    def link_counters(self) -> LinkCounters:
        return self.link.counters

    def dropped(self) -> dict[str, int]:
        """Everything dropped so far, by reason (for health and the flood benchmark)."""
        c = self.link.counters
        d = {
            "filtered": c.filtered,
            "garbage_bytes": c.garbage_bytes,
            "bad_packets": c.bad_packets,
            "signing_refused": c.signing_refused,
            "backlog_steps": c.backlog,
            "commands_not_for_us": self.counters.not_for_us,
            "while_link_down": self.counters.dropped_while_down,
            "photo_shots_skipped": self.camera.counters.skipped_shots,
        }
        for k, v in dict(self.guard.counters.refused).items():  # read from the supervisor: a copy
            d[f"refused_{k}"] = v
        return d

    # --- the round -------------------------------------------------------------------------
    def step(self) -> None:
        """One round that never waits. Raises only on programming errors; I/O errors reopen.

        The transport comes first and may fail; everything after it runs every time, so
        the policy sees a silent autopilot whatever the socket is doing."""
        now = self.now_s()
        self.counters.steps += 1
        self._receive(now)
        now_ns = self._clock_ns()
        for out in self.camera.tick(now):
            self._emit(out)
        self.apply_policy(now)
        notices: list[tuple[int, str]] = self._backend(self.backend.notices, [])
        for severity, text in notices:
            self._status(text, severity)
        self._save_index(now)
        self._periodic(now, now_ns)
        self._flush(now)

    def _receive(self, now: float) -> None:
        if not self.link.is_open:
            if now < self._next_open:
                return
            try:
                self.link.open()
                self.counters.link_opens += 1
                self._backoff_s = 0.5
                self.down_since_ns = None
            except (MavlinkIOError, MavlinkUnavailableError) as exc:
                self._fail(now, str(exc))
                return
        try:
            msgs = self.link.recv(MAX_READS_PER_STEP)
        except MavlinkIOError as exc:
            self._fail(now, str(exc))
            return
        now_ns = self._clock_ns()
        for msg in msgs:
            self._dispatch(msg, now, now_ns)

    def local_ns(self, unix_ns: int) -> int:
        """A Unix-ns stamp (a frame's capture time) on this loop's clock, the pose ring's."""
        return unix_ns + self._clock_ns() - int(self._wall() * 1e9)

    def unix_ns(self, local_ns: int) -> int:
        """A stamp of this loop's clock on the recording's (Unix ns): ``local_ns`` inverted,
        with the two clocks' difference as it is now (a stepped wall clock moves it)."""
        return local_ns + int(self._wall() * 1e9) - self._clock_ns()

    def pose_at_unix(self, unix_ns: int) -> Pose | None:
        """The vehicle pose nearest to a Unix-ns stamp (read from other threads: the ring
        is a fixed list whose entries are replaced whole)."""
        return self.tracker.pose_at(self.local_ns(unix_ns))

    def _photo_pose(self, unix_ns: int) -> Pose | None:
        """The pose for a photo result's capture stamp (Unix ns; 0: unknown, the latest)."""
        return self.tracker.pose_at(self.local_ns(unix_ns) if unix_ns > 0 else self._clock_ns())

    def _save_index(self, now: float, *, retry_now: bool = False) -> None:
        """Persist the next image index when it changed; a failure is reported, not raised."""
        if self.camera.next_index == self._saved_index:
            return
        if not retry_now and now < self._next_index_save:
            return
        try:
            self.index_store.save(self.camera.next_index)
        except OSError as exc:
            self.counters.index_errors += 1
            self.counters.last_error = f"image index: {exc}"
            self._next_index_save = now + INDEX_RETRY_S
            if not self._index_failing:
                self._index_failing = True
                log.warning("image index %s not saved (%s); retrying", self.index_store.path, exc)
                self._status(f"image index not saved: {exc.strerror or exc}", SEVERITY_WARNING)
            return
        self._saved_index = self.camera.next_index
        if self._index_failing:
            self._index_failing = False
            log.info("image index %s saved again", self.index_store.path)
            self._status("image index saved again")

    def _fail(self, now: float, reason: str) -> None:
        self.counters.errors += 1
        self.counters.last_error = reason
        self._went_down(reason)
        self.link.close()
        self._next_open = now + self._backoff_s
        self._backoff_s = min(5.0, self._backoff_s * 2)

    def _dispatch(self, msg: object, now: float, now_ns: int) -> None:
        if isinstance(msg, CommandLong):
            self.camera.system_id = self.link.system_id
            if not self.camera.addressed(msg):
                self.counters.not_for_us += 1
                return
            reason = self.guard.check(msg, now, self.link.system_id)
            if reason is not None:
                return
            for out in self.camera.handle(msg, now):
                self._emit(out)
            return
        if isinstance(msg, Timesync):
            if not self.tracker.is_autopilot(msg.sysid, msg.compid):
                return
            if msg.tc1 == 0:  # a request: answer with our clock
                self._emit(TimesyncOut(tc1=now_ns, ts1=msg.ts1))
            elif msg.ts1 in self._pending_ts:
                self._pending_ts.remove(msg.ts1)
                self.tracker.timesync_reply(msg, now_ns)
                if not self.tracker.timesync_settled:  # a long round trip: ask again soon
                    self._next_timesync = min(self._next_timesync, now + TIMESYNC_RETRY_S)
            return
        if isinstance(msg, Heartbeat):
            before = self.tracker.autopilot_sysid
            self.tracker.feed(msg, now_ns)
            if self.tracker.autopilot_sysid and self.tracker.autopilot_sysid != before:
                self.link.system_id = self.tracker.autopilot_sysid
            return
        if self.tracker.feed(msg, now_ns):  # type: ignore[arg-type]
            state = self.tracker.state(now_ns).on_clock(self.unix_ns(0))  # the recording's
            self._backend(lambda: self.backend.on_vehicle_state(state), None)

    def apply_policy(self, now: float) -> Decision:
        """Run the policy on the latest inputs; ask the backend to switch recording when the
        decision differs from what was last asked (and tell the GCS: a real start or stop)."""
        st: VehicleState = self.tracker.state(int(now * 1e9))
        h = self._health
        disk = h.get("disk_free_mb", math.nan)
        if math.isnan(disk):
            disk = self._backend(lambda: self.backend.storage().available_mib, math.nan)
        heard = self.tracker.autopilot_sysid != 0
        last_hb = self.tracker.last_heartbeat_ns
        d = self.policy.step(
            PolicyInputs(
                armed=st.armed,
                depth_m=st.pose.depth_m,
                link_ok=st.link_ok or not heard,  # never heard one: nothing was lost
                disk_free_mib=disk,
                cpu_temp_c=h.get("cpu_temp_c", math.nan),
                commanded=self.commanded,
                heartbeat_age_s=math.nan if last_hb is None else now - last_hb / 1e9,
            )
        )
        if d.cancel_command:
            self.commanded = False
        if self._requested is None:  # the runtime's state at start is ours to keep or change
            self._requested = self._backend(self.backend.recording, False)
        if d.record != self._requested:
            self._requested = d.record
            self._backend(lambda: self.backend.set_recording(d.record, d.message), None)
            self._status(f"{'recording' if d.record else 'stopped'}: {d.message}", d.severity)
        self.camera.note_video(d.record, now)
        self.decision = d
        return d

    def _status(self, text: str, severity: int = SEVERITY_INFO) -> None:
        self._emit(StatusText(severity, ("auv-edge " + text)[:50]))

    def _periodic(self, now: float, now_ns: int) -> None:
        if now >= self._next_hb:
            self._next_hb = max(self._next_hb + HEARTBEAT_PERIOD_S, now)
            if self._backend(self.backend.healthy, False):
                self._emit(HeartbeatOut())
                self.counters.heartbeats_sent += 1
        if now >= self._next_health:
            self._next_health = max(self._next_health + HEALTH_PERIOD_S, now)
            self._send_health(now)
        if now >= self._next_timesync and self.tracker.autopilot_sysid and self.link.is_open:
            self._next_timesync = now + TIMESYNC_PERIOD_S
            self._pending_ts.append(now_ns)
            self._emit(TimesyncOut(tc1=0, ts1=now_ns))

    def _send_health(self, now: float) -> None:
        prev = self._health
        raw: Mapping[str, float] = self._backend(self.backend.health, {})
        # only real values: a key without a sensor behind it is absent, never NaN
        self._health = h = {k: float(v) for k, v in raw.items() if math.isfinite(v)}
        boot_ms = int((now - self._boot_s) * 1000) & 0xFFFFFFFF
        for key, name in HEALTH_NAMES.items():
            if key in h:
                self._emit(NamedValueFloat(boot_ms, name, h[key]))
        pcfg = self.mavlink.capture
        disk, pdisk = h.get("disk_free_mb", math.nan), prev.get("disk_free_mb", math.nan)
        if disk < pcfg.low_disk_mib and not pdisk < pcfg.low_disk_mib:
            self._status(f"low disk: {disk:.0f} MiB free", SEVERITY_WARNING)
        s = self._backend(self.backend.storage, StorageInfo(0.0, 0.0, 0.0))
        load, temp = h.get("cpu_load_pct"), h.get("cpu_temp_c")
        self._cpu_history.appendleft(
            UINT8_UNUSED if load is None else int(max(0, min(100, round(load))))
        )
        used, total = h.get("ram_used_mib"), h.get("ram_total_mib")
        self._emit(
            OnboardComputerStatus(
                time_usec=int(self._wall() * 1e6),
                uptime_ms=boot_ms,
                cpu_combined_pct=tuple(self._cpu_history),
                temperature_board_c=INT8_UNUSED
                if temp is None
                else int(max(-128, min(126, round(temp)))),
                ram_usage_mib=UINT32_UNUSED if used is None else round(used),
                ram_total_mib=UINT32_UNUSED if total is None else round(total),
                storage_usage_mib=int(s.used_mib),
                storage_total_mib=int(s.total_mib),
            )
        )
        self.counters.health_sent += 1

    # --- running ---------------------------------------------------------------------------
    def run(self, stop: threading.Event) -> None:
        """Step until ``stop`` is set; errors are counted, backed off, never raised.

        The thread lowers its own scheduling priority by ``THREAD_NICE`` (Linux
        threads are tasks): under a flood it yields the cores to the pipeline, the socket
        buffer overflows and the kernel drops the excess (a ground station resends a
        command it saw no ACK for)."""
        if THREAD_NICE and hasattr(os, "setpriority"):
            try:
                tid = threading.get_native_id()
                os.setpriority(os.PRIO_PROCESS, tid, os.getpriority(os.PRIO_PROCESS, tid)
                               + THREAD_NICE)  # fmt: skip
            except OSError:
                pass
        try:
            while not stop.is_set():
                try:
                    self.step()
                except Exception as exc:  # loop level: report, back off, go on
                    self.counters.errors += 1
                    self.counters.last_error = f"{type(exc).__name__}: {exc}"
                    stop.wait(0.5)
                    continue
                stop.wait(POLL_PERIOD_S)
        finally:
            self.close()

    def open(self) -> None:
        """Open the link now (raises LinkError, not logged: the caller reports it), instead
        of on the first ``step``."""
        try:
            self.link.open(log_failure=False)
            self.counters.link_opens += 1
            self.down_since_ns = None
        except (MavlinkIOError, MavlinkUnavailableError) as exc:
            self._went_down(str(exc))
            raise LinkError(self.mavlink.url, str(exc)) from exc

    def _went_down(self, reason: str) -> None:
        """The transport failed: an outage starts now, unless one is going on (its first
        error stays its reason: one fault per outage, not one per retry)."""
        if self.down_since_ns is None:  # the reason first: another thread reads both
            self.down_reason = reason
            self.down_since_ns = self._clock_ns()

    def close(self) -> None:
        self._save_index(self.now_s(), retry_now=True)
        self.link.close()


def start_thread(loop: VehicleLinkLoop, stop: threading.Event) -> threading.Thread:
    """Run ``loop`` in a daemon thread named ``vehicle-link``; join it after setting ``stop``."""
    t = threading.Thread(target=loop.run, args=(stop,), name="vehicle-link", daemon=True)
    t.start()
    return t
