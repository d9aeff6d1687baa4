"""Real peers for the MAVLink tests: a recorder-like backend writing "photos" into a
folder, a pymavlink ground station and a pymavlink fake autopilot, all on loopback UDP.

Imported by tests/unit/mavlink and tests/integration (which put this folder on sys.path).
"""

from __future__ import annotations

import json
import math
import os
import shutil
import socket
import threading
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil

from firmware_interface.mavlink.camera import PhotoResult
from firmware_interface.mavlink.messages import StorageInfo
from firmware_interface.mavlink.vehicle import VehicleState

MiB = 1024 * 1024


def poll(fn: Callable[[], Any], timeout_s: float, what: str) -> Any:
    """``fn()`` until it returns something truthy without raising (MAVSDK raises until the
    camera is known); fails the test after ``timeout_s`` naming ``what`` and the last error."""
    import pytest

    end = time.monotonic() + timeout_s
    last: object = None
    while time.monotonic() < end:
        try:
            v = fn()
            if v:
                return v
        except Exception as exc:
            last = exc
        time.sleep(0.1)
    pytest.fail(f"{what}: nothing after {timeout_s} s (last: {last})")


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class DirBackend:
    """A small real CameraBackend and its photo desk (``photo_desk`` is itself: the camera
    asks it directly): each photo is a JSON file in ``root`` (read back in tests), written
    when its result is polled, ``photo_delay_s`` after the request (a request the camera
    cancelled, its time up, is dropped: ``cancelled``);
    storage figures are the real ones of the folder's disk. Recording requests apply at
    once and are kept in ``set_calls`` (monotonic s, on, reason)."""

    def __init__(
        self,
        root: Path,
        *,
        stamp_ns: Callable[[], int] = time.time_ns,
        photo_delay_s: float = 0.0,
    ) -> None:
        self.root = Path(root)
        self.root.mkdir(parents=True, exist_ok=True)
        self._stamp = stamp_ns
        self._lock = threading.Lock()
        self._recording = False
        self.is_healthy = True
        self.seq = 0
        self.video_starts = 0
        self.video_stops = 0
        self.set_calls: list[tuple[float, bool, str]] = []
        self.states: list[VehicleState] = []
        self.health_values: dict[str, float] = {
            "fps": 9.5,
            "latency_ms": 120.0,
            "valid_ratio": 0.8,
            "target_range_m": 2.5,
            "cpu_temp_c": 55.0,
        }
        self.photo_delay_s = photo_delay_s
        self.fail_photos = ""  # a reason: photos fail with it
        self.pending_notices: list[tuple[int, str]] = []
        self._requests: list[tuple[int, float]] = []  # (token, due monotonic s)
        self.cancelled: list[int] = []

    def healthy(self) -> bool:
        return self.is_healthy

    def storage(self) -> StorageInfo:
        du = shutil.disk_usage(self.root)
        return StorageInfo(du.total / MiB, du.used / MiB, du.free / MiB)

    def set_recording(self, on: bool, reason: str) -> None:
        with self._lock:
            self.set_calls.append((time.monotonic(), on, reason))
            if on and not self._recording:
                self.video_starts += 1
            if not on and self._recording:
                self.video_stops += 1
            self._recording = on

    def recording(self) -> bool:
        return self._recording

    @property
    def photo_desk(self) -> DirBackend:
        return self

    def cancel_photo(self, token: int) -> None:
        with self._lock:
            self.cancelled.append(token)
            self._requests = [r for r in self._requests if r[0] != token]

    def request_photo(self, token: int) -> None:
        with self._lock:
            self._requests.append((token, time.monotonic() + self.photo_delay_s))

    def poll_photos(self) -> list[PhotoResult]:
        now = time.monotonic()
        with self._lock:
            due = [r for r in self._requests if r[1] <= now]
            self._requests = [r for r in self._requests if r[1] > now]
        out = []
        for token, _ in due:
            if self.fail_photos:
                out.append(PhotoResult(token, False, reason=self.fail_photos))
                continue
            self.seq += 1
            stamp = self._stamp()
            path = self.root / f"photo_{self.seq:06d}.json"
            path.write_text(json.dumps({"seq": self.seq, "stamp_ns": stamp, "token": token}))
            url = f"file://{self.root}/rec.mcap#seq={self.seq}"
            out.append(PhotoResult(token, True, file_url=url, stamp_ns=stamp))
        return out

    def notices(self) -> list[tuple[int, str]]:
        out, self.pending_notices = self.pending_notices, []
        return out

    def photos(self) -> list[dict[str, Any]]:
        return [json.loads(p.read_text()) for p in sorted(self.root.glob("photo_*.json"))]

    def health(self) -> Mapping[str, float]:
        h = dict(self.health_values)
        h.setdefault("disk_free_mb", self.storage().available_mib)
        return h

    def on_vehicle_state(self, state: VehicleState) -> None:
        self.states.append(state)
        del self.states[:-100]


