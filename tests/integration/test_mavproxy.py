"""MAVProxy as the ground-station router: MAVSDK drives our camera through it.

    VehicleLinkLoop --udpout--> MAVProxy (--master udpin) --out udpout--> MAVSDK (udpin)

MAVProxy lives in a venv of its own (it pulls in a non-headless OpenCV):
``deploy/mavproxy-venv.sh`` makes ``REPO/.venv-mavproxy``; without it this test skips.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

REPO = Path(__file__).resolve().parents[2]
MAVPROXY = REPO / ".venv-mavproxy" / "bin" / "mavproxy.py"
sys.path.insert(0, str(REPO / "tests" / "unit" / "mavlink"))
mavsdk = pytest.importorskip("mavsdk", minversion="4.0", reason="pip install 'mavsdk>=4'")
from mavlink_kit import DirBackend, LoopThread, free_udp_port, poll  # noqa: E402
from mavsdk.plugins.camera import Camera  # noqa: E402

from edge.control.vehicle_link import VehicleLinkLoop  # noqa: E402
from edge.core.config import MavlinkConfig  # noqa: E402


@pytest.mark.skipif(not MAVPROXY.exists(), reason=f"{MAVPROXY} absent: run deploy/mavproxy-venv.sh")
def test_mavsdk_takes_a_photo_through_mavproxy(tmp_path: Path) -> None:
    master, out = free_udp_port(), free_udp_port()
    log = open(tmp_path / "mavproxy.log", "w")  # closed in finally
    proc = subprocess.Popen(
        [
            str(MAVPROXY),
            f"--master=udpin:127.0.0.1:{master}",
            f"--out=udpout:127.0.0.1:{out}",
            "--non-interactive",
            "--nowait",
            "--mav20",
            "--default-modules=",
            f"--state-basedir={tmp_path}",
        ],
        cwd=tmp_path,
        stdin=subprocess.DEVNULL,
        stdout=log,
        stderr=subprocess.STDOUT,
    )
    be = DirBackend(tmp_path / "rec")
    loop = VehicleLinkLoop(MavlinkConfig(url=f"udpout:127.0.0.1:{master}", index_file=""), be)
    conf = mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION)
    sdk = mavsdk.Mavsdk(conf)
    try:
        with LoopThread(loop):
            assert (
                sdk.add_any_connection(f"udpin://127.0.0.1:{out}")
                == mavsdk.ConnectionResult.SUCCESS
            )
            system = poll(
                lambda: next((s for s in sdk.get_systems() if s.has_camera()), None),
                30,
                "our camera seen through MAVProxy",
            )
            camera = Camera(system)
            caps: list[Any] = []
            handle = camera.subscribe_capture_info(lambda ci, _ud: caps.append(ci))
            poll(lambda: camera.camera_list().cameras, 20, "camera information")
            camera.take_photo(100)
            poll(lambda: caps, 10, "capture info")
            camera.unsubscribe_capture_info(handle)
            assert caps[0].is_success and caps[0].index == 0
            assert len(be.photos()) == 1
            assert proc.poll() is None, "MAVProxy died"
    finally:
        sdk.destroy()
        conf.destroy()
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=10)
        log.close()
