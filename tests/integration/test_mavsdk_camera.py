"""Our camera component against MAVSDK (PyPI ``mavsdk`` 4.x: the native C++ core through
ctypes, an independent MAVLink implementation; no mavsdk_server needed).

Topology, all loopback UDP: VehicleLinkLoop listens (``udpin``); a pymavlink fake ArduSub
and MAVSDK (``udpout``) send to it and it answers every peer it heard.
"""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "unit" / "mavlink"))
mavsdk = pytest.importorskip("mavsdk", minversion="4.0", reason="pip install 'mavsdk>=4'")
from mavlink_kit import DirBackend, FakeAutopilot, LoopThread, free_udp_port, poll  # noqa: E402
from mavsdk.plugins.camera import Camera  # noqa: E402

from edge.control.vehicle_link import VehicleLinkLoop  # noqa: E402
from edge.core.config import MavlinkConfig  # noqa: E402
from firmware_interface.mavlink import messages as M  # noqa: E402

CAM = 100


@dataclass
class Rig:
    loop: VehicleLinkLoop
    backend: DirBackend
    camera: Any
    captures: list[Any]
    drop_photo_acks: list[int]  # how many IMAGE_START_CAPTURE ACKs to drop (test hook)
    dropped: list[M.CommandAck]


@pytest.fixture(scope="module")
def rig(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Rig]:
    tmp = tmp_path_factory.mktemp("mavsdk")
    port = free_udp_port()
    be = DirBackend(tmp / "rec")
    drop: list[int] = [0]
    dropped: list[M.CommandAck] = []
    lock = threading.Lock()

    def hook(msg: M.Outbound) -> bool:
        if isinstance(msg, M.CommandAck) and msg.command == M.CMD_IMAGE_START_CAPTURE:
            with lock:
                if drop[0] > 0:
                    drop[0] -= 1
                    dropped.append(msg)
                    return False
        return True

    cfg = MavlinkConfig(url=f"udpin:127.0.0.1:{port}", index_file=str(tmp / "idx.json"))
    loop = VehicleLinkLoop(cfg, be, on_outbound=hook)
    sdk = None
    with LoopThread(loop), FakeAutopilot(f"udpout:127.0.0.1:{port}", depth_m=7.5):
        conf = mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION)
        sdk = mavsdk.Mavsdk(conf)
        try:
            assert (
                sdk.add_any_connection(f"udpout://127.0.0.1:{port}")
                == mavsdk.ConnectionResult.SUCCESS
            )
            system = poll(
                lambda: next((s for s in sdk.get_systems() if s.has_camera()), None), 15, "system"
            )
            camera = Camera(system)
            captures: list[Any] = []
            handle = camera.subscribe_capture_info(lambda ci, _ud: captures.append(ci))
            yield Rig(loop, be, camera, captures, drop, dropped)
            camera.unsubscribe_capture_info(handle)
        finally:
            sdk.destroy()
            conf.destroy()


def wait_captures(rig: Rig, n: int, timeout_s: float = 10.0) -> list[Any]:
    poll(lambda: len(rig.captures) >= n, timeout_s, f"{n} capture infos")
    return rig.captures


def test_lists_our_camera_with_its_information(rig: Rig) -> None:
    cams = poll(lambda: rig.camera.camera_list().cameras, 15, "camera list")
    assert len(cams) == 1
    info = cams[0]
    assert (info.component_id, info.vendor_name, info.model_name) == (CAM, "auv-edge", "stereo")


def test_reads_storage_of_the_recording_disk(rig: Rig) -> None:
    st = poll(lambda: rig.camera.get_storage(CAM), 15, "storage")
    real = rig.backend.storage()
    assert st.total_storage_mib == pytest.approx(real.total_mib, rel=1e-6)
    assert st.available_storage_mib == pytest.approx(real.available_mib, rel=0.05)
    assert st.storage_status == 2  # Formatted (MAVLink STORAGE_STATUS_READY)


def test_take_photo_and_capture_info(rig: Rig) -> None:
    before = len(rig.captures)
    rig.camera.take_photo(CAM)
    ci = wait_captures(rig, before + 1)[before]
    assert ci.is_success and ci.index == rig.loop.camera.next_index - 1
    assert ci.file_url.endswith(f"rec.mcap#seq={rig.backend.seq}")
    assert ci.position.latitude_deg == pytest.approx(47.3977419, abs=1e-6)
    assert ci.position.relative_altitude_m == pytest.approx(-7.5, abs=0.01)
    assert len(rig.backend.photos()) == rig.backend.seq


def test_resent_take_photo_gives_one_photo(rig: Rig) -> None:
    """Our first ACK is lost: MAVSDK sends the command again and gets one photo, not two."""
    photos_before = len(rig.backend.photos())
    dups_before = rig.loop.camera.counters.duplicates
    rig.drop_photo_acks[0] = 1
    rig.camera.take_photo(CAM)  # blocks until the ACK of the resend
    assert len(rig.dropped) == 1
    assert rig.loop.camera.counters.duplicates == dups_before + 1
    time.sleep(0.5)
    assert len(rig.backend.photos()) == photos_before + 1


def test_photo_interval_start_and_stop(rig: Rig) -> None:
    before = len(rig.captures)
    rig.camera.start_photo_interval(CAM, 0.3)
    wait_captures(rig, before + 3)
    rig.camera.stop_photo_interval(CAM)
    time.sleep(0.3)  # a shot already in flight may still land
    n = len(rig.captures)
    time.sleep(1.0)
    assert len(rig.captures) == n and not rig.loop.camera.interval_active
    idx = [c.index for c in rig.captures]
    assert idx == sorted(idx) and len(set(idx)) == len(idx)  # indices only grow


def test_video_start_and_stop(rig: Rig) -> None:
    starts = rig.backend.video_starts
    rig.camera.start_video(CAM)
    assert rig.backend.recording() and rig.backend.video_starts == starts + 1
    rig.camera.stop_video(CAM)
    assert not rig.backend.recording()
