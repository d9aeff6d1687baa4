"""Pure codec of the projector wire protocol (SPEC.md): no I/O, no clocks, no threads.

``encode(msg, seq) -> bytes`` gives one frame as it goes on the wire::

    0x00 | COBS( env u8 | type u8 | seq u16 LE | body | CRC-16/CCITT-FALSE u16 BE ) | 0x00

``Decoder.feed(data) -> list[Frame]`` takes bytes in any chunking, resynchronises on the next
0x00 after garbage, and returns the valid frames. A broken frame is counted in
``Decoder.stats`` (by kind), never raised. The only exception any function here raises is
``ProjectorProtocolError`` (bad field in a message to encode, a bad frame given to
``decode_payload``, or something that is not bytes given to ``feed``).
"""

from __future__ import annotations

import binascii
import struct
from dataclasses import dataclass, field
from enum import IntEnum, IntFlag
from typing import ClassVar

from firmware_interface.projector.errors import ProjectorError

ENVELOPE_VERSION = 1  # layout of env/type/seq/CRC; frozen across protocol versions
PROTOCOL_VERSION = 1  # message set and bodies, negotiated by HELLO/VERSION
MAX_PAYLOAD_LEN = 64  # env..CRC, bytes, before COBS
# the keepalive time (SPEC.md "Keepalive"): HELLO's keepalive_ms is a u16 >= 100 ms, and the
# firmware enforces 2000 ms until a HELLO sets one (a host's setting is projector.keepalive_s)
KEEPALIVE_MIN_MS = 100
KEEPALIVE_MAX_MS = 0xFFFF
KEEPALIVE_BEFORE_HELLO_MS = 2000
MAX_ENCODED_LEN = MAX_PAYLOAD_LEN + 2  # COBS adds one byte per 254, plus one
_HEADER = struct.Struct("<BBH")
_CRC = struct.Struct(">H")


class ProjectorProtocolError(ProjectorError):
    """Bytes or a field value that break SPEC.md; ``kind`` says which rule.

    Kinds: ``cobs`` (bad stuffing), ``crc``, ``short``, ``oversize``, ``envelope`` (unknown
    envelope version), ``type`` (unknown message type), ``length`` (body length wrong for the
    type), ``value`` (a field out of range), ``input`` (not bytes).
    """

    KINDS: ClassVar[tuple[str, ...]] = (
        "cobs", "crc", "short", "oversize", "envelope", "type", "length", "value", "input",
    )  # fmt: skip

    def __init__(self, kind: str, reason: str) -> None:
        self.kind = kind
        self.reason = reason
        super().__init__(f"projector protocol error ({kind}): {reason}")


class MsgType(IntEnum):
    """Message type byte. Host -> firmware below 0x80, firmware -> host from 0x80."""

    HELLO = 0x01
    SET_OUTPUT = 0x02
    GET_STATUS = 0x03
    KEEPALIVE = 0x04
    TRIGGER = 0x05
    ACK = 0x80
    NACK = 0x81
    VERSION = 0x82
    STATUS = 0x83
    RX_ERROR = 0x84


class NackCode(IntEnum):
    """Why the firmware refused a request (NACK ``code``)."""

    UNKNOWN_TYPE = 1  # type byte not a request this firmware knows
    BAD_LENGTH = 2  # body length wrong for the type
    OUT_OF_RANGE = 3  # a field out of range (pattern id, intensity, trigger timing)
    BAD_VERSION = 4  # HELLO range excludes every version the firmware speaks (detail: min<<8|max)
    NOT_READY = 5  # no HELLO since boot: the host must handshake first
    FAULT_ACTIVE = 6  # output cannot go on: a cut-off fault is latched (detail: fault bits)
    UNSUPPORTED = 7  # a known but optional request this firmware lacks (TRIGGER)


class Fault(IntFlag):
    """Fault bits in STATUS ``faults``."""

    OVER_TEMP_DERATE = 0x01  # LED hot: intensity capped below the set value
    OVER_TEMP_CUTOFF = 0x02  # LED too hot: output forced off (latched until cool + new ON)
    LOW_BATTERY = 0x04  # battery below cut-off: output forced off (latched until recovered)
    WATCHDOG = 0x08  # host silent longer than the keepalive time: output was turned off


class Capability(IntFlag):
    """Capability bits in VERSION ``capabilities``."""

    TRIGGER = 0x01


def fault_names(bits: int) -> tuple[str, ...]:
    """Names of the set fault bits, lowest first; unknown bits as ``BIT<n>``."""
    names = []
    for n in range(16):
        if bits & (1 << n):
            try:
                names.append(Fault(1 << n).name or f"BIT{n}")
            except ValueError:
                names.append(f"BIT{n}")
    return tuple(names)


