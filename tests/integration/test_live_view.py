"""The live view (issue 19) against real peers on loopback: Foxglove's own TypeScript client
(@foxglove/ws-protocol) on a running ``auv-edge run``, a client that stops reading, the
client limit, the bind address and commands.

The TypeScript client needs node and ``npm ci --prefix tests/integration/live_ts``; skipped
with a reason otherwise. The others use a small WebSocket client on a raw socket.
"""

from __future__ import annotations

import base64
import itertools
import json
import os
import shutil
import signal
import socket
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("foxglove", reason="the live view needs foxglove-sdk (extra [live])")

from edge.core.config import LiveConfig
from edge.live.server import COMMAND_TOPIC, LiveServer
from edge.log import schemas
from edge.log.reader import open_recording

REPO = Path(__file__).resolve().parents[2]
TS_DIR = Path(__file__).with_name("live_ts")
TOPICS = (schemas.LEFT_IMAGE, schemas.DISPARITY, schemas.POINTS, schemas.HEALTH)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _run(port: int, *extra: str, output: Path | None = None) -> subprocess.Popen[bytes]:
    sets = {
        "camera.width": 160, "camera.height": 120, "camera.fps": 4, "stereo.max_disp": 48,
        "stereo.cost": "census", "stereo.segment": "false", "projector.port": '""',
        "live.enabled": "true", "live.port": port,
    }  # fmt: skip
    args = [sys.executable, "-m", "edge.cli", "run", "--duration", "600", "--quiet"]
    args += ["-o", str(output)] if output else ["--no-record"]
    args += [x for k, v in sets.items() for x in ("--set", f"{k}={v}")] + list(extra)
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    return subprocess.Popen(args, cwd=REPO, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE)  # fmt: skip


def _stop(proc: subprocess.Popen[bytes]) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err.decode()[-3000:]


class WsClient:
    """Just enough of a WebSocket client (RFC 6455) for the Foxglove protocol's JSON side."""

    def __init__(self, port: int, rcvbuf: int | None = None) -> None:
        self.sock = socket.socket()
        if rcvbuf:
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
        self.sock.settimeout(30.0)
        self.sock.connect(("127.0.0.1", port))
        key = base64.b64encode(os.urandom(16)).decode()
        self.sock.sendall(
            (f"GET / HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\n"
             f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n"
             "Sec-WebSocket-Protocol: foxglove.sdk.v1, foxglove.websocket.v1\r\n\r\n").encode()
        )  # fmt: skip
        self.buf = b""
        while b"\r\n\r\n" not in self.buf:
            chunk = self.sock.recv(4096)
            if not chunk:
                break
            self.buf += chunk
        head, _, self.buf = self.buf.partition(b"\r\n\r\n")
        self.status = head.split(b"\r\n")[0].decode()

    def _recv(self, n: int) -> bytes:
        while len(self.buf) < n:
            chunk = self.sock.recv(65536)
            if not chunk:
                raise ConnectionError("closed")
            self.buf += chunk
        out, self.buf = self.buf[:n], self.buf[n:]
        return out

    def frame(self) -> tuple[int, bytes]:
        b0, b1 = self._recv(2)
        n = b1 & 0x7F
        if n == 126:
            n = int.from_bytes(self._recv(2), "big")
        elif n == 127:
            n = int.from_bytes(self._recv(8), "big")
        return b0 & 0x0F, self._recv(n)

    def json_until(self, op: str) -> dict[str, Any]:
        while True:
            opcode, data = self.frame()
            if opcode == 1:
                msg = json.loads(data)
                if msg.get("op") == op:
                    return msg

    def send(self, payload: bytes, opcode: int) -> None:
        mask = os.urandom(4)
        n = len(payload)
        head = bytes([0x80 | opcode])
        head += bytes([0x80 | n]) if n < 126 else bytes([0x80 | 126]) + n.to_bytes(2, "big")
        self.sock.sendall(head + mask + bytes(c ^ mask[i % 4] for i, c in enumerate(payload)))

    def send_json(self, obj: dict[str, Any]) -> None:
        self.send(json.dumps(obj).encode(), 1)

    def close(self) -> None:
        self.sock.close()


def _wait_port(port: int, proc: subprocess.Popen[bytes], timeout_s: float = 240.0) -> None:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        assert proc.poll() is None, proc.communicate()[1].decode()[-3000:]
        try:
            socket.create_connection(("127.0.0.1", port), timeout=1.0).close()
            return
        except OSError:
            time.sleep(0.5)
    raise AssertionError(f"the live port {port} never opened")


