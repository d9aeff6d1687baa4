"""`auv-edge run` with the vehicle link: MAVSDK takes a photo of the real runtime and starts
and stops video; the photo is a recorded frame with its disparity, named by file and seq."""

from __future__ import annotations

import json
import sys
import threading
from pathlib import Path
from typing import Any

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "unit" / "mavlink"))
mavsdk = pytest.importorskip("mavsdk", minversion="4.0", reason="pip install 'mavsdk>=4'")
from mavlink_kit import FakeAutopilot, free_udp_port, poll  # noqa: E402
from mavsdk.plugins.camera import Camera  # noqa: E402

from edge.core.config import Config, with_overrides  # noqa: E402
from edge.log.reader import open_recording  # noqa: E402
from edge.log.schemas import DISPARITY, LEFT_IMAGE  # noqa: E402
from edge.runtime.compose import build_runtime  # noqa: E402
from edge.runtime.sink import open_sink  # noqa: E402

CAM = 100


def test_mavsdk_drives_the_runtime(tmp_path: Path) -> None:
    port = free_udp_port()
    cfg = with_overrides(
        Config(),
        {"stereo.cost": "census", "stereo.segment": False, "stereo.max_disp": 48,
         "camera.width": 160, "camera.height": 120, "camera.fps": 5.0,
         "runtime.health_period_s": 0.25, "recorder.directory": str(tmp_path),
         "mavlink.url": f"udpin:127.0.0.1:{port}",
         "mavlink.index_file": str(tmp_path / "index.json"),
         "projector.port": "emulator"},
    )  # fmt: skip
    sink = open_sink(cfg, tmp_path / "veh.mcap")
    rt = build_runtime(cfg, sink=sink)
    assert not rt.recording.is_set()  # with a vehicle link, commands decide
    stop = threading.Event()
    result: dict[str, Any] = {}
    th = threading.Thread(target=lambda: result.update(s=rt.run(stop)), daemon=True)
    th.start()
    conf = mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION)
    sdk = mavsdk.Mavsdk(conf)
    try:
        with FakeAutopilot(f"udpout:127.0.0.1:{port}", depth_m=4.0):
            assert (
                sdk.add_any_connection(f"udpout://127.0.0.1:{port}")
                == mavsdk.ConnectionResult.SUCCESS
            )
            system = poll(
                lambda: next((s for s in sdk.get_systems() if s.has_camera()), None), 20, "camera"
            )
            camera = Camera(system)
            captures: list[Any] = []
            h = camera.subscribe_capture_info(lambda ci, _ud: captures.append(ci))
            poll(lambda: camera.camera_list().cameras, 20, "camera information")
            poll(lambda: rt.summary.frames_processed >= 3, 60, "frames")
            camera.take_photo(CAM)
            poll(lambda: captures, 15, "capture info")
            ci = captures[0]
            assert ci.is_success, ci
            assert "veh.mcap#seq=" in ci.file_url
            photo_seq = int(ci.file_url.rsplit("=", 1)[1])
            assert rt.summary.frames_recorded == 1  # only the photo so far
            camera.start_video(CAM)
            assert rt.recording.is_set()
            poll(lambda: rt.summary.frames_recorded >= 4, 30, "video frames")
            camera.stop_video(CAM)
            assert not rt.recording.is_set()
            camera.unsubscribe_capture_info(h)
            health = poll(lambda: rt.last_health.get("link", {}).get("link_ok"), 10, "link ok")
            assert health
            assert rt.last_health["projector"]["connected"]
    finally:
        sdk.destroy()
        conf.destroy()
        stop.set()
        th.join(timeout=60)
    s = result["s"]
    rec = open_recording(s.files[0])
    seqs = [f.seq for f in rec.frames({LEFT_IMAGE, DISPARITY})]
    assert photo_seq in seqs
    assert len(seqs) == s.frames_recorded < s.frames_processed
    caps = [m for _, m in rec.json("/camera/capture")]
    assert [c["seq"] for c in caps] == [photo_seq]
    proj = [m for _, m in rec.json("/projector/status")]
    assert any(p["output_on"] for p in proj)  # on while video was recording
    assert (tmp_path / "index.json").exists()


