"""The link thread never waits (issue 14, item 3): with photos that take 2 s to land in
the file, MAVSDK's take-photo and start/stop-video calls still get their COMMAND_ACK at
once and our heartbeats keep 1 Hz, counted at a pymavlink peer on the same port.

Topology, loopback UDP: VehicleLinkLoop listens (``udpin``); a pymavlink fake ArduSub, a
pymavlink heartbeat counter and MAVSDK (``udpout``) send to it; it answers every peer.
The measured worst ACK time is printed (``pytest -s``). Marked ``realtime``: the median ACK
within the spec, every ACK within 3x it (measured beside 2 CPU-bound processes: 52 ms the
worst); heartbeat gaps under 2 s, where a link thread waiting on a 2 s photo would leave
3 s (measured: 1.01 s).
"""

from __future__ import annotations

import itertools
import sys
import threading
import time
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "unit" / "mavlink"))
mavsdk = pytest.importorskip("mavsdk", minversion="4.0", reason="pip install 'mavsdk>=4'")
from mavlink_kit import (  # noqa: E402
    DirBackend,
    FakeAutopilot,
    LoopThread,
    connect,
    free_udp_port,
    poll,
)
from mavsdk.plugins.camera import Camera  # noqa: E402

from edge.control.vehicle_link import VehicleLinkLoop  # noqa: E402
from edge.core.config import MavlinkConfig  # noqa: E402

CAM = 100
COMMANDS = 50
SPEC_S = 0.5  # the figure: the median ACK
BOUND_S = 3 * SPEC_S  # every ACK, on a loaded CI machine


class HeartbeatCounter:
    """A pymavlink peer that says hello once a second and notes when our heartbeats come."""

    def __init__(self, port: int) -> None:
        self.conn = connect(f"udpout:127.0.0.1:{port}", 254, 191)
        self.times: list[float] = []
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self) -> HeartbeatCounter:
        self.thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self.thread.join(timeout=5)
        self.conn.close()

    def _run(self) -> None:
        next_hello = 0.0
        while not self._stop.is_set():
            if time.monotonic() >= next_hello:
                next_hello = time.monotonic() + 1.0
                self.conn.mav.heartbeat_send(6, 8, 0, 0, 4)
            m = self.conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.05)
            if m is not None and m.get_srcComponent() == CAM:
                self.times.append(time.monotonic())


@pytest.mark.realtime
def test_acks_at_once_and_heartbeats_keep_1hz_while_photos_take_2s(tmp_path: Path) -> None:
    port = free_udp_port()
    be = DirBackend(tmp_path / "rec", photo_delay_s=2.0)
    cfg = MavlinkConfig(url=f"udpin:127.0.0.1:{port}", index_file=str(tmp_path / "i.json"))
    loop = VehicleLinkLoop(cfg, be)
    conf = mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION)
    sdk = mavsdk.Mavsdk(conf)
    try:
        with LoopThread(loop), FakeAutopilot(f"udpout:127.0.0.1:{port}", depth_m=7.5):
            assert sdk.add_any_connection(f"udpout://127.0.0.1:{port}") == (
                mavsdk.ConnectionResult.SUCCESS
            )
            system = poll(
                lambda: next((s for s in sdk.get_systems() if s.has_camera()), None), 15, "system"
            )
            camera = Camera(system)
            poll(lambda: camera.camera_list().cameras, 15, "camera list")
            captures: list[object] = []
            handle = camera.subscribe_capture_info(lambda ci, _ud: captures.append(ci))
            with HeartbeatCounter(port) as hb:
                time.sleep(1.5)  # the counter's first hello reaches the loop
                t_start = time.monotonic()
                waits: list[tuple[str, float]] = []
                calls = [
                    ("take_photo", lambda: camera.take_photo(CAM)),
                    ("start_video", lambda: camera.start_video(CAM)),
                    ("stop_video", lambda: camera.stop_video(CAM)),
                ]
                for k in range(COMMANDS):
                    name, call = calls[k % 3]
                    t0 = time.monotonic()
                    try:
                        call()  # blocks until MAVSDK has our COMMAND_ACK
                    except Exception as exc:  # Denied (queue full) is an ACK too
                        assert "Denied" in str(exc) or "DENIED" in str(exc), exc
                    waits.append((name, time.monotonic() - t0))
                    time.sleep(0.1)
                time.sleep(3.0)  # the last photos land
                t_end = time.monotonic()
                beats = [t for t in hb.times if t_start <= t <= t_end]
            camera.unsubscribe_capture_info(handle)
        worst = max(waits, key=lambda w: w[1])
        span = t_end - t_start
        gaps = [b - a for a, b in itertools.pairwise(beats)]
        print(
            f"\nworst COMMAND_ACK wait over {COMMANDS} commands: {worst[1] * 1000:.1f} ms "
            f"({worst[0]}); heartbeats {len(beats)} in {span:.1f} s, "
            f"largest gap {max(gaps):.2f} s; photos {len(be.photos())}"
        )
        median = sorted(w for _, w in waits)[len(waits) // 2]
        assert median < SPEC_S, f"median {median} s, spec {SPEC_S} s"
        assert worst[1] < BOUND_S, f"spec {SPEC_S} s: {worst}"
        assert len(beats) >= int(span) - 1 and max(gaps) < 2.0
        assert len(be.photos()) >= 3 and len(captures) == len(be.photos())
    finally:
        sdk.destroy()
        conf.destroy()