def _check(cond: bool, what: str) -> None:
    if not cond:
        raise ProjectorProtocolError("value", what)


def _u(v: int, bits: int, name: str) -> None:
    _check(isinstance(v, int) and 0 <= v < (1 << bits), f"{name}={v!r} not a u{bits}")


# ---------------------------------------------------------------- messages
class Message:
    """Base of every message; each subclass has ``TYPE``, ``pack()`` and ``unpack(body)``."""

    __slots__ = ()
    TYPE: ClassVar[MsgType]
    FMT: ClassVar[struct.Struct] = struct.Struct("<")

    def pack(self) -> bytes:
        return b""

    @classmethod
    def unpack(cls, body: bytes) -> Message:
        return cls()


@dataclass(frozen=True, slots=True)
class Hello(Message):
    """Host -> fw: protocol range the host speaks and the keepalive time to enforce (ms)."""

    TYPE: ClassVar[MsgType] = MsgType.HELLO
    FMT: ClassVar[struct.Struct] = struct.Struct("<BBH")
    proto_min: int = PROTOCOL_VERSION
    proto_max: int = PROTOCOL_VERSION
    keepalive_ms: int = KEEPALIVE_BEFORE_HELLO_MS

    def __post_init__(self) -> None:
        _u(self.proto_min, 8, "proto_min")
        _u(self.proto_max, 8, "proto_max")
        _check(self.proto_min <= self.proto_max, "proto_min > proto_max")
        _u(self.keepalive_ms, 16, "keepalive_ms")
        _check(self.keepalive_ms >= KEEPALIVE_MIN_MS,
               f"keepalive_ms={self.keepalive_ms} < {KEEPALIVE_MIN_MS}")  # fmt: skip

    def pack(self) -> bytes:
        return self.FMT.pack(self.proto_min, self.proto_max, self.keepalive_ms)

    @classmethod
    def unpack(cls, body: bytes) -> Hello:
        return cls(*cls.FMT.unpack(body))


@dataclass(frozen=True, slots=True)
class SetOutput(Message):
    """Host -> fw: output on/off, intensity 0..100 % (0.1 % steps on the wire), pattern id."""

    TYPE: ClassVar[MsgType] = MsgType.SET_OUTPUT
    FMT: ClassVar[struct.Struct] = struct.Struct("<BHB")
    on: bool = False
    intensity_pct: float = 100.0
    pattern_id: int = 0

    def __post_init__(self) -> None:
        _check(isinstance(self.on, bool), f"on={self.on!r} not a bool")
        _check(
            isinstance(self.intensity_pct, (int, float)) and 0.0 <= self.intensity_pct <= 100.0,
            f"intensity_pct={self.intensity_pct!r} outside 0..100",
        )
        _u(self.pattern_id, 8, "pattern_id")

    def pack(self) -> bytes:
        return self.FMT.pack(int(self.on), round(self.intensity_pct * 10), self.pattern_id)

    @classmethod
    def unpack(cls, body: bytes) -> SetOutput:
        on, permille, pattern = cls.FMT.unpack(body)
        _check(on in (0, 1), f"on byte {on} not 0/1")
        _check(permille <= 1000, f"intensity {permille} permille > 1000")
        return cls(bool(on), permille / 10, pattern)


@dataclass(frozen=True, slots=True)
class GetStatus(Message):
    """Host -> fw: ask for STATUS."""

    TYPE: ClassVar[MsgType] = MsgType.GET_STATUS

    @classmethod
    def unpack(cls, body: bytes) -> GetStatus:
        return cls()


@dataclass(frozen=True, slots=True)
class Keepalive(Message):
    """Host -> fw: "I am alive" (any valid request also feeds the firmware watchdog)."""

    TYPE: ClassVar[MsgType] = MsgType.KEEPALIVE

    @classmethod
    def unpack(cls, body: bytes) -> Keepalive:
        return cls()


@dataclass(frozen=True, slots=True)
class Trigger(Message):
    """Host -> fw: strobe ``count`` pulses of ``pulse_width_us`` every ``period_us``.

    ``count`` 0 stops, 0xFFFF runs until stopped. Pulses gate the output in sync with
    camera exposures; ``pulse_width_us <= period_us``.
    """

    TYPE: ClassVar[MsgType] = MsgType.TRIGGER
    FMT: ClassVar[struct.Struct] = struct.Struct("<IIH")
    pulse_width_us: int = 1000
    period_us: int = 100_000
    count: int = 0

    def __post_init__(self) -> None:
        _u(self.pulse_width_us, 32, "pulse_width_us")
        _u(self.period_us, 32, "period_us")
        _u(self.count, 16, "count")

    def pack(self) -> bytes:
        return self.FMT.pack(self.pulse_width_us, self.period_us, self.count)

    @classmethod
    def unpack(cls, body: bytes) -> Trigger:
        return cls(*cls.FMT.unpack(body))