def connect(url: str, sysid: int, compid: int, **kw: Any) -> Any:
    conn = mavutil.mavlink_connection(
        url, source_system=sysid, source_component=compid, dialect="ardupilotmega", **kw
    )
    conn.mav.robust_parsing = True
    return conn


def wait_for(conn: Any, pred: Callable[[Any], bool], timeout_s: float = 5.0) -> Any | None:
    """The first message for which ``pred`` is true, or None after ``timeout_s``."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        m = conn.recv_match(blocking=True, timeout=0.05)
        if m is not None and m.get_type() != "BAD_DATA" and pred(m):
            return m
    return None


def command_long(conn: Any, command: int, *params: float, target=(1, 100), confirmation=0) -> None:
    p = list(params) + [0.0] * (7 - len(params))
    conn.mav.command_long_send(target[0], target[1], command, confirmation, *p)


class LoopThread:
    """Runs a VehicleLinkLoop in a thread; ``stop()`` joins it (with a timeout)."""

    def __init__(self, loop: Any, *, open_first: bool = True) -> None:
        self.loop = loop
        self.open_first = open_first
        self.event = threading.Event()
        self.thread = threading.Thread(target=loop.run, args=(self.event,), daemon=True)

    def __enter__(self) -> LoopThread:
        if self.open_first:
            self.loop.open()  # bound before any peer sends
        self.thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def stop(self) -> None:
        self.event.set()
        self.thread.join(timeout=10)
        assert not self.thread.is_alive(), "vehicle link loop did not stop"


class FakeAutopilot:
    """An ArduSub-like peer: HEARTBEAT 1 Hz (armed or not), ATTITUDE, GLOBAL_POSITION_INT
    and SCALED_PRESSURE2 at ``rate_hz``, from system 1 component 1. Its boot clock is
    ``time.monotonic() - boot_s`` (``time_boot_ms``); it answers TIMESYNC requests as
    ArduPilot does (tc1 = that clock in ns, ts1 echoed)."""

    def __init__(
        self, url: str, *, armed: bool = True, depth_m: float = 5.0, rate_hz: float = 20.0
    ) -> None:
        self.conn = connect(url, 1, 1)
        self.armed = armed
        self.depth_m = depth_m
        self.rate_hz = rate_hz
        self.heartbeats = True
        # when the last HEARTBEAT went out: (time.monotonic_ns(), time.time_ns()), or None
        self.last_heartbeat_ns: tuple[int, int] | None = None
        self.lat_deg = 47.3977419
        self.lon_deg = 8.5455938
        self.yaw_rad = 0.5
        self._stop = threading.Event()
        self.boot_s = time.monotonic()
        self.thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self) -> FakeAutopilot:
        self.thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self.thread.join(timeout=5)
        self.conn.close()

    def _run(self) -> None:
        next_hb = 0.0
        mav = self.conn.mav
        while not self._stop.is_set():
            now = time.monotonic()
            boot_ms = int((now - self.boot_s) * 1000)
            if now >= next_hb and self.heartbeats:
                next_hb = now + 1.0
                base = 128 if self.armed else 0
                self.last_heartbeat_ns = (time.monotonic_ns(), time.time_ns())
                mav.heartbeat_send(12, 3, base | 1, 19, 4)  # MAV_TYPE_SUBMARINE, ARDUPILOTMEGA
            mav.attitude_send(boot_ms, 0.01, -0.02, self.yaw_rad, 0, 0, 0)
            mav.global_position_int_send(
                boot_ms,
                int(self.lat_deg * 1e7),
                int(self.lon_deg * 1e7),
                int(-self.depth_m * 1000),
                int(-self.depth_m * 1000),
                0,
                0,
                0,
                9000,
            )
            press = 1013.25 + self.depth_m * 1025 * 9.80665 / 100.0
            mav.scaled_pressure2_send(boot_ms, press, 0.0, 1500)
            try:  # drain what the camera sends us, answering its TIMESYNC requests
                while (m := self.conn.recv_msg()) is not None:
                    if m.get_type() == "TIMESYNC" and m.tc1 == 0:
                        mav.timesync_send(time.monotonic_ns() - int(self.boot_s * 1e9), m.ts1)
            except OSError:
                pass
            self._stop.wait(1.0 / self.rate_hz)


def nan_or(v: float, d: float) -> float:
    return d if math.isnan(v) else v


def autopilot_main(url: str, hb_log: str, depth_m: float = 5.0) -> None:
    """An armed ArduSub-like autopilot for a child process (killed or stopped by tests):
    HEARTBEAT 1 Hz, GLOBAL_POSITION_INT 10 Hz; the monotonic time of each heartbeat sent is
    appended to ``hb_log`` (CLOCK_MONOTONIC is one clock for every process)."""
    conn = connect(url, 1, 1)
    next_hb = 0.0
    with open(hb_log, "a") as log:
        while True:
            now = time.monotonic()
            if now >= next_hb:
                next_hb = now + 1.0
                conn.mav.heartbeat_send(12, 3, 128 | 1, 19, 4)
                log.write(f"{time.monotonic()}\n")
                log.flush()
            boot_ms = int(now * 1000) & 0xFFFFFFFF
            mm = int(-depth_m * 1000)
            conn.mav.global_position_int_send(boot_ms, 0, 0, mm, mm, 0, 0, 0, 0)
            try:
                while conn.recv_msg() is not None:
                    pass
            except OSError:
                pass
            time.sleep(0.1)


class RoutingAutopilot:
    """An ArduSub-like autopilot (system 1, component 1) with ``channels`` links, each a UDP
    port it listens on and answers the last address it heard there (as an autopilot's UDP
    server endpoint or a router's does), routing as ArduPilot's
    GCS_MAVLink/MAVLink_routing.cpp:

    - every message teaches a route (sysid, compid) -> channel (never for system 0 or for
      the autopilot's own id); routes are kept until the autopilot reboots;
    - a HEARTBEAT goes to every channel but the one it came in on and those on which its
      (sysid, compid) is a known source;
    - a message without a target, or for target system 0, goes to every other channel; one
      for a known target goes only to the channels where that target was learned (component
      0: any component of that system); one for the autopilot itself goes nowhere.

    It sends its own HEARTBEAT (SUBMARINE, ARDUPILOTMEGA) and SYSTEM_TIME at 1 Hz, and
    ATTITUDE at ``rate_hz`` (a stream, as ArduSub's), on every channel that has a peer.
    ``heartbeats_from[chan]`` counts the forwarded heartbeats per (sysid, compid) on each
    channel; ``routes`` is the routing table.
    """

    def __init__(self, channels: int = 3, *, rate_hz: float = 10.0) -> None:
        self._mav_mod = mavutil.mavlink
        self.rate_hz = rate_hz
        self.socks: list[socket.socket] = []
        for _ in range(channels):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind(("127.0.0.1", 0))
            s.setblocking(False)
            self.socks.append(s)
        self.ports = [int(s.getsockname()[1]) for s in self.socks]
        self.peers: list[tuple[str, int] | None] = [None] * channels
        self._parsers = []
        for _ in range(channels):
            p = self._mav_mod.MAVLink(None)
            p.robust_parsing = True
            self._parsers.append(p)
        self._own = self._mav_mod.MAVLink(None, srcSystem=1, srcComponent=1)
        self.routes: list[tuple[int, int, int]] = []  # (sysid, compid, channel)
        self.heartbeats_from: list[dict[tuple[int, int], int]] = [{} for _ in range(channels)]
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._t0 = time.monotonic()
        self.thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self) -> RoutingAutopilot:
        self.thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self.thread.join(timeout=5)
        for s in self.socks:
            s.close()

    def url(self, chan: int) -> str:
        """Where a peer connects to channel ``chan`` (it speaks first: ``udpout``)."""
        return f"udpout:127.0.0.1:{self.ports[chan]}"

    def _send(self, chan: int, buf: bytes) -> None:
        peer = self.peers[chan]
        if peer is None:
            return
        try:
            self.socks[chan].sendto(buf, peer)
        except OSError:
            pass

    def _route(self, chan: int, msg: Any) -> None:
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if src == (1, 1):
            return  # our own, looped back
        with self._lock:
            if src[0] != 0 and (*src, chan) not in self.routes:
                self.routes.append((*src, chan))
            routes = list(self.routes)
        buf = bytes(msg.get_msgbuf())
        n = len(self.socks)
        if msg.get_msgId() == self._mav_mod.MAVLINK_MSG_ID_HEARTBEAT:
            known = {c for s, k, c in routes if (s, k) == src}
            for out in range(n):
                if out != chan and out not in known:
                    if self.peers[out] is not None:
                        hb = self.heartbeats_from[out]
                        hb[src] = hb.get(src, 0) + 1
                    self._send(out, buf)
            return
        names = msg.get_fieldnames()
        ts = int(msg.target_system) if "target_system" in names else -1
        tc = int(msg.target_component) if "target_component" in names else -1
        bsys, bcomp = ts in (0, -1), tc in (0, -1)
        match_sys = bsys or ts == 1
        if match_sys and (bcomp or tc == 1) and not bsys and not bcomp:
            return  # for the autopilot itself
        sent: set[int] = set()
        for s, k, c in routes:
            if bsys or (ts == s and (bcomp or tc == k or not match_sys)):
                if c != chan and c not in sent:
                    sent.add(c)
                    self._send(c, buf)

    def _run(self) -> None:
        next_beat = next_stream = 0.0
        while not self._stop.is_set():
            now = time.monotonic()
            boot_ms = int((now - self._t0) * 1000)
            own = []
            if now >= next_beat:
                next_beat = now + 1.0
                own.append(self._own.heartbeat_encode(12, 3, 128 | 1, 19, 4))
                own.append(self._own.system_time_encode(time.time_ns() // 1000, boot_ms))
            if now >= next_stream:
                next_stream = now + 1.0 / self.rate_hz
                own.append(self._own.attitude_encode(boot_ms, 0.01, -0.02, 0.5, 0, 0, 0))
            for m in own:
                buf = bytes(m.pack(self._own))
                for chan in range(len(self.socks)):
                    self._send(chan, buf)
            for chan, sock in enumerate(self.socks):
                while True:
                    try:
                        data, addr = sock.recvfrom(65535)
                    except (BlockingIOError, InterruptedError):
                        break
                    except OSError:  # ICMP "port unreachable" from a peer gone
                        break
                    self.peers[chan] = addr
                    for msg in self._parsers[chan].parse_buffer(data) or []:
                        if msg.get_type() != "BAD_DATA":
                            self._route(chan, msg)
            self._stop.wait(0.005)

    def heard_on(self, chan: int, src: tuple[int, int]) -> int:
        """Heartbeats of ``src`` forwarded to channel ``chan`` so far."""
        return self.heartbeats_from[chan].get(src, 0)
