"""Host driver of the projector: request/response, keepalive, status cache, reconnect.

::

    drv = ProjectorDriver("/dev/serial/by-id/usb-...", keepalive_s=2.0)
    drv.open()                       # HELLO handshake; ProjectorVersionError on mismatch
    drv.set_output(True, 80.0, pattern_id=1)
    drv.status()                     # cached ProjectorStatus, never blocks on the line
    drv.close()                      # output off (best effort), port closed, thread joined

One request is on the line at a time (a lock serialises callers and the driver's own thread).
A request is sent, then resent with the same sequence number after a timeout (growing by
``backoff`` up to ``max_timeout_s``), or ``error_grace_s`` after a broken frame or an
RX_ERROR showed that the line ate something; after ``retries`` resends it fails with
ProjectorTimeout. The firmware answers a resend from its cache, so a command never takes
effect twice.

The background thread (``run(stop)``, one iteration ``step()``) polls GET_STATUS every
``poll_s`` (1 s) and sends KEEPALIVE when the line has been idle for ``keepalive_s / 4``. A
serial error (unplug) marks the link down; the thread reopens the URL with backoff (at most
``reconnect_max_s`` apart), handshakes again and re-applies the last ``set_output``. A
firmware reboot (NACK NOT_READY) is handled the same way, in place.

Errors: ProjectorLinkDown (port absent or failed), ProjectorTimeout, ProjectorNack (with the
firmware's code), ProjectorVersionError, ProjectorProtocolError (a field out of range).
"""

from __future__ import annotations

import dataclasses
import random
import threading
import time
import urllib.parse
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

from firmware_interface.projector import codec
from firmware_interface.projector.codec import MsgType, NackCode
from firmware_interface.projector.errors import (
    ProjectorError,
    ProjectorLinkDown,
    ProjectorNack,
    ProjectorTimeout,
    ProjectorVersionError,
)

READ_SLICE_S = 0.02  # longest a port read blocks: the resolution of timeouts
REPLY_TIMEOUT_S = 0.25  # the first reply's timeout (``timeout_s``; `auv-edge projector --timeout`)
CUTOFF_FAULTS = frozenset({"OVER_TEMP_CUTOFF", "LOW_BATTERY"})


class ProjectorPort(Protocol):
    """A byte pipe to the controller. Every method raises OSError when the device fails."""

    def read_some(self) -> bytes:
        """Bytes waiting now, or after at most ~READ_SLICE_S; b"" if none arrived."""
        ...

    def write(self, data: bytes) -> None: ...

    def close(self) -> None: ...


class SerialPort:
    """ProjectorPort over pyserial: a device path, ``serial:///dev/ttyX?baud=N``, ``loop://``,
    ``socket://host:port`` or any other pyserial URL. 8N1, 115200 baud unless ``?baud=``."""

    def __init__(self, url: str, baudrate: int = 115200) -> None:
        try:
            import serial
        except ImportError as exc:  # pragma: no cover - pyserial is a dependency
            raise ProjectorLinkDown(
                url, "pyserial is not installed (pip install pyserial)"
            ) from exc
        target, baud = parse_url(url, baudrate)
        self._ser = serial.serial_for_url(
            target, baudrate=baud, timeout=READ_SLICE_S, write_timeout=1.0
        )

    def read_some(self) -> bytes:
        data = bytes(self._ser.read(1))
        if data:
            waiting = self._ser.in_waiting
            if waiting:
                data += bytes(self._ser.read(waiting))
        return data

    def write(self, data: bytes) -> None:
        self._ser.write(data)

    def close(self) -> None:
        self._ser.close()


def parse_url(url: str, baudrate: int = 115200) -> tuple[str, int]:
    """``serial:///dev/ttyUSB0?baud=N`` -> ("/dev/ttyUSB0", N); other URLs pass through.

    Raises ProjectorLinkDown for an empty URL or a bad ``baud``.
    """
    if not url:
        raise ProjectorLinkDown(url, "empty port URL")
    if not url.startswith("serial://"):
        return url, baudrate
    parts = urllib.parse.urlsplit(url)
    query = urllib.parse.parse_qs(parts.query)
    try:
        baud = int(query.get("baud", [str(baudrate)])[0])
    except ValueError:
        raise ProjectorLinkDown(url, "baud= is not an integer") from None
    if not parts.path or baud <= 0:
        raise ProjectorLinkDown(url, "expected serial:///dev/DEVICE[?baud=N]")
    return parts.path, baud