@dataclass(frozen=True, slots=True)
class Ack(Message):
    """Fw -> host: request ``of`` (a MsgType value) done; seq echoes the request's."""

    TYPE: ClassVar[MsgType] = MsgType.ACK
    FMT: ClassVar[struct.Struct] = struct.Struct("<B")
    of: int = 0

    def __post_init__(self) -> None:
        _u(self.of, 8, "of")

    def pack(self) -> bytes:
        return self.FMT.pack(self.of)

    @classmethod
    def unpack(cls, body: bytes) -> Ack:
        return cls(*cls.FMT.unpack(body))


@dataclass(frozen=True, slots=True)
class Nack(Message):
    """Fw -> host: request ``of`` refused with ``code`` (NackCode) and a code-specific detail."""

    TYPE: ClassVar[MsgType] = MsgType.NACK
    FMT: ClassVar[struct.Struct] = struct.Struct("<BBH")
    of: int = 0
    code: int = 0
    detail: int = 0

    def __post_init__(self) -> None:
        _u(self.of, 8, "of")
        _u(self.code, 8, "code")
        _u(self.detail, 16, "detail")

    def pack(self) -> bytes:
        return self.FMT.pack(self.of, self.code, self.detail)

    @classmethod
    def unpack(cls, body: bytes) -> Nack:
        return cls(*cls.FMT.unpack(body))

    @property
    def code_name(self) -> str:
        try:
            return NackCode(self.code).name
        except ValueError:
            return f"CODE_{self.code}"


@dataclass(frozen=True, slots=True)
class Version(Message):
    """Fw -> host, reply to HELLO: chosen protocol, firmware version, capabilities, keepalive."""

    TYPE: ClassVar[MsgType] = MsgType.VERSION
    FMT: ClassVar[struct.Struct] = struct.Struct("<BBBBBH")
    proto: int = PROTOCOL_VERSION
    fw_major: int = 0
    fw_minor: int = 0
    fw_patch: int = 0
    capabilities: int = 0
    keepalive_ms: int = KEEPALIVE_BEFORE_HELLO_MS

    def __post_init__(self) -> None:
        for name in ("proto", "fw_major", "fw_minor", "fw_patch", "capabilities"):
            _u(getattr(self, name), 8, name)
        _u(self.keepalive_ms, 16, "keepalive_ms")

    def pack(self) -> bytes:
        return self.FMT.pack(
            self.proto, self.fw_major, self.fw_minor, self.fw_patch,
            self.capabilities, self.keepalive_ms,
        )  # fmt: skip

    @classmethod
    def unpack(cls, body: bytes) -> Version:
        return cls(*cls.FMT.unpack(body))

    @property
    def fw_version(self) -> str:
        return f"{self.fw_major}.{self.fw_minor}.{self.fw_patch}"


