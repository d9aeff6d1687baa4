"""The vehicle link loop: our MAVLink camera component beside the autopilot.

``VehicleLinkLoop.step()`` does one non-blocking round: receive, answer the Camera Protocol,
track vehicle state, apply the capture policy, send HEARTBEAT (1 Hz, only while
``backend.healthy()``) and health (1 Hz: NAMED_VALUE_FLOAT, ONBOARD_COMPUTER_STATUS;
STATUSTEXT on changes). ``run(stop)`` repeats it in the caller's thread (start it in a
thread of its own) until ``stop`` is set; I/O errors close the link and it reopens with
back-off. The autopilot's heartbeat missing for ``heartbeat_timeout_s`` is "link lost".
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

from edge.control.backend import CameraBackend, Projector
from edge.control.policy import CapturePolicy, CapturePolicyConfig, Decision, PolicyInputs
from edge.core.errors import ConfigError, FormatError, LinkError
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
    CommandLong,
    Heartbeat,
    HeartbeatOut,
    NamedValueFloat,
    OnboardComputerStatus,
    Outbound,
    PhotoRecord,
    StatusText,
    StorageInfo,
    Timesync,
    TimesyncOut,
)
from firmware_interface.mavlink.signing import SigningSetup
from firmware_interface.mavlink.vehicle import VehicleState, VehicleTracker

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
}


@dataclass(frozen=True, slots=True)
class VehicleLinkConfig:
    """The loop's parameters. The runtime builds them from the config tree's ``[mavlink]``
    table (``edge.core.config.MavlinkConfig``, the one place a TOML file is read) in
    ``edge.runtime.side``; the knobs not in that table (periods, reads per step, niceness)
    are the loop's own. ``system_id`` 0: the autopilot's, learned from its heartbeat
    (``default_system_id`` until then). ``allowed_sysids`` empty: commands from anyone."""

    url: str
    component_id: int = 100
    system_id: int = 0
    default_system_id: int = 1
    allowed_sysids: tuple[int, ...] = (245, 255)
    allow_own_system: bool = True
    command_rate_hz: float = 20.0
    command_burst: int = 40
    heartbeat_period_s: float = 1.0
    health_period_s: float = 1.0
    heartbeat_timeout_s: float = 5.0
    timesync_period_s: float = 10.0
    index_path: str | None = None
    signing_key_path: str | None = None
    signing_timestamp_path: str | None = None
    allow_unsigned_telemetry: bool = True
    max_reads_per_step: int = 256
    poll_period_s: float = 0.01
    thread_nice: int = 10  # the link thread's niceness above the pipeline's (0: same)
    camera: CameraConfig = field(default_factory=CameraConfig)
    policy: CapturePolicyConfig = field(default_factory=CapturePolicyConfig)

    def __post_init__(self) -> None:
        try:
            parse_url(self.url)
        except MavlinkUrlError as exc:
            raise ConfigError("mavlink.url", exc.reason + f" ({self.url!r})") from exc
        if not 1 <= self.component_id <= 255:
            raise ConfigError("mavlink.component_id", f"must be 1..255, got {self.component_id}")
        if not 0 <= self.system_id <= 255 or not 1 <= self.default_system_id <= 255:
            raise ConfigError("mavlink.system_id", "must be 0 (learn) or 1..255")
        if any(not 1 <= s <= 255 for s in self.allowed_sysids):
            raise ConfigError(
                "mavlink.allowed_sysids", f"ids must be 1..255: {self.allowed_sysids}"
            )
        for key in ("command_rate_hz", "heartbeat_period_s", "health_period_s",
                    "heartbeat_timeout_s", "timesync_period_s", "poll_period_s"):  # fmt: skip
            if not getattr(self, key) > 0:
                raise ConfigError(f"mavlink.{key}", f"must be > 0, got {getattr(self, key)}")
        if self.command_burst < 1 or self.max_reads_per_step < 1:
            raise ConfigError("mavlink.command_burst", "command_burst and max_reads must be >= 1")
        if self.camera.component_id != self.component_id:
            object.__setattr__(
                self, "camera", dataclasses.replace(self.camera, component_id=self.component_id)
            )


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
        tmp = self.path.with_name(self.path.name + ".tmp")
        with open(tmp, "w") as f:
            json.dump({"next_image_index": int(next_index)}, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, self.path)


@dataclass(slots=True)
class LoopCounters:
    steps: int = 0
    errors: int = 0
    link_opens: int = 0
    heartbeats_sent: int = 0
    not_for_us: int = 0  # commands for other components
    health_sent: int = 0
    refused: dict[str, int] = field(default_factory=dict)
    last_error: str = ""


class _PolicyDevice:
    """What the camera state machine drives: the backend, with the policy in the way of
    continuous recording (a command starts it only if no stop condition holds)."""

    def __init__(self, loop: VehicleLinkLoop) -> None:
        self._loop = loop

    def storage(self) -> StorageInfo:
        return self._loop.backend.storage()

    def recording(self) -> bool:
        return self._loop.backend.recording()

    def take_photo(self) -> PhotoRecord | None:
        return self._loop.backend.take_photo()

    def start_video(self) -> None:
        loop = self._loop
        loop.commanded = True
        d = loop.apply_policy(loop.now_s())
        if not d.record:
            loop.commanded = False
            raise CaptureRefused(d.reason)

    def stop_video(self) -> None:
        loop = self._loop
        loop.commanded = False
        loop.apply_policy(loop.now_s())


class VehicleLinkLoop:
    """Owns the MAVLink link; see the module docstring. Not thread-safe: one thread runs it.

    ``clock_ns``: monotonic ns (the runtime's clock); ``wall_clock``: Unix seconds.
    ``link``: a ready ``MavlinkLink`` (tests), else one is built from ``config``.
    """

    def __init__(
        self,
        config: VehicleLinkConfig,
        backend: CameraBackend,
        *,
        projector: Projector | None = None,
        clock_ns: Callable[[], int] = time.monotonic_ns,
        wall_clock: Callable[[], float] = time.time,
        link: MavlinkLink | None = None,
        on_outbound: Callable[[Outbound], bool] | None = None,
    ) -> None:
        self.config = config
        self.backend = backend
        self.projector = projector
        self._clock_ns = clock_ns
        self._wall = wall_clock
        self._on_outbound = on_outbound  # test hook: return False to drop a message
        self.tracker = VehicleTracker(
            autopilot_sysid=config.system_id, heartbeat_timeout_s=config.heartbeat_timeout_s
        )
        signing = None
        if config.signing_key_path:
            try:
                signing = SigningSetup.from_files(
                    config.signing_key_path,
                    config.signing_timestamp_path,
                    allow_unsigned_telemetry=config.allow_unsigned_telemetry,
                )
            except SigningKeyError as exc:
                raise ConfigError("mavlink.signing_key_path", str(exc)) from exc
        self.link = link or MavlinkLink(
            config.url,
            source_system=config.system_id or config.default_system_id,
            source_component=config.component_id,
            signing=signing,
            keep=self._keep,
            keep_command=self._keep_command,
            wall_clock=wall_clock,
        )
        self.guard = CommandGuard(
            allowed_sysids=config.allowed_sysids,
            allow_own_system=config.allow_own_system,
            require_signed=self.link.signing is not None,
            rate_hz=config.command_rate_hz,
            burst=config.command_burst,
        )
        self.index_store = ImageIndexStore(config.index_path)
        self._saved_index = self.index_store.load()
        t0 = self.now_s()
        self.camera = CameraProtocol(
            _PolicyDevice(self),
            config=config.camera,
            next_index=self._saved_index,
            pose_at=self.tracker.pose_at,
            boot_s=t0,
        )
        self.policy = CapturePolicy(config.policy)
        self.commanded = False
        self.counters = LoopCounters()
        self.decision: Decision | None = None
        self._next_hb = t0
        self._next_health = t0
        self._next_timesync = t0
        self._next_open = t0
        self._backoff_s = 0.5
        self._pending_ts: set[int] = set()
        self._health: Mapping[str, float] = {}
        self._boot_s = t0
        self._out: list[Outbound] = []

    # --- helpers ---------------------------------------------------------------------------
    def now_s(self) -> float:
        return self._clock_ns() / 1e9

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
        return target_component in (0, self.config.component_id)

    def _emit(self, msg: Outbound) -> None:
        self._out.append(msg)

    def _flush(self) -> None:
        out, self._out = self._out, []
        for msg in out:
            if self._on_outbound is not None and not self._on_outbound(msg):
                continue
            self.link.send(msg)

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
        }
        for k, v in self.guard.counters.refused.items():
            d[f"refused_{k}"] = v
        return d

    # --- the round -------------------------------------------------------------------------
    def step(self) -> None:
        """One non-blocking round. Raises only on programming errors; I/O errors reopen."""
        now = self.now_s()
        self.counters.steps += 1
        if not self.link.is_open:
            if now < self._next_open:
                return
            try:
                self.link.open()
                self.counters.link_opens += 1
                self._backoff_s = 0.5
            except (MavlinkIOError, MavlinkUnavailableError) as exc:
                self._fail(now, str(exc))
                return
        try:
            msgs = self.link.recv(self.config.max_reads_per_step)
        except MavlinkIOError as exc:
            self._fail(now, str(exc))
            return
        now_ns = self._clock_ns()
        for msg in msgs:
            self._dispatch(msg, now, now_ns)
        for out in self.camera.tick(now):
            self._emit(out)
        self.apply_policy(now)
        if self.camera.next_index != self._saved_index:
            self.index_store.save(self.camera.next_index)
            self._saved_index = self.camera.next_index
        self._periodic(now, now_ns)
        try:
            self._flush()
        except MavlinkIOError as exc:
            self._fail(now, str(exc))

    def _fail(self, now: float, reason: str) -> None:
        self.counters.errors += 1
        self.counters.last_error = reason
        self.link.close()
        self._next_open = now + self._backoff_s
        self._backoff_s = min(10.0, self._backoff_s * 2)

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
                self._pending_ts.discard(msg.ts1)
                self.tracker.timesync_reply(msg, now_ns)
            return
        if isinstance(msg, Heartbeat):
            before = self.tracker.autopilot_sysid
            self.tracker.feed(msg, now_ns)
            if self.tracker.autopilot_sysid and self.tracker.autopilot_sysid != before:
                self.link.system_id = self.tracker.autopilot_sysid
            return
        if self.tracker.feed(msg, now_ns):  # type: ignore[arg-type]
            self.backend.on_vehicle_state(self.tracker.state(now_ns))

    def apply_policy(self, now: float) -> Decision:
        """Run the policy on the latest inputs and switch recording and projector."""
        st: VehicleState = self.tracker.state(int(now * 1e9))
        h = self._health
        disk = h.get("disk_free_mb", math.nan)
        if math.isnan(disk):
            try:
                disk = self.backend.storage().available_mib
            except Exception:  # an unknown disk figure stops nothing by itself
                disk = math.nan
        heard = self.tracker.autopilot_sysid != 0
        d = self.policy.step(
            PolicyInputs(
                armed=st.armed,
                depth_m=st.pose.depth_m,
                link_ok=st.link_ok or not heard,  # never heard one: nothing was lost
                disk_free_mib=disk,
                cpu_temp_c=h.get("cpu_temp_c", math.nan),
                commanded=self.commanded,
            )
        )
        if d.cancel_command:
            self.commanded = False
        recording = self.backend.recording()
        if d.record and not recording:
            self.backend.start_video()
        elif not d.record and recording:
            self.backend.stop_video()
        self.camera.note_video(d.record, now)
        if d.changed:
            if self.projector is not None:
                self.projector.set_on(d.projector_on)
            if self.decision is not None:  # the first decision is the start state, not news
                verb = "recording" if d.record else "stopped"
                self._status(f"{verb}: {d.reason}", d.severity)
        self.decision = d
        return d

    def _status(self, text: str, severity: int = SEVERITY_INFO) -> None:
        self._emit(StatusText(severity, ("auv-edge " + text)[:50]))

    def _periodic(self, now: float, now_ns: int) -> None:
        c = self.config
        if now >= self._next_hb:
            self._next_hb = max(self._next_hb + c.heartbeat_period_s, now)
            if self.backend.healthy():
                self._emit(HeartbeatOut())
                self.counters.heartbeats_sent += 1
        if now >= self._next_health:
            self._next_health = max(self._next_health + c.health_period_s, now)
            self._send_health(now)
        if now >= self._next_timesync and self.tracker.autopilot_sysid:
            self._next_timesync = now + c.timesync_period_s
            self._pending_ts = {now_ns}
            self._emit(TimesyncOut(tc1=0, ts1=now_ns))

    def _send_health(self, now: float) -> None:
        prev = self._health
        self._health = h = dict(self.backend.health())
        boot_ms = int((now - self._boot_s) * 1000) & 0xFFFFFFFF
        for key, name in HEALTH_NAMES.items():
            v = h.get(key, math.nan)
            self._emit(NamedValueFloat(boot_ms, name, float(v)))
        pcfg = self.config.policy
        disk, pdisk = h.get("disk_free_mb", math.nan), prev.get("disk_free_mb", math.nan)
        if disk < pcfg.low_disk_mib and not pdisk < pcfg.low_disk_mib:
            self._status(f"low disk: {disk:.0f} MiB free", SEVERITY_WARNING)
        try:
            s = self.backend.storage()
        except Exception:  # report what we have; a disk error shows as zeros
            s = StorageInfo(0.0, 0.0, 0.0)
        temp = h.get("cpu_temp_c", math.nan)
        self._emit(
            OnboardComputerStatus(
                time_usec=int(self._wall() * 1e6),
                uptime_ms=boot_ms,
                cpu_combined_pct=255,
                temperature_board_c=127 if math.isnan(temp) else int(max(-128, min(126, temp))),
                ram_usage_mib=0,
                ram_total_mib=0,
                storage_usage_mib=int(s.used_mib),
                storage_total_mib=int(s.total_mib),
            )
        )
        self.counters.health_sent += 1

    # --- running ---------------------------------------------------------------------------
    def run(self, stop: threading.Event) -> None:
        """Step until ``stop`` is set; errors are counted, backed off, never raised.

        The thread lowers its own scheduling priority by ``config.thread_nice`` (Linux
        threads are tasks): under a flood it yields the cores to the pipeline, the socket
        buffer overflows and the kernel drops the excess (a ground station resends a
        command it saw no ACK for)."""
        if self.config.thread_nice and hasattr(os, "setpriority"):
            try:
                tid = threading.get_native_id()
                os.setpriority(os.PRIO_PROCESS, tid, os.getpriority(os.PRIO_PROCESS, tid)
                               + self.config.thread_nice)  # fmt: skip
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
                stop.wait(self.config.poll_period_s)
        finally:
            self.close()

    def open(self) -> None:
        """Open the link now (raises LinkError), instead of on the first ``step``."""
        try:
            self.link.open()
            self.counters.link_opens += 1
        except (MavlinkIOError, MavlinkUnavailableError) as exc:
            raise LinkError(self.config.url, str(exc)) from exc

    def close(self) -> None:
        if self.camera.next_index != self._saved_index:
            self.index_store.save(self.camera.next_index)
            self._saved_index = self.camera.next_index
        self.link.close()


def start_thread(loop: VehicleLinkLoop, stop: threading.Event) -> threading.Thread:
    """Run ``loop`` in a daemon thread named ``vehicle-link``; join it after setting ``stop``."""
    t = threading.Thread(target=loop.run, args=(stop,), name="vehicle-link", daemon=True)
    t.start()
    return t