@dataclass(frozen=True, slots=True)
class ProjectorCounters:
    """Since the driver was made. ``crc_errors`` counts every frame the host decoder rejected
    (CRC, stuffing, length); ``retries`` every resend; ``timeouts`` every attempt that timed
    out; ``failures`` requests that failed after all retries."""

    requests: int = 0
    retries: int = 0
    timeouts: int = 0
    failures: int = 0
    crc_errors: int = 0
    nacks: int = 0
    reconnects: int = 0
    link_drops: int = 0
    reboots: int = 0
    reasserts: int = 0  # output re-sent because the firmware had turned it off (watchdog ...)


@dataclass(frozen=True, slots=True)
class ProjectorStatus:
    """The driver's cached view. Readings are None until the first STATUS arrives.

    ``stamp_ns``: clock time (ns) of the last STATUS read (0: never). ``intensity_pct`` is the
    set value, ``effective_pct`` what the LED gets after derating (0 when off).
    """

    connected: bool = False
    output_on: bool = False
    intensity_pct: float = 0.0
    effective_pct: float = 0.0
    pattern_id: int = 0
    led_temp_c: float | None = None
    battery_v: float | None = None
    current_a: float | None = None
    faults: tuple[str, ...] = ()
    uptime_s: float | None = None
    fw_version: str | None = None
    keepalive_s: float | None = None
    stamp_ns: int = 0
    last_error: str | None = None
    counters: ProjectorCounters = ProjectorCounters()

    def as_dict(self) -> dict[str, Any]:
        """JSON-able dict (faults as a list, counters nested) for the recorder and health."""
        d = dataclasses.asdict(self)
        d["faults"] = list(self.faults)
        return d


STATUS_JSON_SCHEMA: dict[str, Any] = {
    "title": "auv_edge.ProjectorStatus",
    "type": "object",
    "properties": {
        "connected": {"type": "boolean"},
        "output_on": {"type": "boolean"},
        "intensity_pct": {"type": "number"},
        "effective_pct": {"type": "number"},
        "pattern_id": {"type": "integer"},
        "led_temp_c": {"type": ["number", "null"]},
        "battery_v": {"type": ["number", "null"]},
        "current_a": {"type": ["number", "null"]},
        "faults": {"type": "array", "items": {"type": "string"}},
        "uptime_s": {"type": ["number", "null"]},
        "fw_version": {"type": ["string", "null"]},
        "keepalive_s": {"type": ["number", "null"]},
        "stamp_ns": {"type": "integer"},
        "last_error": {"type": ["string", "null"]},
        "counters": {
            "type": "object",
            "properties": {
                f.name: {"type": "integer"} for f in dataclasses.fields(ProjectorCounters)
            },
        },
    },
}

_EXPECT: dict[MsgType, type[codec.Message]] = {
    MsgType.HELLO: codec.Version,
    MsgType.GET_STATUS: codec.Status,
}
_RESEND = object()


def _answers(reply: codec.Message, request: MsgType, want: type[codec.Message]) -> bool:
    if isinstance(reply, codec.Nack):
        return reply.of == request
    if isinstance(reply, codec.Ack):
        return want is codec.Ack and reply.of == request
    return isinstance(reply, want)


