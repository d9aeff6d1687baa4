"""MAVSDK 4.x takes photos of the runtime on its default path (fused cost, U-Net window) on
two busy cores, with no autopilot on the link (a bench rig, a GCS straight on the tether) and
with one.

The run is what `auv-edge run --mavlink URL -o FILE` builds, started in a folder without
``recordings/``: the default image index (``recordings/.image_index.json``) once failed to
save there after the first photo, the link's round stopped before its heartbeat, and MAVSDK
said "Heartbeats from system 1 timed out" and timed out the next photos.
"""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "unit" / "mavlink"))
mavsdk = pytest.importorskip("mavsdk", minversion="4.0", reason="pip install 'mavsdk>=4'")
from mavlink_kit import FakeAutopilot, free_udp_port, poll  # noqa: E402
from mavsdk.plugins.camera import Camera  # noqa: E402

from edge.core.config import Config, with_overrides  # noqa: E402
from edge.log.reader import open_recording  # noqa: E402
from edge.runtime.compose import build_runtime  # noqa: E402
from edge.runtime.sink import open_sink  # noqa: E402

CAM = 100
PHOTOS = 3
ATTEMPTS = 10  # a photo not in the file within photo_timeout_s (5 s) fails ("no frame"): retried


@pytest.fixture
def busy_cores() -> Iterator[None]:
    """Two CPU-bound processes beside the run (the machine has two cores)."""
    procs = [subprocess.Popen([sys.executable, "-c", "while 1: pass"]) for _ in range(2)]
    try:
        yield
    finally:
        for p in procs:
            p.kill()
            p.wait()


@pytest.mark.realtime
@pytest.mark.parametrize("autopilot", [False, True], ids=["no-autopilot", "autopilot"])
def test_mavsdk_photos_on_the_default_path_under_load(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, busy_cores: None, autopilot: bool
) -> None:
    port = free_udp_port()
    work = tmp_path / "cwd"
    work.mkdir()
    monkeypatch.chdir(work)  # the default index file's folder does not exist here
    # no autopilot: we connect out to the GCS's port; with one, both connect to ours
    url = f"udpin:127.0.0.1:{port}" if autopilot else f"udpout:127.0.0.1:{port}"
    sdk_url = f"udpout://127.0.0.1:{port}" if autopilot else f"udpin://127.0.0.1:{port}"
    cfg = with_overrides(Config(), {"mavlink.url": url})
    assert (cfg.stereo.cost, cfg.camera.source) == ("fused", "sim")  # the default path
    rt = build_runtime(cfg, sink=open_sink(cfg, tmp_path / "dive.mcap"))
    stop = threading.Event()
    result: dict[str, Any] = {}
    th = threading.Thread(target=lambda: result.update(s=rt.run(stop)), daemon=True)
    th.start()
    conf = mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION)
    sdk = mavsdk.Mavsdk(conf)
    ap = FakeAutopilot(f"udpout:127.0.0.1:{port}", depth_m=4.0) if autopilot else None
    disconnects: list[float] = []
    try:
        if ap is not None:
            ap.__enter__()
        assert sdk.add_any_connection(sdk_url) == mavsdk.ConnectionResult.SUCCESS
        system = poll(
            lambda: next((s for s in sdk.get_systems() if s.has_camera()), None), 60, "camera"
        )
        h_conn = system.subscribe_is_connected(
            lambda ok, _ud: None if ok else disconnects.append(time.monotonic())
        )
        camera = Camera(system)
        captures: list[Any] = []
        h_cap = camera.subscribe_capture_info(lambda ci, _ud: captures.append(ci))
        poll(lambda: camera.camera_list().cameras, 30, "camera information")
        poll(lambda: rt.summary.frames_processed >= 2, 300, "frames")  # Numba may compile
        assert rt.vehicle is not None
        cam = rt.vehicle.loop.camera.counters
        attempts = 0
        while cam.photos < PHOTOS and attempts < ATTEMPTS:
            camera.take_photo(CAM)  # raises CameraError (TIMEOUT) if no ACK came
            attempts += 1
            poll(lambda n=attempts: cam.photos + cam.photo_failures >= n, 60,
                 f"the answer to photo {attempts} ({cam}, {rt.summary.frames_processed} "
                 "frames)")  # fmt: skip
        assert cam.photos >= PHOTOS, (cam, rt.summary)  # a late success is a photo too
        poll(lambda: len(captures) >= cam.photos, 30, "MAVSDK's capture infos")
        camera.unsubscribe_capture_info(h_cap)
        time.sleep(3.5)  # MAVSDK's heartbeat timeout is 3 s: would it have fired?
        system.unsubscribe_is_connected(h_conn)
        assert system.is_connected() and not disconnects
    finally:
        if ap is not None:
            ap.__exit__(None, None, None)
        sdk.destroy()
        conf.destroy()
        stop.set()
        th.join(timeout=120)
    n = len(captures)
    assert n == cam.photos and [c.is_success for c in captures] == [True] * n
    assert [c.index for c in captures] == list(range(n))
    index = json.loads((work / "recordings" / ".image_index.json").read_text())
    assert index == {"next_image_index": n}
    assert rt.vehicle.loop.counters.index_errors == 0
    s = result["s"]
    rec = open_recording(s.files[0])
    caps = [m for _, m in rec.json("/camera/capture")]
    assert [f"dive.mcap#seq={c['seq']}" for c in caps] == [
        c.file_url.rsplit("/", 1)[1] for c in captures
    ]
