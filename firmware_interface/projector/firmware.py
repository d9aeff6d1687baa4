"""Reference firmware of the projector controller, as SPEC.md says it behaves (no I/O).

``Firmware.receive(bytes) -> bytes`` takes what the host sent and returns what the controller
answers; ``Firmware.tick()`` advances the LED thermal model, the battery, the trigger strobe
and the keepalive watchdog to ``clock()``. It is not thread-safe: its owner (the emulator's
server loop) serialises calls. Time comes from the injected ``clock`` (seconds, monotonic).
"""

from __future__ import annotations

import math
import random
from collections.abc import Callable
from dataclasses import dataclass

from firmware_interface.projector import codec
from firmware_interface.projector.codec import Fault, NackCode

IDLE_FLUSH_S = 0.01  # line idle this long mid-frame: end the frame (its 0x00 may be lost)
CUTOFFS = Fault.OVER_TEMP_CUTOFF | Fault.LOW_BATTERY


@dataclass(frozen=True, slots=True)
class FirmwareConfig:
    """Behaviour of the emulated controller. Temperatures degC, voltages V, currents A."""

    fw_version: tuple[int, int, int] = (1, 0, 0)
    protocols: tuple[int, int] = (codec.PROTOCOL_VERSION, codec.PROTOCOL_VERSION)  # min, max
    capabilities: int = int(codec.Capability.TRIGGER)
    patterns: int = 4  # valid pattern ids: 0 .. patterns - 1
    default_keepalive_ms: int = codec.KEEPALIVE_BEFORE_HELLO_MS  # until a HELLO sets it
    ambient_c: float = 20.0
    heat_c_at_full: float = 45.0  # steady-state LED temperature rise at 100 % (water-cooled)
    thermal_tau_s: float = 30.0
    derate_start_c: float = 60.0  # above: intensity capped, linearly ...
    derate_floor_pct: float = 30.0  # ... down to this cap at cutoff_c
    cutoff_c: float = 80.0  # at or above: output forced off
    cutoff_clear_c: float = 70.0  # below: the cut-off latch clears
    battery_nominal_v: float = 14.8
    battery_r_ohm: float = 0.2  # internal resistance: sag under the drive current
    battery_drain_v_per_s: float = 0.0  # open-circuit voltage lost per second (fault injection)
    low_batt_cutoff_v: float = 12.0
    low_batt_clear_v: float = 12.8
    full_current_a: float = 1.5  # LED drive current at 100 %

    def __post_init__(self) -> None:
        if not self.cutoff_clear_c < self.cutoff_c or not self.derate_start_c < self.cutoff_c:
            raise ValueError("need derate_start_c, cutoff_clear_c < cutoff_c")
        if not self.low_batt_cutoff_v < self.low_batt_clear_v:
            raise ValueError("need low_batt_cutoff_v < low_batt_clear_v")
        if self.thermal_tau_s <= 0 or not 0 < self.patterns <= 256:
            raise ValueError("thermal_tau_s > 0 and 1 <= patterns <= 256")


@dataclass(frozen=True, slots=True)
class FirmwareSnapshot:
    """What the controller is doing now (for tests and the bench; not on the wire)."""

    output_on: bool
    intensity_pct: float
    effective_pct: float
    pattern_id: int
    led_temp_c: float
    battery_v: float
    current_a: float
    faults: tuple[str, ...]
    ready: bool
    boot_id: int
    boots: int
    uptime_s: float
    keepalive_s: float
    watchdog_trips: int
    last_off_s: float | None  # clock time the output last went off (None: never on)
    rx_frames: int
    rx_errors: int
    executed: int  # requests executed (retransmitted duplicates answered from cache excluded)
    duplicates: int
    triggers_fired: int