class ProjectorDriver:
    """Thread-safe driver of one projector controller at ``url`` (see the module docstring).

    ``keepalive_s``: the firmware's silence limit (sent in HELLO; the runtime passes
    ``projector.keepalive_s``, the default is the firmware's own until a HELLO, SPEC.md); the
    host keeps the line busy at a quarter of it. ``timeout_s``: first reply timeout;
    ``retries``: resends after the first send. ``error_grace_s``: after a broken frame, how
    long a reply may still arrive before the resend (echoes of the same damage arrive
    meanwhile). ``clock``: monotonic seconds (stamps and deadlines; must advance in real
    time).
    ``port_factory``: opens a ProjectorPort from the URL (default: pyserial's SerialPort).
    """

    def __init__(
        self,
        url: str,
        *,
        keepalive_s: float = codec.KEEPALIVE_BEFORE_HELLO_MS / 1000,
        timeout_s: float = REPLY_TIMEOUT_S,
        retries: int = 5,
        backoff: float = 2.0,
        max_timeout_s: float = 0.5,
        error_grace_s: float = 0.01,
        poll_s: float = 1.0,
        reconnect_max_s: float = 0.5,
        protocols: tuple[int, int] = (codec.PROTOCOL_VERSION, codec.PROTOCOL_VERSION),
        clock: Callable[[], float] = time.monotonic,
        port_factory: Callable[[str], ProjectorPort] | None = None,
    ) -> None:
        lo_s, hi_s = codec.KEEPALIVE_MIN_MS / 1000, codec.KEEPALIVE_MAX_MS / 1000
        if not lo_s <= keepalive_s <= hi_s:
            raise ValueError(f"keepalive_s={keepalive_s} outside {lo_s:g}..{hi_s:g} s")
        if timeout_s <= 0 or max_timeout_s < timeout_s or retries < 0 or backoff < 1.0:
            raise ValueError("need 0 < timeout_s <= max_timeout_s, retries >= 0, backoff >= 1")
        if poll_s <= 0 or reconnect_max_s <= 0:
            raise ValueError("poll_s and reconnect_max_s must be > 0")
        parse_url(url)
        self.url = url
        self.keepalive_s = keepalive_s
        self.timeout_s = timeout_s
        self.retries = retries
        self.backoff = backoff
        self.max_timeout_s = max_timeout_s
        self.error_grace_s = error_grace_s
        self.poll_s = poll_s
        self.reconnect_max_s = reconnect_max_s
        self.protocols = protocols
        self._clock = clock
        self._factory: Callable[[str], ProjectorPort] = port_factory or SerialPort
        self._io = threading.RLock()  # one request on the line at a time
        self._state = threading.Lock()  # guards _status and _n
        self._port: ProjectorPort | None = None
        self._decoder = codec.Decoder()
        self._seq = random.randrange(1, 0x10000)
        self._desired: codec.SetOutput | None = None
        self._cutoff_seen = False  # a cut-off fault seen since the last set_output()
        self._boot_id: int | None = None
        self._last_tx_s = -1e9
        self._last_poll_s = -1e9
        self._want_open = False
        self._ever_connected = False
        self._reconnect_at_s = 0.0
        self._reconnect_wait_s = 0.05
        self._fails = 0
        self._n = {f.name: 0 for f in dataclasses.fields(ProjectorCounters)}
        self._status = ProjectorStatus()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    # ------------------------------------------------------------ public API
    def open(self, *, require: bool = True, background: bool = True) -> None:
        """Open the port, handshake, start the keepalive/poll thread.

        ``require``: raise (ProjectorLinkDown, ProjectorTimeout, ProjectorVersionError) if the
        first connect fails; else keep trying in the background. ``background=False`` runs no
        thread: the caller drives ``step()`` (and must do so more often than keepalive_s / 4).
        """
        self._want_open = True
        try:
            with self._io:
                if self._port is None:
                    self._connect()
        except ProjectorError as exc:
            self._publish(last_error=str(exc))
            if require:
                self._want_open = False
                raise
        if background and self._thread is None:
            self._stop.clear()
            self._thread = threading.Thread(
                target=self.run, args=(self._stop,), name="projector-driver"
            )
            self._thread.start()

    def close(self, *, turn_off: bool = True) -> None:
        """Stop the thread; send output off (one try, unless ``turn_off=False``); close."""
        self._want_open = False
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=10.0)
            self._thread = None
        with self._io:
            if self._port is not None and turn_off:
                self._desired = codec.SetOutput(False, 0.0, 0)
                try:
                    self._transact(self._desired, retries=1)
                except ProjectorError:
                    pass  # the firmware watchdog turns it off anyway
            self._drop_port()
        self._publish(connected=False)

    def __enter__(self) -> ProjectorDriver:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def set_output(self, on: bool, intensity_pct: float = 100.0, pattern_id: int = 0) -> None:
        """Output on/off at ``intensity_pct`` (0..100) with ``pattern_id``; returns once ACKed.

        The request is remembered and re-applied after a reconnect or firmware reboot, also
        when this call raises ProjectorLinkDown (link down now). Raises ProjectorNack
        (FAULT_ACTIVE: a cut-off is latched; OUT_OF_RANGE: unknown pattern), ProjectorTimeout,
        ProjectorProtocolError (a value out of range).
        """
        msg = codec.SetOutput(bool(on), float(intensity_pct), int(pattern_id))
        with self._io:
            self._desired = msg
            self._cutoff_seen = False
            try:
                self._request(msg)
            except ProjectorNack as exc:
                if exc.code == NackCode.FAULT_ACTIVE:
                    self._cutoff_seen = True  # refused: no automatic ON until asked again
                raise
            self._publish(output_on=msg.on, intensity_pct=msg.intensity_pct,
                          pattern_id=msg.pattern_id)  # fmt: skip

    def trigger(self, pulse_width_us: int, period_us: int, count: int) -> None:
        """Strobe ``count`` pulses (0 stops, 0xFFFF: until stopped). NACK UNSUPPORTED if the
        firmware lacks the TRIGGER capability."""
        with self._io:
            self._request(codec.Trigger(pulse_width_us, period_us, count))

    def keepalive(self) -> None:
        """Send one KEEPALIVE now (the thread does this by itself)."""
        with self._io:
            self._request(codec.Keepalive())

    def refresh_status(self) -> ProjectorStatus:
        """Read STATUS from the firmware now (blocks up to the retry budget); update the cache."""
        with self._io:
            self._refresh()
        return self.status()

    def status(self) -> ProjectorStatus:
        """The cached status (polled ~1 Hz by the thread); never blocks on the line."""
        with self._state:
            return dataclasses.replace(self._status, counters=ProjectorCounters(**self._n))

    # ------------------------------------------------------------ loop
    def run(self, stop: threading.Event) -> None:
        """Background loop: ``step()`` every ~0.05 s until ``stop`` is set."""
        while not stop.wait(min(0.05, self.keepalive_s / 20)):
            self.step()

    def step(self) -> None:
        """One iteration: reconnect if due, else poll status or keepalive if due.

        Catches ProjectorError (recorded in ``status().last_error``); never raises it.
        """
        if not self._want_open:
            return
        now = self._clock()
        if self._port is None:
            if now >= self._reconnect_at_s:
                self._try_reconnect()
            return
        if not self._io.acquire(timeout=0.05):
            return  # a caller is on the line: its traffic feeds the watchdog
        try:
            if self._port is None:
                return
            if now - self._last_poll_s >= self.poll_s:
                self._refresh()
                self._reassert()
            elif now - self._last_tx_s >= self.keepalive_s / 4:
                self._request(codec.Keepalive())
        except ProjectorError as exc:
            self._publish(last_error=str(exc))
        finally:
            self._io.release()

    # ------------------------------------------------------------ internals (hold _io)
    def _count(self, name: str, n: int = 1) -> None:
        with self._state:
            self._n[name] += n

    def _publish(self, **changes: Any) -> None:
        with self._state:
            self._status = dataclasses.replace(self._status, **changes)

    def _try_reconnect(self) -> None:
        with self._io:
            if self._port is not None:
                return
            try:
                self._connect()
            except ProjectorError as exc:
                self._publish(last_error=str(exc))
                self._reconnect_at_s = self._clock() + self._reconnect_wait_s
                self._reconnect_wait_s = min(self.reconnect_max_s, self._reconnect_wait_s * 2)

    def _connect(self) -> None:
        try:
            self._port = self._factory(self.url)
        except OSError as exc:  # pyserial's SerialException is an OSError
            raise ProjectorLinkDown(self.url, str(exc)) from exc
        except ValueError as exc:  # pyserial: malformed URL
            raise ProjectorLinkDown(self.url, str(exc)) from exc
        self._decoder.reset()
        try:
            self._handshake()
            self._reapply()
            self._refresh()
        except ProjectorError:
            self._drop_port()
            raise
        if self._ever_connected:
            self._count("reconnects")
        self._ever_connected = True
        self._reconnect_wait_s = 0.05
        self._publish(connected=True, last_error=None)

    def _handshake(self) -> None:
        lo, hi = self.protocols
        hello = codec.Hello(lo, hi, round(self.keepalive_s * 1000))
        reply = self._transact(hello)
        if isinstance(reply, codec.Nack):
            if reply.code == NackCode.BAD_VERSION:
                raise ProjectorVersionError((lo, hi), (reply.detail >> 8, reply.detail & 0xFF))
            self._count("nacks")
            raise ProjectorNack("HELLO", reply.code, reply.code_name, reply.detail)
        assert isinstance(reply, codec.Version)
        if not lo <= reply.proto <= hi:
            raise ProjectorVersionError((lo, hi), (reply.proto, reply.proto))
        self._publish(fw_version=reply.fw_version, keepalive_s=reply.keepalive_ms / 1000)

    def _request(self, msg: codec.Message, *, rehello: bool = True) -> codec.Message:
        """Send ``msg`` and return its reply; a NOT_READY NACK (firmware rebooted) triggers a
        new handshake and re-apply, then one more try. Other NACKs raise ProjectorNack."""
        if self._port is None:
            raise ProjectorLinkDown(self.url, "not connected")
        reply = self._transact(msg)
        if isinstance(reply, codec.Nack) and reply.code == NackCode.NOT_READY and rehello:
            self._handshake()
            if self._desired is not msg:
                self._reapply()
            reply = self._transact(msg)
        if isinstance(reply, codec.Nack):
            self._count("nacks")
            raise ProjectorNack(MsgType(msg.TYPE).name, reply.code, reply.code_name, reply.detail)
        return reply

    def _refresh(self) -> None:
        reply = self._request(codec.GetStatus())
        assert isinstance(reply, codec.Status)
        now = self._clock()
        self._last_poll_s = now
        if self._boot_id is not None and reply.boot_id != self._boot_id:
            self._count("reboots")
        self._boot_id = reply.boot_id
        if CUTOFF_FAULTS & set(reply.fault_names):
            self._cutoff_seen = True
        self._publish(
            output_on=reply.output_on,
            intensity_pct=reply.intensity_pct,
            effective_pct=reply.effective_pct,
            pattern_id=reply.pattern_id,
            led_temp_c=reply.led_temp_c,
            battery_v=reply.battery_v,
            current_a=reply.current_a,
            faults=reply.fault_names,
            uptime_s=reply.uptime_s,
            keepalive_s=reply.keepalive_ms / 1000,
            stamp_ns=round(now * 1e9),
        )

    def _reapply(self) -> None:
        """After a (re)connect or a reboot: send the last set_output again, unless a cut-off
        was seen since (the firmware's latch wants a deliberate new ON from the caller)."""
        want = self._desired
        if want is None or (want.on and self._cutoff_seen):
            return
        try:
            self._request(want, rehello=False)
        except ProjectorNack as exc:  # e.g. FAULT_ACTIVE: keep the link, report the refusal
            self._publish(last_error=str(exc))

    def _reassert(self) -> None:
        """The host wants the output on, the firmware has it off and no cut-off was seen
        (its watchdog fired during a long stall, it rebooted): send the wanted state again."""
        st = self._status
        want = self._desired
        if want is not None and want.on and not st.output_on and not self._cutoff_seen:
            self._count("reasserts")
            self._request(want)
            self._publish(output_on=True)

    def _next_seq(self) -> int:
        self._seq = self._seq % 0xFFFF + 1  # 1..0xFFFF; 0 is the firmware's unsolicited seq
        return self._seq

    def _transact(self, msg: codec.Message, *, retries: int | None = None) -> codec.Message:
        """Send until a reply with our seq and a fitting type arrives; return its message."""
        port = self._port
        if port is None:
            raise ProjectorLinkDown(self.url, "not connected")
        seq = self._next_seq()
        wire = codec.encode(msg, seq)
        budget = self.retries if retries is None else retries
        timeout = self.timeout_s
        t0 = self._clock()
        self._count("requests")
        for attempt in range(budget + 1):
            if attempt:
                self._count("retries")
            try:
                port.write(wire)
                self._last_tx_s = self._clock()
                got = self._await(port, msg, seq, self._last_tx_s + timeout)
            except OSError as exc:
                self._drop_port()
                self._count("link_drops")
                self._publish(connected=False, last_error=f"link down: {exc}")
                self._reconnect_at_s = self._clock()
                raise ProjectorLinkDown(self.url, str(exc)) from exc
            if isinstance(got, codec.Message):
                self._fails = 0
                self._publish(connected=True)
                return got
            if got is None:
                self._count("timeouts")
                timeout = min(self.max_timeout_s, timeout * self.backoff)
        self._count("failures")
        self._fails += 1
        if self._fails >= 2:
            self._publish(connected=False)
        raise ProjectorTimeout(MsgType(msg.TYPE).name, budget + 1, self._clock() - t0)

    def _await(
        self, port: ProjectorPort, msg: codec.Message, seq: int, deadline: float
    ) -> codec.Message | object | None:
        """The reply, ``_RESEND`` (the line ate a frame: resend now) or None (timed out)."""
        want = _EXPECT.get(msg.TYPE, codec.Ack)
        cut_short = False
        while self._clock() < deadline:
            data = port.read_some()
            before = self._decoder.stats.errors
            if data:
                frames = self._decoder.feed(data)
            elif self._decoder.pending:  # idle for a read slice mid-frame: delimiter lost?
                frames = self._decoder.flush()
            else:
                continue
            bad = self._decoder.stats.errors - before
            if bad:
                self._count("crc_errors", bad)
            resend = bool(bad)
            for frame in frames:
                m = frame.msg
                if frame.seq == seq and _answers(m, msg.TYPE, want):
                    return m
                resend = resend or isinstance(m, codec.RxError)
            if resend and not cut_short:
                # the line ate a frame (ours or the reply): resend soon, but first give a reply
                # already on its way, and the echoes of the same damage, a moment to arrive
                cut_short = True
                deadline = min(deadline, self._clock() + self.error_grace_s)
        return _RESEND if cut_short else None

    def _drop_port(self) -> None:
        port, self._port = self._port, None
        if port is not None:
            try:
                port.close()
            except OSError:
                pass  # already gone with the device
