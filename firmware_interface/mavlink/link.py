"""The pymavlink adapter: a URL becomes a MAVLink 2 connection (ardupilotmega dialect).

URLs: ``udpin:HOST:PORT`` (listen; replies go to every peer heard), ``udpout:HOST:PORT``,
``tcp:HOST:PORT``, ``tcpin:HOST:PORT``, ``serial:/dev/ttyUSB0?baud=115200`` (or
``serial:///dev/...``). Receiving never blocks and never raises on bad bytes: the
``Framer`` skips garbage and foreign traffic, pymavlink checks CRC and signature, and every
drop is counted in ``LinkCounters``. I/O failures raise ``MavlinkIOError`` (the caller's
loop reconnects).

TCP is reconnected by the caller, not by pymavlink: pymavlink's own reconnect sleeps a
second per attempt inside ``recv`` (blocking the loop for seconds) and print()s
"EOF on TCP socket" / "Connection refused sleeping" onto stdout, where only a command's
summary belongs. ``_quiet_tcp`` makes one connect attempt (``CONNECT_TIMEOUT_S`` at most)
and turns EOF and resets into ``OSError``; an outage is logged once, at warning level, and
its end at info (``logging`` logger ``firmware_interface.mavlink``).

This is the only module that imports pymavlink (lazily, at ``open``), so the pure parts of
the package work without it.
"""

from __future__ import annotations

import logging
import os
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any
from urllib.parse import parse_qs, urlsplit

from firmware_interface.mavlink.codec import decode, encode
from firmware_interface.mavlink.errors import (
    MavlinkIOError,
    MavlinkUnavailableError,
    MavlinkUrlError,
)
from firmware_interface.mavlink.framing import Framer
from firmware_interface.mavlink.messages import COMMAND_MESSAGE_IDS, Inbound, Outbound
from firmware_interface.mavlink.signing import SigningSetup, wall_timestamp

DIALECT = "ardupilotmega"  # ArduSub sends ArduPilot-only messages
NET_SCHEMES = ("udpin", "udpout", "tcp", "tcpin")
CONNECT_TIMEOUT_S = 0.5  # a loopback or LAN peer answers in ms; a dead host must not stall us

log = logging.getLogger("firmware_interface.mavlink")


@dataclass(frozen=True, slots=True)
class LinkUrl:
    """A parsed link URL: what pymavlink is given, and whether reads are datagrams."""

    url: str
    device: str
    baud: int = 115200
    datagram: bool = False


def parse_url(url: str) -> LinkUrl:
    """Validate ``url``; MavlinkUrlError with the reason when it is not usable."""
    if not isinstance(url, str) or not url:
        raise MavlinkUrlError(str(url), "empty")
    scheme, sep, rest = url.partition(":")
    if not sep:
        raise MavlinkUrlError(url, "expected SCHEME:..., e.g. udpin:0.0.0.0:14550")
    if scheme in NET_SCHEMES:
        host, sep2, port_s = rest.rpartition(":")
        if not sep2 or not host:
            raise MavlinkUrlError(url, "expected HOST:PORT after the scheme")
        try:
            port = int(port_s)
        except ValueError:
            raise MavlinkUrlError(url, f"port {port_s!r} is not a number") from None
        if not 1 <= port <= 65535:
            raise MavlinkUrlError(url, f"port {port} is out of 1..65535")
        return LinkUrl(url, f"{scheme}:{host}:{port}", datagram=scheme.startswith("udp"))
    if scheme == "serial":
        parts = urlsplit(url)
        path = parts.path or parts.netloc
        if not path:
            raise MavlinkUrlError(url, "expected serial:/dev/NAME[?baud=N]")
        query = parse_qs(parts.query)
        try:
            baud = int(query.get("baud", ["115200"])[0])
        except ValueError:
            raise MavlinkUrlError(url, "baud is not a number") from None
        if baud <= 0:
            raise MavlinkUrlError(url, f"baud must be > 0, got {baud}")
        return LinkUrl(url, path, baud=baud)
    raise MavlinkUrlError(url, f"unknown scheme {scheme!r} (udpin, udpout, tcp, tcpin, serial)")


def _import_mavutil() -> Any:
    os.environ["MAVLINK20"] = "1"  # MAVLink 2 only; read by pymavlink at dialect load
    try:
        from pymavlink import mavutil
    except ImportError as exc:
        raise MavlinkUnavailableError("pymavlink", exc) from exc
    return mavutil


def _close_half_made(exc: BaseException) -> None:
    """Close the socket of a pymavlink connection whose ``__init__`` failed after making it.

    The half-made object sits in a reference cycle (it and its MAVLink encoder point at each
    other), so only the cyclic collector would free it, with an "unclosed socket" warning.
    A full ``gc.collect()`` here took 0.7 s on a large heap, in the thread that answers the
    ground station; closing the socket found in the failing frames takes microseconds.
    """
    tb = exc.__traceback__
    while tb is not None:
        port = getattr(tb.tb_frame.f_locals.get("self"), "port", None)
        if isinstance(port, socket.socket):
            port.close()
        tb = tb.tb_next