class Firmware:
    """The controller's state machine. See SPEC.md for the rules it implements."""

    def __init__(
        self,
        config: FirmwareConfig | None = None,
        *,
        clock: Callable[[], float],
        seed: int | None = None,
    ) -> None:
        self.config = config or FirmwareConfig()
        self._clock = clock
        self._rng = random.Random(seed)
        self._boots = 0
        self._led_temp_c = self.config.ambient_c
        self._battery_ocv = self.config.battery_nominal_v
        self._watchdog_trips = 0
        self._last_off_s: float | None = None
        self._boot()

    # ------------------------------------------------------------ lifecycle
    def _boot(self) -> None:
        now = self._clock()
        self._boots += 1
        self._boot_s = now
        self._boot_id = self._rng.randrange(1, 0x10000)
        self._ready = False
        self._keepalive_s = self.config.default_keepalive_ms / 1000
        self._on = False
        self._set_pct = 0.0
        self._pattern = 0
        self._faults = 0
        self._last_rx_s = now
        self._last_tick_s = now
        self._decoder = codec.Decoder()
        self._last_request: codec.Frame | None = None
        self._last_reply = b""
        self._rx_frames = 0
        self._executed = 0
        self._duplicates = 0
        self._trigger: codec.Trigger | None = None
        self._trigger_start_s = now
        self._triggers_fired = 0

    def reboot(self) -> None:
        """Reset as after a brown-out: output off, HELLO needed, new boot_id, uptime 0."""
        self.tick()
        if self._on:
            self._last_off_s = self._clock()
        self._boot()

    def set_environment(
        self, *, led_temp_c: float | None = None, battery_v: float | None = None
    ) -> None:
        """Force the LED temperature or the battery open-circuit voltage (fault injection)."""
        self.tick()
        if led_temp_c is not None:
            self._led_temp_c = float(led_temp_c)
        if battery_v is not None:
            self._battery_ocv = float(battery_v)
        self._check_limits(self._clock())

    # ------------------------------------------------------------ models
    def _cap_pct(self) -> float:
        c, t = self.config, self._led_temp_c
        if t <= c.derate_start_c:
            return 100.0
        frac = min(1.0, (t - c.derate_start_c) / (c.cutoff_c - c.derate_start_c))
        return 100.0 - frac * (100.0 - c.derate_floor_pct)

    def _effective_pct(self) -> float:
        return min(self._set_pct, self._cap_pct()) if self._on else 0.0

    def _current_a(self) -> float:
        return self.config.full_current_a * self._effective_pct() / 100.0

    def _battery_v(self) -> float:
        return max(0.0, self._battery_ocv - self._current_a() * self.config.battery_r_ohm)

    def _turn_off(self, now: float, fault: int = 0) -> None:
        if self._on:
            self._last_off_s = now
        self._on = False
        self._faults |= fault

    def _check_limits(self, now: float) -> None:
        c = self.config
        if self._led_temp_c >= c.cutoff_c:
            self._turn_off(now, Fault.OVER_TEMP_CUTOFF)
        elif self._led_temp_c < c.cutoff_clear_c:
            self._faults &= ~Fault.OVER_TEMP_CUTOFF
        if self._battery_v() < c.low_batt_cutoff_v:
            self._turn_off(now, Fault.LOW_BATTERY)
        elif self._battery_ocv >= c.low_batt_clear_v:
            self._faults &= ~Fault.LOW_BATTERY
        if self._on and self._cap_pct() < self._set_pct:
            self._faults |= Fault.OVER_TEMP_DERATE
        else:
            self._faults &= ~Fault.OVER_TEMP_DERATE

    def tick(self) -> None:
        """Advance thermal model, battery, strobe and watchdog to ``clock()``."""
        now = self._clock()
        dt = max(0.0, now - self._last_tick_s)
        self._last_tick_s = now
        c = self.config
        target = c.ambient_c + c.heat_c_at_full * self._effective_pct() / 100.0
        self._led_temp_c = target + (self._led_temp_c - target) * math.exp(-dt / c.thermal_tau_s)
        self._battery_ocv = max(0.0, self._battery_ocv - c.battery_drain_v_per_s * dt)
        if self._trigger is not None and self._trigger.count and self._on:
            n = int((now - self._trigger_start_s) * 1e6 // max(1, self._trigger.period_us))
            if self._trigger.count != 0xFFFF:
                n = min(n, self._trigger.count)
            self._triggers_fired = max(self._triggers_fired, n)
        # the safety rule: a host silent for longer than the keepalive time turns the output off
        if self._on and now - self._last_rx_s > self._keepalive_s:
            self._watchdog_trips += 1
            self._turn_off(now, Fault.WATCHDOG)
        self._check_limits(now)

    # ------------------------------------------------------------ protocol
    def receive(self, data: bytes) -> bytes:
        """Bytes from the host in, bytes to send back out (replies, then RX_ERROR if any).

        ``data`` empty means the line has been idle (IDLE_FLUSH_S): a pending partial frame is
        ended as if its delimiter had arrived (SPEC.md, idle flush)."""
        self.tick()
        errors_before = self._decoder.stats.errors
        out = bytearray()
        frames = self._decoder.feed(data) if data else self._decoder.flush()
        for frame in frames:
            if frame.msg.TYPE not in codec.REQUESTS:
                continue  # a reply type from the host: not ours to answer
            self._rx_frames += 1
            self._last_rx_s = self._clock()
            if frame == self._last_request:  # a retransmission: same answer, no second effect
                self._duplicates += 1
                out += self._last_reply
                continue
            reply = codec.encode(self._execute(frame.msg), frame.seq)
            self._executed += 1
            self._last_request, self._last_reply = frame, reply
            out += reply
        bad = self._decoder.stats.errors - errors_before
        if bad:
            out += codec.encode(codec.RxError(self._decoder.stats.errors & 0xFFFF), 0)
        return bytes(out)

    def _nack(self, msg: codec.Message, code: NackCode, detail: int = 0) -> codec.Nack:
        return codec.Nack(int(msg.TYPE), int(code), detail & 0xFFFF)

    def _execute(self, msg: codec.Message) -> codec.Message:
        now = self._clock()
        if isinstance(msg, codec.Hello):
            lo, hi = self.config.protocols
            chosen = min(msg.proto_max, hi)
            if chosen < max(msg.proto_min, lo):
                return self._nack(msg, NackCode.BAD_VERSION, (lo << 8) | hi)
            self._ready = True
            self._keepalive_s = msg.keepalive_ms / 1000
            major, minor, patch = self.config.fw_version
            return codec.Version(
                chosen, major, minor, patch, self.config.capabilities, msg.keepalive_ms
            )
        if not self._ready:
            return self._nack(msg, NackCode.NOT_READY)
        if isinstance(msg, codec.SetOutput):
            if msg.pattern_id >= self.config.patterns:
                return self._nack(msg, NackCode.OUT_OF_RANGE, msg.pattern_id)
            self._check_limits(now)
            if msg.on and self._faults & CUTOFFS:
                return self._nack(msg, NackCode.FAULT_ACTIVE, self._faults)
            self._faults &= ~Fault.WATCHDOG
            if msg.on:
                self._on = True
            else:
                self._turn_off(now)
            self._set_pct, self._pattern = float(msg.intensity_pct), msg.pattern_id
            self._check_limits(now)
            return codec.Ack(int(msg.TYPE))
        if isinstance(msg, codec.GetStatus):
            return self._status()
        if isinstance(msg, codec.Keepalive):
            return codec.Ack(int(msg.TYPE))
        if isinstance(msg, codec.Trigger):
            if not self.config.capabilities & codec.Capability.TRIGGER:
                return self._nack(msg, NackCode.UNSUPPORTED)
            if msg.count and (msg.period_us == 0 or msg.pulse_width_us > msg.period_us):
                return self._nack(msg, NackCode.OUT_OF_RANGE)
            self._trigger, self._trigger_start_s, self._triggers_fired = msg, now, 0
            return codec.Ack(int(msg.TYPE))
        return self._nack(msg, NackCode.UNKNOWN_TYPE)  # pragma: no cover - REQUESTS is closed

    def _status(self) -> codec.Status:
        return codec.Status(
            output_on=self._on,
            intensity_pct=self._set_pct,
            effective_pct=round(self._effective_pct(), 1),
            pattern_id=self._pattern,
            led_temp_c=max(-327.0, min(327.0, round(self._led_temp_c, 2))),
            battery_v=min(65.0, round(self._battery_v(), 3)),
            current_a=min(65.0, round(self._current_a(), 3)),
            faults=self._faults & 0xFFFF,
            uptime_s=min(4_000_000.0, self._clock() - self._boot_s),
            boot_id=self._boot_id,
            keepalive_ms=round(self._keepalive_s * 1000),
        )

    @property
    def rx_pending(self) -> int:
        """Bytes of a partial frame from the host (the server idle-flushes them)."""
        return self._decoder.pending

    def snapshot(self) -> FirmwareSnapshot:
        self.tick()
        return FirmwareSnapshot(
            output_on=self._on,
            intensity_pct=self._set_pct,
            effective_pct=self._effective_pct(),
            pattern_id=self._pattern,
            led_temp_c=self._led_temp_c,
            battery_v=self._battery_v(),
            current_a=self._current_a(),
            faults=codec.fault_names(self._faults),
            ready=self._ready,
            boot_id=self._boot_id,
            boots=self._boots,
            uptime_s=self._clock() - self._boot_s,
            keepalive_s=self._keepalive_s,
            watchdog_trips=self._watchdog_trips,
            last_off_s=self._last_off_s,
            rx_frames=self._rx_frames,
            rx_errors=self._decoder.stats.errors,
            executed=self._executed,
            duplicates=self._duplicates,
            triggers_fired=self._triggers_fired,
        )