def _wait_frames(port: int, timeout_s: float = 240.0) -> None:
    """Until health says frames are being processed (the first run compiles Numba)."""
    c = WsClient(port)
    try:
        adv = c.json_until("advertise")
        health = next(ch["id"] for ch in adv["channels"] if ch["topic"] == schemas.HEALTH)
        c.send_json({"op": "subscribe", "subscriptions": [{"id": 1, "channelId": health}]})
        t0 = time.monotonic()
        while time.monotonic() - t0 < timeout_s:
            opcode, data = c.frame()
            if opcode == 2 and data[0] == 1 and json.loads(data[13:]).get("fps", 0) > 1.0:
                return
        raise AssertionError("no frames from the runtime")
    finally:
        c.close()


@pytest.fixture
def node() -> str:
    exe = shutil.which("node")
    if exe is None:
        pytest.skip("node is not installed")
    if not (TS_DIR / "node_modules" / "@foxglove" / "ws-protocol").is_dir():
        pytest.skip("run `npm ci --prefix tests/integration/live_ts` first")
    return exe


@pytest.mark.realtime
def test_ws_protocol_client_decodes_every_message_at_the_configured_rates(node: str) -> None:
    port = _free_port()
    proc = _run(port)
    try:
        _wait_port(port, proc)
        _wait_frames(port)
        res = subprocess.run(
            [node, str(TS_DIR / "client.mjs"), f"ws://127.0.0.1:{port}", "12", *TOPICS],
            capture_output=True, timeout=120, check=False, cwd=TS_DIR,
        )  # fmt: skip
    finally:
        _stop(proc)
    assert res.returncode == 0, res.stdout.decode()[-2000:] + res.stderr.decode()[-2000:]
    out = json.loads(res.stdout)
    assert out["errors"] == []
    assert out["serverInfo"]["capabilities"] == []  # no commands by default
    ch = out["channels"]
    assert ch[schemas.LEFT_IMAGE]["schemaName"] == "foxglove.CompressedImage"
    assert ch[schemas.DISPARITY]["schemaName"] == "foxglove.CompressedImage"  # colour JPEG
    assert ch[schemas.POINTS]["schemaName"] == "foxglove.PointCloud"
    assert ch[schemas.HEALTH]["schemaEncoding"] == "jsonschema"
    first = out["first"]
    assert first[schemas.LEFT_IMAGE]["format"] == "jpeg"
    assert first[schemas.LEFT_IMAGE]["data"]["bytes"] > 100
    assert first[schemas.POINTS]["point_stride"] == 16
    assert first[schemas.POINTS]["data"]["bytes"] % 16 == 0
    assert "live" in first[schemas.HEALTH] and first[schemas.HEALTH]["live"]["clients"] >= 1
    # the defaults: image 2 Hz, disparity, points and health 1 Hz (the sim gives 4 fps): never
    # faster; slower only as far as a loaded machine slows the pipeline (3x slack)
    for topic, hz in ((schemas.LEFT_IMAGE, 2.0), (schemas.DISPARITY, 1.0),
                      (schemas.POINTS, 1.0), (schemas.HEALTH, 1.0)):  # fmt: skip
        times = out["times"][topic]
        assert len(times) >= 12 * hz / 3, (topic, len(times))
        period = statistics.median(b - a for a, b in itertools.pairwise(times))
        assert 0.6 / hz < period < 3.0 / hz, (topic, period)


