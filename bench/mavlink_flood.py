"""MAVLink flood: N valid messages a second from a foreign system plus random garbage bytes.

Against a running ``auv-edge run --mavlink udpin:0.0.0.0:14550`` (the lead's check: the frame
rate must stay within 10 % of a quiet run):

    .venv/bin/python -m bench.mavlink_flood --port 14550 --rate 5000 --seconds 30

Alone, against a VehicleLinkLoop in this process with a test backend (``--self-test``): it
prints how much of the flood the loop framed, filtered by header, rejected as garbage, and
whether a ground station's command sent in the middle of the flood was still answered:

    .venv/bin/python -m bench.mavlink_flood --self-test --rate 5000 --seconds 3

The flood: ATTITUDE, GLOBAL_POSITION_INT, SYS_STATUS, NAMED_VALUE_FLOAT, HEARTBEAT and
COMMAND_LONG (for other components) from system 77, in UDP datagrams of 1-4 packets, and
every ``--garbage-every`` datagrams one of random bytes. Traffic goes to 127.0.0.1 only;
the loop is bounded by ``--seconds``.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import socket
import sys
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
os.environ["MAVLINK20"] = "1"


class _Sink:
    def __init__(self) -> None:
        self.data = b""

    def write(self, b: bytes) -> None:
        self.data += b


def make_packets(n: int, sysid: int = 77, seed: int = 1) -> list[bytes]:
    """``n`` assorted valid MAVLink 2 packets from ``sysid`` (pre-built, sent in a cycle)."""
    from pymavlink.dialects.v20 import ardupilotmega as apm

    rng = random.Random(seed)
    mav = apm.MAVLink(_Sink(), sysid, 1)
    out = []
    for k in range(n):
        mav.file.data = b""
        kind = k % 6
        if kind == 0:
            mav.attitude_send(k, rng.random(), rng.random(), rng.random(), 0, 0, 0)
        elif kind == 1:
            mav.global_position_int_send(k, 1, 2, 3, 4, 5, 6, 7, 8)
        elif kind == 2:
            mav.sys_status_send(0, 0, 0, 500, 12000, 100, 50, 0, 0, 0, 0, 0, 0)
        elif kind == 3:
            mav.named_value_float_send(k, b"flood", rng.random())
        elif kind == 4:
            mav.heartbeat_send(12, 3, 0, 0, 4)
        else:
            mav.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)  # for the autopilot
        out.append(mav.file.data)
    return out


def flood(
    port: int, rate: float, seconds: float, garbage_every: int = 10, host: str = "127.0.0.1"
) -> dict[str, Any]:
    """Send ``rate`` messages/s for ``seconds`` to ``host:port``; returns what was sent."""
    if host not in ("127.0.0.1", "localhost", "::1"):
        raise SystemExit("the flood only targets this machine (127.0.0.1)")
    rng = random.Random(2)
    pkts = make_packets(600)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sent = garbage = datagrams = 0
    t0 = time.monotonic()
    end = t0 + seconds
    i = 0
    try:
        while True:
            now = time.monotonic()
            if now >= end:
                break
            due = int((now - t0) * rate)
            while sent < due:
                k = min(rng.randint(1, 4), due - sent)
                buf = b"".join(pkts[(i + j) % len(pkts)] for j in range(k))
                i += k
                try:
                    sock.sendto(buf, (host, port))
                except OSError:
                    pass
                sent += k
                datagrams += 1
                if garbage_every and datagrams % garbage_every == 0:
                    junk = bytes(rng.getrandbits(8) for _ in range(rng.randint(1, 200)))
                    try:
                        sock.sendto(junk, (host, port))
                    except OSError:
                        pass
                    garbage += len(junk)
            time.sleep(0.001)
    finally:
        sock.close()
    dt = time.monotonic() - t0
    return {
        "messages": sent,
        "datagrams": datagrams,
        "garbage_bytes": garbage,
        "seconds": dt,
        "rate_per_s": sent / dt,
    }


def self_test(rate: float, seconds: float, tmp: Path) -> dict[str, Any]:
    """Flood a VehicleLinkLoop (in a thread, test backend) and ask it for a photo mid-flood."""
    import threading

    from edge.control.vehicle_link import VehicleLinkLoop
    from edge.core.config import MavlinkConfig
    from tests.unit.mavlink.mavlink_kit import (
        DirBackend,
        command_long,
        connect,
        free_udp_port,
        wait_for,
    )

    port = free_udp_port()
    be = DirBackend(tmp)
    loop = VehicleLinkLoop(
        MavlinkConfig(url=f"udpin:127.0.0.1:{port}", system_id=1, index_file=""), be
    )
    stop = threading.Event()
    cpu = [0.0]
    step = loop.step

    def timed_step() -> None:  # CPU the loop thread spends in step()
        t = time.thread_time()
        step()
        cpu[0] += time.thread_time() - t

    loop.step = timed_step  # type: ignore[method-assign]
    th = threading.Thread(target=loop.run, args=(stop,), daemon=True)
    th.start()
    sent: dict[str, Any] = {}
    ft = threading.Thread(target=lambda: sent.update(flood(port, rate, seconds)), daemon=True)
    gcs = connect(f"udpout:127.0.0.1:{port}", 255, 190)
    t_wall = time.monotonic()
    try:
        ft.start()
        time.sleep(seconds / 2)
        command_long(gcs, 2000, 0, 0, 1, 1)
        ack = wait_for(
            gcs, lambda m: m.get_type() == "COMMAND_ACK" and m.command == 2000, seconds + 5
        )
        ft.join(seconds + 10)
        time.sleep(0.3)  # let the loop drain the socket
    finally:
        stop.set()
        th.join(10)
        gcs.close()
    c = loop.link.counters
    return {
        "sent": sent,
        "loop_steps": loop.counters.steps,
        "loop_errors": loop.counters.errors,
        "framed_packets": c.packets,
        "decoded": c.decoded,
        "dropped": loop.dropped(),
        "photo_command_acked": ack is not None and ack.result == 0,
        "photos": len(be.photos()),
        "loop_cpu_s": round(cpu[0], 3),
        "loop_cpu_share_of_one_core": round(cpu[0] / (time.monotonic() - t_wall), 3),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--port", type=int, default=14550)
    ap.add_argument("--rate", type=float, default=5000.0, help="valid messages per second")
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--garbage-every", type=int, default=10, help="garbage datagram every N")
    ap.add_argument("--self-test", action="store_true", help="flood an in-process loop")
    args = ap.parse_args(argv)
    if args.self_test:
        import tempfile

        with tempfile.TemporaryDirectory() as d:
            print(json.dumps(self_test(args.rate, args.seconds, Path(d)), indent=1))
    else:
        print(json.dumps(flood(args.port, args.rate, args.seconds, args.garbage_every), indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