def test_mavsdk_photos_replay_bit_for_bit(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Issue 25 item 3: the default path (segmentation, the target window whose band follows
    the frames before) on the vehicle; MAVSDK takes 3 photos with unrecorded frames between
    them, and `auv-edge replay` of the file reproduces all 3 (each carries its hint)."""
    from edge.cli import main
    from edge.log.schemas import STEREO_HINT

    port = free_udp_port()
    cfg = with_overrides(
        Config(),
        {"stereo.cost": "census", "stereo.max_disp": 32, "camera.width": 160,
         "camera.height": 120, "camera.fps": 5.0, "recorder.directory": str(tmp_path),
         "mavlink.url": f"udpin:127.0.0.1:{port}",
         "mavlink.index_file": str(tmp_path / "index.json"), "projector.port": ""},
    )  # fmt: skip
    assert cfg.stereo.segment and cfg.stereo.window  # the defaults
    rt = build_runtime(cfg, sink=open_sink(cfg, tmp_path / "veh.mcap"))
    stop = threading.Event()
    result: dict[str, Any] = {}
    th = threading.Thread(target=lambda: result.update(s=rt.run(stop)), daemon=True)
    th.start()
    conf = mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION)
    sdk = mavsdk.Mavsdk(conf)
    captures: list[Any] = []
    try:
        with FakeAutopilot(f"udpout:127.0.0.1:{port}", depth_m=4.0):
            assert (
                sdk.add_any_connection(f"udpout://127.0.0.1:{port}")
                == mavsdk.ConnectionResult.SUCCESS
            )
            system = poll(
                lambda: next((s for s in sdk.get_systems() if s.has_camera()), None), 20, "camera"
            )
            camera = Camera(system)
            h = camera.subscribe_capture_info(lambda ci, _ud: captures.append(ci))
            poll(lambda: camera.camera_list().cameras, 20, "camera information")
            for k in range(3):  # frames computed and not recorded before each photo
                n = rt.summary.frames_processed
                poll(lambda n=n: rt.summary.frames_processed >= n + 3, 60, "frames")
                camera.take_photo(CAM)
                poll(lambda k=k: len(captures) > k, 15, f"capture info {k + 1}")
            camera.unsubscribe_capture_info(h)
    finally:
        sdk.destroy()
        conf.destroy()
        stop.set()
        th.join(timeout=60)
    assert all(c.is_success for c in captures), captures
    s = result["s"]
    assert s.frames_recorded == 3 < s.frames_processed
    rec = open_recording(s.files[0])
    hints = [f.hint for f in rec.frames({STEREO_HINT})]
    assert len(hints) == 3 and all(h is not None for h in hints)
    assert any(h["target_band"] for h in hints if h)  # a band learnt from unrecorded frames
    code = main(["replay", s.files[0], "-o", str(tmp_path / "again.mcap"), "--quiet", "--json"])
    out = capsys.readouterr()
    assert code == 0, out.err
    replay = json.loads(out.out)
    assert replay["replay_counts"] == {"identical": 3, "different": 0, "no_recorded": 0}


def test_flood_and_garbage_do_not_stall_the_runtime(tmp_path: Path) -> None:
    """5,000 messages/s plus garbage for 5 s: frames keep coming, drops are counted."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
    from mavlink_flood import flood

    port = free_udp_port()
    cfg = with_overrides(
        Config(),
        {"stereo.cost": "census", "stereo.segment": False, "stereo.max_disp": 32,
         "camera.width": 160, "camera.height": 120, "camera.sim.realtime": False,
         "recorder.directory": str(tmp_path), "mavlink.url": f"udpin:127.0.0.1:{port}",
         "mavlink.index_file": str(tmp_path / "index.json")},
    )  # fmt: skip
    rt = build_runtime(cfg, sink=None)
    stop = threading.Event()
    th = threading.Thread(target=rt.run, args=(stop,), daemon=True)
    th.start()
    try:
        poll(lambda: rt.summary.frames_processed >= 2, 60, "first frames")
        before = rt.summary.frames_processed
        sent = flood(port, 5000.0, 5.0)
        during = rt.summary.frames_processed - before
    finally:
        stop.set()
        th.join(timeout=60)
    assert sent["messages"] > 15_000 and sent["garbage_bytes"] > 0
    assert during >= 1, "no frame at all during the flood"  # the rate: bench/runtime_flood.py
    dropped = rt.vehicle.loop.dropped() if rt.vehicle else {}
    assert sum(dropped.values()) > 0, dropped
    assert rt.vehicle is not None and rt.vehicle.loop.counters.errors == 0