@dataclass(frozen=True, slots=True)
class Status(Message):
    """Fw -> host, reply to GET_STATUS. Wire units: permille, 0.01 degC, mV, mA, ms."""

    TYPE: ClassVar[MsgType] = MsgType.STATUS
    FMT: ClassVar[struct.Struct] = struct.Struct("<BHHBhHHHIHH")
    output_on: bool = False
    intensity_pct: float = 0.0  # set value
    effective_pct: float = 0.0  # after derating (0 when off)
    pattern_id: int = 0
    led_temp_c: float = 20.0
    battery_v: float = 0.0
    current_a: float = 0.0
    faults: int = 0
    uptime_s: float = 0.0
    boot_id: int = 0
    keepalive_ms: int = KEEPALIVE_BEFORE_HELLO_MS

    def __post_init__(self) -> None:
        _check(isinstance(self.output_on, bool), "output_on not a bool")
        for name in ("intensity_pct", "effective_pct"):
            v = getattr(self, name)
            _check(0.0 <= v <= 100.0, f"{name}={v!r} outside 0..100")
        _u(self.pattern_id, 8, "pattern_id")
        _check(-327.68 <= self.led_temp_c <= 327.67, f"led_temp_c={self.led_temp_c}")
        _check(0.0 <= self.battery_v <= 65.535, f"battery_v={self.battery_v}")
        _check(0.0 <= self.current_a <= 65.535, f"current_a={self.current_a}")
        _u(self.faults, 16, "faults")
        _check(0 <= round(self.uptime_s * 1000) < 2**32, f"uptime_s={self.uptime_s}")
        _u(self.boot_id, 16, "boot_id")
        _u(self.keepalive_ms, 16, "keepalive_ms")

    def pack(self) -> bytes:
        return self.FMT.pack(
            int(self.output_on),
            round(self.intensity_pct * 10),
            round(self.effective_pct * 10),
            self.pattern_id,
            round(self.led_temp_c * 100),
            round(self.battery_v * 1000),
            round(self.current_a * 1000),
            self.faults,
            round(self.uptime_s * 1000),
            self.boot_id,
            self.keepalive_ms,
        )

    @classmethod
    def unpack(cls, body: bytes) -> Status:
        on, sp, ep, pat, t, mv, ma, faults, up, boot, ka = cls.FMT.unpack(body)
        _check(on in (0, 1), f"output_on byte {on} not 0/1")
        return cls(
            bool(on), sp / 10, ep / 10, pat, t / 100, mv / 1000, ma / 1000, faults,
            up / 1000, boot, ka,
        )  # fmt: skip

    @property
    def fault_names(self) -> tuple[str, ...]:
        return fault_names(self.faults)


@dataclass(frozen=True, slots=True)
class RxError(Message):
    """Fw -> host, unsolicited: a frame was rejected (``count`` rejects since boot, mod 2^16).

    Sent with seq 0. The host may resend its pending request at once instead of timing out.
    """

    TYPE: ClassVar[MsgType] = MsgType.RX_ERROR
    FMT: ClassVar[struct.Struct] = struct.Struct("<H")
    count: int = 0

    def __post_init__(self) -> None:
        _u(self.count, 16, "count")

    def pack(self) -> bytes:
        return self.FMT.pack(self.count)

    @classmethod
    def unpack(cls, body: bytes) -> RxError:
        return cls(*cls.FMT.unpack(body))


MESSAGES: dict[int, type[Message]] = {
    m.TYPE: m
    for m in (Hello, SetOutput, GetStatus, Keepalive, Trigger, Ack, Nack, Version, Status, RxError)
}
REQUESTS = frozenset(t for t in MESSAGES if t < 0x80)


@dataclass(frozen=True, slots=True)
class Frame:
    """One decoded frame: sequence number (u16) and message."""

    seq: int
    msg: Message


# ---------------------------------------------------------------- CRC and COBS
def crc16(data: bytes) -> int:
    """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, no final xor), as SPEC.md
    defines it: b"123456789" -> 0x29B1. That is exactly the standard library's XMODEM-style
    ``binascii.crc_hqx`` started at 0xFFFF (C speed, no table of our own to get wrong)."""
    return binascii.crc_hqx(data, 0xFFFF)


def cobs_encode(data: bytes) -> bytes:
    """Consistent Overhead Byte Stuffing: the result holds no 0x00."""
    out = bytearray(b"\x00")
    code_pos, code = 0, 1
    for b in data:
        if b:
            out.append(b)
            code += 1
        if not b or code == 0xFF:
            out[code_pos] = code
            code_pos, code = len(out), 1
            out.append(0)
    out[code_pos] = code
    return bytes(out)


def cobs_decode(data: bytes) -> bytes:
    """Inverse of ``cobs_encode``; raises ProjectorProtocolError("cobs") on bad stuffing."""
    out = bytearray()
    i, n = 0, len(data)
    while i < n:
        code = data[i]
        if code == 0:
            raise ProjectorProtocolError("cobs", "0x00 inside a COBS block")
        end = i + code
        if end > n:
            raise ProjectorProtocolError("cobs", f"block of {code - 1} bytes overruns the frame")
        block = data[i + 1 : end]
        if 0 in block:
            raise ProjectorProtocolError("cobs", "0x00 inside a COBS block")
        out += block
        i = end
        if code < 0xFF and i < n:
            out.append(0)
    return bytes(out)


# ---------------------------------------------------------------- frames
def encode(msg: Message, seq: int = 0) -> bytes:
    """One wire frame (leading and trailing 0x00) for ``msg`` with sequence number ``seq``."""
    if not isinstance(msg, Message) or type(msg) not in MESSAGES.values():
        raise ProjectorProtocolError("type", f"{msg!r} is not a projector message")
    _u(seq, 16, "seq")
    payload = _HEADER.pack(ENVELOPE_VERSION, msg.TYPE, seq) + msg.pack()
    payload += _CRC.pack(crc16(payload))
    if len(payload) > MAX_PAYLOAD_LEN:  # pragma: no cover - every body is far below
        raise ProjectorProtocolError("oversize", f"{len(payload)} bytes > {MAX_PAYLOAD_LEN}")
    return b"\x00" + cobs_encode(payload) + b"\x00"