def _quiet_tcp(mavutil: Any, device: str, **kw: Any) -> Any:
    """pymavlink's TCP client without its own reconnect: see the module docstring."""

    class QuietTcp(mavutil.mavtcp):
        def do_connect(self) -> None:
            self.port = None
            # create_connection closes its socket when it fails: nothing left to leak
            sock = socket.create_connection(self.destination_addr, timeout=CONNECT_TIMEOUT_S)
            sock.setblocking(False)
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self.port = sock

        def handle_disconnect(self) -> None:
            raise ConnectionResetError("connection reset by the peer")

        def handle_eof(self) -> None:
            raise ConnectionResetError("the peer closed the connection")

        def reconnect(self) -> None:
            raise ConnectionResetError("not connected")

    mavutil.set_dialect(kw.pop("dialect"))
    return QuietTcp(device, autoreconnect=False, retries=0, **kw)


@dataclass(slots=True)
class LinkCounters:
    """What came in and what was dropped (and why); totals since ``open``."""

    bytes_in: int = 0
    packets: int = 0  # complete MAVLink 2 packets framed
    decoded: int = 0  # CRC and signature good, and a type we use
    filtered: int = 0  # foreign traffic dropped by header
    garbage_bytes: int = 0  # bytes that were no MAVLink 2 packet
    bad_packets: int = 0  # framed but bad CRC / undecodable
    unknown: int = 0  # valid but of a type this package does not use
    signing_refused: int = 0  # unsigned or wrongly signed commands refused
    bad_signature: int = 0  # packets with a signature that did not verify
    backlog: int = 0  # recv() calls that stopped at the budget with data left
    send_errors: int = 0
    reconnects: int = 0

    def dropped(self) -> int:
        return self.filtered + self.bad_packets + self.signing_refused + self.garbage_bytes