def _rss_kb(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    raise AssertionError("no VmRSS")


def test_a_client_that_stops_reading_costs_no_memory_and_its_drops_are_counted(
    tmp_path: Path,
) -> None:
    port = _free_port()
    rec = tmp_path / "run.mcap"
    # far more than the client takes: the gate's per-client bound has to drop
    proc = _run(port, "--set", "live.max_kbps=50000", "--set", "live.image_scale=1.0",
                "--set", "live.image_hz=4", "--set", "live.jpeg_quality=100",
                "--set", "live.client_buffer_kb=64", "--set", "recorder.fsync=off",
                output=rec)  # fmt: skip
    c = None
    try:
        _wait_port(port, proc)
        _wait_frames(port)
        c = WsClient(port, rcvbuf=4096)
        adv = c.json_until("advertise")
        ids = [ch["id"] for ch in adv["channels"] if ch["topic"] in TOPICS]
        subs = [{"id": i, "channelId": ch} for i, ch in enumerate(ids)]
        c.send_json({"op": "subscribe", "subscriptions": subs})
        time.sleep(5.0)  # the queues fill up to their bounds
        before = _rss_kb(proc.pid)
        time.sleep(30.0)  # the client reads nothing
        after = _rss_kb(proc.pid)
    finally:
        if c is not None:
            c.close()
        _stop(proc)
    assert after - before <= 5 * 1024, (before, after)
    health = [h for _, h in open_recording(rec).json(schemas.HEALTH)]
    live = health[-1]["live"]
    assert live["dropped_client"] > 0
    assert live["bytes"] > 0


class _Switch:
    """A real Commands object: remembers what it was told."""

    def __init__(self) -> None:
        self.calls: list[tuple[bool, str]] = []

    def set_recording(self, on: bool, reason: str) -> None:
        self.calls.append((on, reason))


def _command(c: WsClient) -> None:
    chan = {"id": 7, "topic": COMMAND_TOPIC, "encoding": "json", "schemaName": "auv_edge.Cmd"}
    c.send_json({"op": "advertise", "channels": [chan]})
    time.sleep(0.3)
    c.send(b"\x01" + (7).to_bytes(4, "little") + json.dumps({"on": False}).encode(), 2)


def test_loopback_by_default_a_client_limit_and_no_commands_unless_allowed() -> None:
    assert LiveConfig().host == "127.0.0.1" and LiveConfig().allow_commands is False
    switch = _Switch()
    with LiveServer(LiveConfig(port=0, max_clients=1), (24, 32), max_disp=16,
                    commands=switch) as srv:  # fmt: skip
        assert srv.gate._listen.getsockname()[0] == "127.0.0.1"
        a = WsClient(srv.port)
        assert a.status.split()[1] == "101"
        b = WsClient(srv.port)  # one too many
        assert b.status.split()[1] == "503"
        b.close()
        info = a.json_until("serverInfo")
        assert info["capabilities"] == []
        _command(a)
        time.sleep(1.0)
        a.close()
        assert srv.stats()["live"]["rejected"] == 1
    assert switch.calls == []  # refused: the vehicle's state is not a client's to change

    with LiveServer(LiveConfig(port=0, allow_commands=True), (24, 32), max_disp=16,
                    commands=switch) as srv:  # fmt: skip
        a = WsClient(srv.port)
        assert "clientPublish" in a.json_until("serverInfo")["capabilities"]
        _command(a)
        t0 = time.monotonic()
        while not switch.calls and time.monotonic() - t0 < 10:
            time.sleep(0.1)
        a.close()
    assert switch.calls == [(False, "live client")]


@pytest.mark.realtime
def test_live_serves_a_recording_at_its_own_pace(tmp_path: Path) -> None:
    import numpy as np

    from edge.core.config import RecorderConfig
    from edge.log.recorder import Recorder
    from edge.log.records import FrameRecord

    rng = np.random.default_rng(0)
    cfg = RecorderConfig(min_free_mb=0, fsync="off")
    with Recorder(cfg, tmp_path, "rec") as rec:
        for i in range(40):  # 4 s of frames at 10 fps
            t = 10**18 + i * 10**8
            img = rng.integers(0, 256, (48, 64, 3), dtype=np.uint8)
            disp = rng.random((48, 64), dtype=np.float32) * 16
            pts = rng.normal(size=(30, 3)).astype(np.float32)
            cols = rng.integers(0, 256, (30, 3), dtype=np.uint8)
            rec.write_frame(FrameRecord(i, t, img, img, disp, pts, cols, None, ()))
            rec.write_json(schemas.HEALTH, t, {"fps": 10.0, "seq": i})
    port = _free_port()
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    t0 = time.monotonic()
    proc = subprocess.Popen(
        [sys.executable, "-m", "edge.cli", "live", str(rec.files[0]), "--set", f"live.port={port}"],
        cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
    )  # fmt: skip
    got: dict[int, int] = {}
    try:
        _wait_port(port, proc, timeout_s=60)
        c = WsClient(port)
        adv = c.json_until("advertise")
        ids = {ch["id"]: ch["topic"] for ch in adv["channels"]}
        subs = [{"id": cid, "channelId": cid} for cid, t in ids.items() if t in TOPICS]
        c.send_json({"op": "subscribe", "subscriptions": subs})
        try:
            while True:
                opcode, data = c.frame()
                if opcode == 2 and data[0] == 1:
                    sub = int.from_bytes(data[1:5], "little")
                    got[sub] = got.get(sub, 0) + 1
        except (ConnectionError, OSError):
            pass  # the server ends at the file's end
        c.close()
    finally:
        out, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err.decode()[-2000:]
    assert time.monotonic() - t0 >= 3.5  # at the recording's pace, not all at once
    by_topic = {ids[k]: n for k, n in got.items()}
    assert by_topic.get(schemas.LEFT_IMAGE, 0) >= 3  # 2 Hz over ~4 s
    assert by_topic.get(schemas.HEALTH, 0) >= 2 and by_topic.get(schemas.POINTS, 0) >= 2
    assert "served" in out.decode()


def test_the_measurement_is_forwarded_as_recorded() -> None:
    """/stereo/measurement (a foxglove.SceneUpdate, edge.measure.scene) handed to the live
    view already encoded reaches a subscribed client byte for byte, on a channel with the
    recording's schema. The runtime's live step (measure.live) is another helper's: the
    SceneUpdate here is published by the test, as the record thread's tap would."""
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

    from edge.measure.frame import FrameMeasurement
    from edge.measure.scene import measurement_scene

    ends = np.array([[-0.15, 0.0, 0.8], [0.15, 0.02, 0.82]])
    m = FrameMeasurement(
        length_m=0.301, sigma_length_m=0.004, height_m=0.1, sigma_height_m=0.003,
        range_m=0.81, sigma_range_m=0.002, azimuth_rad=0.0, elevation_rad=0.0,
        sigma_bearing_rad=0.001, oblique_deg=2.0, ends_m=ends,
        ends_px=np.array([[100.0, 120.0], [400.0, 125.0]]), centroid_m=ends.mean(axis=0),
        n_points=900, n_end=40, area_px=5000,
    )  # fmt: skip
    data = measurement_scene(123_000_000, [(1, m)]).SerializeToString()
    with LiveServer(LiveConfig(port=0), (24, 32), max_disp=16) as srv:
        c = WsClient(srv.port)
        adv = c.json_until("advertise")
        ch = next(ch for ch in adv["channels"] if ch["topic"] == schemas.MEASUREMENT)
        assert ch["schemaName"] == "foxglove.SceneUpdate" and ch["encoding"] == "protobuf"
        c.send_json({"op": "subscribe", "subscriptions": [{"id": 7, "channelId": ch["id"]}]})
        done = threading.Event()

        def feed() -> None:  # as the record thread's tap: the latest, frame after frame
            while not done.wait(0.05):
                srv.mailbox.put_message(schemas.MEASUREMENT, 123_000_000, data)
                srv.notify()

        feeder = threading.Thread(target=feed, name="feed")
        feeder.start()
        got = None
        try:
            while got is None:  # the client's socket times out after 30 s
                opcode, msg = c.frame()
                if opcode == 2 and msg[0] == 1 and int.from_bytes(msg[1:5], "little") == 7:
                    got = msg[13:]
        finally:
            done.set()
            feeder.join()
            c.close()
    assert got == data, "no /stereo/measurement message reached the client"
    scene = SceneUpdate.FromString(got)
    assert scene.entities[0].id == "target-1" and scene.entities[0].texts[0].text.startswith(
        "#1 0.301 m"
    )
    assert srv.stats()["live"]["topics"][schemas.MEASUREMENT]["sent"] >= 1


def test_a_measuring_run_sends_its_measurement_live() -> None:
    """``auv-edge run`` with ``measure.live`` and the live view: a client subscribed to
    /stereo/measurement gets the frames' SceneUpdates, a target's axis (two end points in
    metres, in front of the camera) and its length as text."""
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

    port = _free_port()
    proc = _run(port, "--set", "stereo.segment=true", "--set", "measure.live=true",
                "--set", "camera.width=320", "--set", "camera.height=240")  # fmt: skip
    scene = None
    try:
        _wait_port(port, proc)
        c = WsClient(port)
        try:
            adv = c.json_until("advertise")
            ch = next(ch for ch in adv["channels"] if ch["topic"] == schemas.MEASUREMENT)
            c.send_json({"op": "subscribe", "subscriptions": [{"id": 3, "channelId": ch["id"]}]})
            t0 = time.monotonic()
            while scene is None and time.monotonic() - t0 < 300:  # the first run compiles
                opcode, msg = c.frame()
                if opcode == 2 and msg[0] == 1 and int.from_bytes(msg[1:5], "little") == 3:
                    got = SceneUpdate.FromString(msg[13:])
                    if got.entities:
                        scene = got
        finally:
            c.close()
    finally:
        _stop(proc)
    assert scene is not None, "no measured target reached the client"
    e = scene.entities[0]
    assert e.id == "target-1" and e.frame_id
    ends = [(p.x, p.y, p.z) for p in e.lines[0].points]
    assert len(ends) == 2 and all(0.1 < z < 10.0 for _, _, z in ends)
    length = float(np.linalg.norm(np.subtract(ends[0], ends[1])))
    assert e.texts[0].text.startswith(f"#1 {length:.3f} m"), (e.texts[0].text, length)