def decode_payload(payload: bytes) -> Frame:
    """One frame from its unstuffed payload (env..CRC); raises ProjectorProtocolError."""
    if len(payload) < _HEADER.size + _CRC.size:
        raise ProjectorProtocolError("short", f"{len(payload)} bytes < {_HEADER.size + 2}")
    if len(payload) > MAX_PAYLOAD_LEN:
        raise ProjectorProtocolError("oversize", f"{len(payload)} bytes > {MAX_PAYLOAD_LEN}")
    (crc,) = _CRC.unpack_from(payload, len(payload) - 2)
    if crc16(payload[:-2]) != crc:
        raise ProjectorProtocolError("crc", "CRC-16 mismatch")
    env, mtype, seq = _HEADER.unpack_from(payload)
    if env != ENVELOPE_VERSION:
        raise ProjectorProtocolError("envelope", f"envelope version {env} != {ENVELOPE_VERSION}")
    cls = MESSAGES.get(mtype)
    if cls is None:
        raise ProjectorProtocolError("type", f"unknown message type 0x{mtype:02x}")
    body = payload[_HEADER.size : -2]
    if len(body) != cls.FMT.size:
        raise ProjectorProtocolError(
            "length", f"{cls.__name__} body is {len(body)} bytes, expected {cls.FMT.size}"
        )
    try:
        return Frame(seq, cls.unpack(body))
    except (struct.error, ValueError, TypeError) as exc:  # defensive: unpack checks first
        raise ProjectorProtocolError("value", str(exc)) from exc


@dataclass(slots=True)
class DecoderStats:
    """Counters of a Decoder: frames returned and frames rejected, by error kind."""

    frames: int = 0
    rejected: dict[str, int] = field(default_factory=dict)

    @property
    def errors(self) -> int:
        return sum(self.rejected.values())


class Decoder:
    """Stream decoder: ``feed(bytes) -> list[Frame]``; resynchronises on the next 0x00.

    Never raises on line data: broken frames go to ``stats.rejected`` and ``last_error``.
    Raises ProjectorProtocolError("input") only when ``data`` is not bytes-like. A frame longer
    than ``MAX_ENCODED_LEN`` is discarded up to its delimiter, so memory stays bounded.
    """

    def __init__(self) -> None:
        self._buf = bytearray()
        self._overflow = False
        self.stats = DecoderStats()
        self.last_error: ProjectorProtocolError | None = None

    def feed(self, data: bytes | bytearray | memoryview) -> list[Frame]:
        if not isinstance(data, (bytes, bytearray, memoryview)):
            raise ProjectorProtocolError("input", f"feed() takes bytes, not {type(data).__name__}")
        parts = bytes(data).split(b"\x00")
        frames: list[Frame] = []
        for i, part in enumerate(parts):
            if i:
                self._finish(frames)
            if self._overflow:
                continue
            if len(self._buf) + len(part) > MAX_ENCODED_LEN:
                self._overflow = True
                self._buf.clear()
            else:
                self._buf += part
        return frames

    @property
    def pending(self) -> int:
        """Bytes of a frame begun but not yet delimited."""
        return len(self._buf)

    def flush(self) -> list[Frame]:
        """End the pending frame as if its 0x00 had arrived (the line went idle: a lost
        trailing delimiter then costs an idle gap, not a timeout). SPEC.md: idle flush."""
        frames: list[Frame] = []
        if self._buf or self._overflow:
            self._finish(frames)
        return frames

    def reset(self) -> None:
        """Drop a partial frame (e.g. after reopening the port)."""
        self._buf.clear()
        self._overflow = False

    def _finish(self, frames: list[Frame]) -> None:
        if self._overflow:
            self._reject(ProjectorProtocolError("oversize", f"frame > {MAX_ENCODED_LEN} bytes"))
        elif self._buf:
            try:
                frames.append(decode_payload(cobs_decode(bytes(self._buf))))
                self.stats.frames += 1
            except ProjectorProtocolError as exc:
                self._reject(exc)
        self._buf.clear()
        self._overflow = False

    def _reject(self, exc: ProjectorProtocolError) -> None:
        self.stats.rejected[exc.kind] = self.stats.rejected.get(exc.kind, 0) + 1
        self.last_error = exc