class MavlinkLink:
    """One MAVLink 2 connection. ``recv`` and ``send`` never block.

    ``keep(sysid, compid, msgid) -> bool`` is the header filter (default: keep all).
    ``source_system`` may change later (``system_id``), when the autopilot is heard.
    """

    def __init__(
        self,
        url: str,
        *,
        source_system: int,
        source_component: int,
        signing: SigningSetup | None = None,
        keep: Callable[[int, int, int], bool] | None = None,
        keep_command: Callable[[int, int], bool] | None = None,
        wall_clock: Callable[[], float] = time.time,
    ) -> None:
        self.url = parse_url(url)
        if not 1 <= source_system <= 255 or not 1 <= source_component <= 255:
            raise MavlinkUrlError(url, "source system and component must be 1..255")
        self._sysid = source_system
        self._compid = source_component
        self.signing = signing
        self._wall = wall_clock
        self.framer = Framer(keep or (lambda s, c, m: True), keep_command)
        self.counters = LinkCounters()
        self._conn: Any = None
        self._next_ts_save = 0.0
        self._down = False  # an outage was logged and has not ended yet

    # --- lifecycle -------------------------------------------------------------------------
    @property
    def is_open(self) -> bool:
        return self._conn is not None

    @property
    def has_peer(self) -> bool:
        """Open, and a send reaches someone: a listening socket (``udpin``, ``tcpin``)
        opened afresh has no peer to send to until one speaks or connects (pymavlink's
        ``udpin`` writes to every address heard, ``tcpin`` to the accepted client)."""
        conn = self._conn
        if conn is None:
            return False
        if self.url.device.startswith("udpin:"):
            return bool(conn.clients)
        if self.url.device.startswith("tcpin:"):
            return conn.port is not None
        return True

    def open(self, *, log_failure: bool = True) -> None:
        """Open the connection (MavlinkIOError when the OS refuses it). ``log_failure`` False:
        the caller reports a failure itself (a start that fails says so once, not twice)."""
        if self._conn is not None:
            return
        mavutil = _import_mavutil()
        u = self.url
        kw: dict[str, Any] = dict(
            source_system=self._sysid, source_component=self._compid, dialect=DIALECT
        )
        if u.url.startswith("serial:"):
            try:
                import serial  # noqa: F401  (pymavlink imports it lazily too)
            except ImportError as exc:
                raise MavlinkUnavailableError("pyserial", exc) from exc
            kw["baud"] = u.baud
        failure: str | None = None
        try:
            if u.device.startswith("tcp:"):
                conn = _quiet_tcp(mavutil, u.device[4:], **kw)
            else:
                conn = mavutil.mavlink_connection(u.device, **kw)
        except Exception as exc:  # pymavlink raises OSError, socket.error, serial errors
            failure = f"cannot open ({exc})"
            _close_half_made(exc)
        if failure is not None:
            if log_failure:
                self._outage(failure)
            raise MavlinkIOError(u.url, failure)
        conn.mav.robust_parsing = True
        self._conn = conn
        if self.signing is not None:
            self._setup_signing()

    def _outage(self, reason: str) -> None:
        """Log the start of an outage once (retries go to debug)."""
        if self._down:
            log.debug("MAVLink %s: %s", self.url.url, reason)
            return
        self._down = True
        log.warning("MAVLink %s: %s; reconnecting (logged once per outage)", self.url.url, reason)

    def _setup_signing(self) -> None:
        s = self.signing
        assert s is not None and self._conn is not None
        allow_telemetry = s.allow_unsigned_telemetry

        def allow_unsigned(_mav: Any, msg_id: int) -> bool:
            return allow_telemetry and msg_id not in COMMAND_MESSAGE_IDS

        self._conn.setup_signing(
            s.key,
            sign_outgoing=True,
            allow_unsigned_callback=allow_unsigned,
            initial_timestamp=s.timestamp_store.initial(self._wall),
            link_id=s.link_id,
        )
        self._save_timestamp(force=True)

    def _save_timestamp(self, force: bool = False) -> None:
        s = self.signing
        if s is None or self._conn is None:
            return
        now = self._wall()
        if not force and now < self._next_ts_save:
            return
        self._next_ts_save = now + s.save_period_s
        sig = self._conn.mav.signing
        sig.timestamp = max(sig.timestamp, wall_timestamp(now))  # keep pace with the clock
        try:
            s.timestamp_store.save(sig.timestamp)
        except OSError:
            self.counters.send_errors += 1  # next save retries; the margin covers the gap

    def close(self) -> None:
        if self._conn is None:
            return
        self._save_timestamp(force=True)
        try:
            self._conn.close()
        except Exception:  # closing a dead port must not mask the reason it died
            pass
        self._conn = None
        self.framer.reset()

    def reopen(self) -> None:
        self.close()
        self.counters.reconnects += 1
        self.open()

    # --- identity --------------------------------------------------------------------------
    @property
    def system_id(self) -> int:
        return self._sysid

    @system_id.setter
    def system_id(self, sysid: int) -> None:
        if not 1 <= sysid <= 255:
            raise ValueError(f"system id must be 1..255, got {sysid}")
        self._sysid = sysid
        if self._conn is not None:
            self._conn.mav.srcSystem = sysid

    @property
    def component_id(self) -> int:
        return self._compid

    # --- I/O -------------------------------------------------------------------------------
    def recv(self, max_reads: int = 64) -> list[Inbound]:
        """Everything that arrived, up to ``max_reads`` reads (datagrams or chunks)."""
        conn = self._require()
        out: list[Inbound] = []
        mav = conn.mav
        fc = self.framer.counters
        sig = mav.signing
        c = self.counters
        for _ in range(max_reads):
            try:
                data = conn.recv(4096)
            except OSError as exc:
                self._outage(f"receive failed ({exc})")
                raise MavlinkIOError(self.url.url, f"receive failed ({exc})") from exc
            if not data:
                break
            if self._down:
                self._down = False
                log.info("MAVLink %s: receiving again", self.url.url)
            if isinstance(data, str):  # pymavlink returns "" (str) for "nothing"
                data = data.encode("latin-1")
            c.bytes_in += len(data)
            packets = self.framer.feed(data)
            if self.url.datagram:
                self.framer.reset()
            for pkt in packets:
                refused, badsig = sig.reject_count, sig.badsig_count
                m = mav.parse_char(pkt)
                c.signing_refused += sig.reject_count - refused
                c.bad_signature += sig.badsig_count - badsig
                if m is None:
                    c.bad_packets += 1
                    continue
                t = m.get_type()
                if t == "BAD_DATA":
                    if sig.reject_count == refused:
                        c.bad_packets += 1
                    continue
                rec = decode(m)
                if rec is None:
                    c.unknown += 1
                    continue
                c.decoded += 1
                out.append(rec)
        else:
            c.backlog += 1
        c.packets, c.filtered, c.garbage_bytes = fc.packets, fc.filtered, fc.garbage_bytes
        if self.signing is not None:
            self._save_timestamp()
        return out

    def send(self, msg: Outbound) -> bool:
        """Queue one message to the peer(s); False (and counted) if the OS refused it."""
        conn = self._require()
        try:
            conn.mav.send(encode(msg, conn.mav))
        except OSError:
            self.counters.send_errors += 1
            return False
        return True

    def _require(self) -> Any:
        if self._conn is None:
            raise MavlinkIOError(self.url.url, "not open")
        return self._conn
