"""Live view (issue 19): throughput against ``[live] max_kbps`` and the runtime's frame rate
with one client vs none, in one run.

    .venv/bin/python -m bench.live [--kbps 2000] [--seconds 60] [--windows 6] [--window-s 10]

Starts ``auv-edge run`` (sim pulled as fast as the pipeline takes frames, census, 320x240,
recording on) with the live view asking for more than the budget (image 10 Hz at full size,
JPEG 90, points 5 Hz). Phase 1: one client reads everything for ``--seconds``; the message
bytes it receives over that span, per second, against the budget. Phase 2: ``--windows``
pairs of ``--window-s`` without a client then with one; health's frame counter (in the
recording, by wall time) gives the frame rate in each window, interleaved so the machine's
other load falls on both alike.
"""

from __future__ import annotations

import argparse
import base64
import json
import os
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from bench._common import load_average
from edge.log import schemas
from edge.log.reader import open_recording

REPO = Path(__file__).resolve().parents[1]

TOPICS = (schemas.LEFT_IMAGE, schemas.DISPARITY, schemas.POINTS, schemas.HEALTH)


class Reader(threading.Thread):
    """A Foxglove-protocol client on a raw socket that subscribes and reads everything,
    counting Message Data payload bytes with their arrival times."""

    def __init__(self, port: int) -> None:
        super().__init__(daemon=True)
        self.sock = socket.create_connection(("127.0.0.1", port), timeout=30)
        key = base64.b64encode(os.urandom(16)).decode()
        self.sock.sendall(
            (f"GET / HTTP/1.1\r\nHost: x\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
             f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n"
             "Sec-WebSocket-Protocol: foxglove.sdk.v1\r\n\r\n").encode()
        )  # fmt: skip
        self.buf = b""
        while b"\r\n\r\n" not in self.buf:
            self.buf += self.sock.recv(4096)
        self.buf = self.buf.partition(b"\r\n\r\n")[2]
        self.stop = threading.Event()
        self.log: list[tuple[float, int]] = []

    def _recv(self, n: int) -> bytes:
        while len(self.buf) < n:
            chunk = self.sock.recv(1 << 16)
            if not chunk:
                raise ConnectionError
            self.buf += chunk
        out, self.buf = self.buf[:n], self.buf[n:]
        return out

    def _frame(self) -> tuple[int, bytes]:
        b0, b1 = self._recv(2)
        n = b1 & 0x7F
        if n >= 126:
            n = int.from_bytes(self._recv(2 if n == 126 else 8), "big")
        return b0 & 0x0F, self._recv(n)

    def _send(self, obj: dict) -> None:
        p = json.dumps(obj).encode()
        mask = os.urandom(4)
        head = bytes([0x81, 0x80 | 126]) + len(p).to_bytes(2, "big")
        self.sock.sendall(head + mask + bytes(c ^ mask[i % 4] for i, c in enumerate(p)))

    def run(self) -> None:
        try:
            while not self.stop.is_set():
                op, data = self._frame()
                if op == 1:
                    msg = json.loads(data)
                    if msg.get("op") == "advertise":
                        chans = [c for c in msg["channels"] if c["topic"] in TOPICS]
                        subs = [{"id": i, "channelId": c["id"]} for i, c in enumerate(chans)]
                        self._send({"op": "subscribe", "subscriptions": subs})
                elif op == 2 and data[:1] == b"\x01":
                    self.log.append((time.monotonic(), len(data) - 13))  # op, sub id, time
        except (OSError, ConnectionError):
            pass

    def close(self) -> None:
        self.stop.set()
        self.sock.close()
        self.join(timeout=5)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--kbps", type=float, default=2000.0)
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--windows", type=int, default=6)
    ap.add_argument("--window-s", type=float, default=10.0)
    ap.add_argument("--warmup-s", type=float, default=30.0, help="before measuring (JIT cache)")
    args = ap.parse_args()
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    tmp = Path(tempfile.mkdtemp(prefix="bench-live-"))
    rec = tmp / "run.mcap"
    sets = {"camera.width": 320, "camera.height": 240, "stereo.max_disp": 64,
            "stereo.cost": "census", "stereo.segment": "false", "camera.sim.realtime": "false",
            "projector.port": '""', "recorder.fsync": "off", "live.enabled": "true",
            "live.port": port, "live.max_kbps": args.kbps, "live.image_hz": 10,
            "live.image_scale": 1.0, "live.jpeg_quality": 95, "live.points_hz": 5,
            "live.max_points": 200000, "points.stride": 1}  # fmt: skip
    cmd = [sys.executable, "-m", "edge.cli", "run", "--quiet", "-o", str(rec)]
    cmd += [x for k, v in sets.items() for x in ("--set", f"{k}={v}")]
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.Popen(cmd, cwd=REPO, env=env, stdout=subprocess.DEVNULL)
    load0 = load_average()
    try:
        while True:
            try:
                socket.create_connection(("127.0.0.1", port), timeout=1).close()
                break
            except OSError:
                time.sleep(0.5)
        time.sleep(args.warmup_s)  # Numba's cache, the first frames
        r = Reader(port)
        r.start()
        time.sleep(args.seconds)
        r.close()
        t_end = time.monotonic()
        t_start = t_end - args.seconds
        got = sum(n for t, n in r.log if t >= t_start + 2.0)  # after subscribing
        kbps = 8 * got / 1000 / (args.seconds - 2.0)
        walls: list[tuple[str, float, float]] = []  # (with|without, start, end) wall clock
        for _ in range(args.windows):
            for mode in ("without", "with"):
                r2 = Reader(port) if mode == "with" else None
                if r2 is not None:
                    r2.start()
                time.sleep(1.0)
                a = time.time_ns()
                time.sleep(args.window_s)
                walls.append((mode, a, time.time_ns()))
                if r2 is not None:
                    r2.close()
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=120)
    load1 = load_average()
    # frames processed by wall time, from health's counter (the sim's stamps are its own)
    health = list(open_recording(rec).json(schemas.HEALTH))
    fps: dict[str, list[float]] = {"with": [], "without": []}
    for mode, a, b in walls:
        inside = [(t, h["frames"]) for t, h in health if a <= t <= b]
        (t0, n0), (t1, n1) = inside[0], inside[-1]
        fps[mode].append((n1 - n0) / ((t1 - t0) / 1e9))
    live = health[-1][1]["live"]
    w, wo = statistics.mean(fps["with"]), statistics.mean(fps["without"])
    out = {
        "budget_kbps": args.kbps, "received_kbps": round(kbps, 1),
        "ratio": round(kbps / args.kbps, 3),
        "fps_without": [round(x, 2) for x in fps["without"]],
        "fps_with": [round(x, 2) for x in fps["with"]],
        "fps_change_pct": round(100 * (w / wo - 1), 2),
        "dropped_budget": live["dropped_budget"], "dropped_client": live["dropped_client"],
        "load": [load0, load1],
    }  # fmt: skip
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
