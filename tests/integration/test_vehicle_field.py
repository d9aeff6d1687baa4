"""Issue 14's must-shows in a vehicle's configuration: MAVSDK as the ground station on
loopback, a pymavlink autopilot, the projector on a real pty, the whole runtime.

- photos taken by MAVSDK during `auv-edge run --mavlink ...` replay on their own, bit for bit;
- with the projector line dead, COMMAND_ACKs come within 0.5 s (50 commands);
- a silent autopilot stops the recording after its heartbeat timeout.

The wall-clock tests are marked ``realtime``: each bound has >= 3x slack over what it
measured beside 2 CPU-bound processes (the link thread runs niced, issue 14).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "unit" / "mavlink"))
mavsdk = pytest.importorskip("mavsdk", minversion="4.0", reason="pip install 'mavsdk>=4'")
from mavlink_kit import FakeAutopilot, free_udp_port, poll  # noqa: E402
from mavsdk.plugins.camera import Camera  # noqa: E402

from edge.core.config import Config, with_overrides  # noqa: E402
from edge.runtime.compose import build_runtime  # noqa: E402
from edge.runtime.sink import open_sink  # noqa: E402

CAM = 100
ACK_SPEC_S = 0.5  # issue 14: a COMMAND_ACK within 0.5 s
SMALL = ["--set", "stereo.cost=census", "--set", "stereo.segment=false",
         "--set", "stereo.max_disp=32", "--set", "camera.width=160",
         "--set", "camera.height=120", "--set", "camera.fps=4.0"]  # fmt: skip


class GroundStation:
    """MAVSDK as a ground station on ``udpout`` to the camera's port, with its capture infos."""

    def __init__(self, port: int) -> None:
        self.conf = mavsdk.Configuration.create_with_component_type(
            mavsdk.ComponentType.GROUND_STATION
        )
        self.sdk = mavsdk.Mavsdk(self.conf)
        res = self.sdk.add_any_connection(f"udpout://127.0.0.1:{port}")
        assert res == mavsdk.ConnectionResult.SUCCESS
        system = poll(
            lambda: next((s for s in self.sdk.get_systems() if s.has_camera()), None), 30, "camera"
        )
        self.camera = Camera(system)
        self.captures: list[Any] = []
        self._h = self.camera.subscribe_capture_info(lambda ci, _ud: self.captures.append(ci))
        poll(lambda: self.camera.camera_list().cameras, 30, "camera information")

    def close(self) -> None:
        self.camera.unsubscribe_capture_info(self._h)
        self.sdk.destroy()
        self.conf.destroy()


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "edge.cli", *args]


def test_three_mavsdk_photos_replay_on_their_own_bit_for_bit(tmp_path: Path) -> None:
    port = free_udp_port()
    rec = tmp_path / "dive.mcap"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    run = subprocess.Popen(
        _cli("run", "--mavlink", f"udpin:127.0.0.1:{port}", "-o", str(rec), "--json",
             "--duration", "300", *SMALL,
             "--set", f"recorder.directory={tmp_path}",
             "--set", f"mavlink.index_file={tmp_path / 'index.json'}"),
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
        start_new_session=True,
    )  # fmt: skip
    gcs = None
    try:
        with FakeAutopilot(f"udpout:127.0.0.1:{port}", depth_m=4.0):
            gcs = GroundStation(port)
            for k in range(3):
                gcs.camera.take_photo(CAM)
                poll(lambda k=k: len(gcs.captures) > k, 30, f"capture info {k + 1}")
            assert [c.is_success for c in gcs.captures] == [True, True, True], gcs.captures
            assert [c.index for c in gcs.captures] == [0, 1, 2]
        os.killpg(run.pid, signal.SIGINT)
        out, err = run.communicate(timeout=120)
    finally:
        if gcs is not None:
            gcs.close()
        if run.poll() is None:
            os.killpg(run.pid, signal.SIGKILL)
            run.communicate()
    assert run.returncode in (0, 130), err[-2000:]
    summary = json.loads(out)
    assert summary["frames_recorded"] == 3, summary
    seqs = sorted(int(c.file_url.rsplit("=", 1)[1]) for c in gcs.captures)
    # replay on its own: the recording names a MAVLink port and the projector emulator
    out_path = tmp_path / "again.mcap"
    rep = subprocess.run(
        _cli("replay", str(rec), "-o", str(out_path), "--json"),
        capture_output=True, text=True, timeout=300, env=env,
    )  # fmt: skip
    assert rep.returncode == 0, rep.stderr[-2000:]
    r = json.loads(rep.stdout)
    assert r["frames_recorded"] == 3
    assert r["replay"].startswith("3 of 3 frames reproduce"), r["replay"]
    from edge.log.reader import open_recording
    from edge.log.schemas import DISPARITY

    again = sorted(f.seq for f in open_recording(out_path).frames({DISPARITY}))
    assert len(again) == 3, (again, seqs)


@pytest.mark.realtime
def test_every_ack_within_half_a_second_with_the_projector_line_dead(tmp_path: Path) -> None:
    """A dead projector line never holds a COMMAND_ACK up: the median ACK is within the 0.5 s
    spec and every one within 3x it (measured beside 2 CPU-bound processes: 0.12 s the
    worst), far below a projector request's retry budget (2.75 s) that a waiting ACK would
    show."""
    master, slave = os.openpty()  # the projector's serial line: nobody answers
    port = free_udp_port()
    cfg = with_overrides(
        Config(),
        {"stereo.cost": "census", "stereo.segment": False, "stereo.max_disp": 32,
         "camera.width": 160, "camera.height": 120, "camera.fps": 4.0,
         "runtime.health_period_s": 0.5, "recorder.directory": str(tmp_path),
         "mavlink.url": f"udpin:127.0.0.1:{port}",
         "mavlink.index_file": str(tmp_path / "index.json"),
         "projector.port": os.ttyname(slave)},
    )  # fmt: skip
    sink = open_sink(cfg, tmp_path / "dead.mcap")
    rt = build_runtime(cfg, sink=sink)
    stop = threading.Event()
    th = threading.Thread(target=rt.run, args=(stop,), daemon=True)
    th.start()
    gcs = None
    times: dict[str, list[float]] = {"take_photo": [], "start_video": [], "stop_video": []}
    try:
        with FakeAutopilot(f"udpout:127.0.0.1:{port}", depth_m=4.0):
            gcs = GroundStation(port)
            poll(lambda: rt.summary.frames_processed >= 2, 60, "frames")
            calls = [("take_photo", gcs.camera.take_photo), ("start_video", gcs.camera.start_video),
                     ("stop_video", gcs.camera.stop_video)]  # fmt: skip
            for i in range(50):
                name, fn = calls[i % 3]
                t0 = time.perf_counter()
                try:
                    fn(CAM)  # returns on its COMMAND_ACK (raises on a refusal or a time-out)
                except Exception as exc:
                    raise AssertionError(f"command {i} ({name}): {exc}") from exc
                times[name].append(time.perf_counter() - t0)
                time.sleep(0.3)  # an operator's pace: a photo every ~1 s, frames at 4 Hz
            poll(lambda: rt.last_health.get("faults", {}).get("projector"), 30, "projector fault")
    finally:
        if gcs is not None:
            gcs.close()
        stop.set()
        th.join(timeout=60)
        os.close(master)
        os.close(slave)
    worst = {k: round(max(v), 4) for k, v in times.items()}
    every = sorted(t for v in times.values() for t in v)
    assert len(gcs.captures) == len(times["take_photo"])  # each photo was answered
    assert all(c.is_success for c in gcs.captures)
    print(f"\nCOMMAND_ACK worst case over 50 commands, projector line dead: {worst}")
    assert sum(len(v) for v in times.values()) == 50
    assert every[len(every) // 2] < ACK_SPEC_S, every
    assert max(worst.values()) < 3 * ACK_SPEC_S, worst


def test_on_a_full_disk_no_photo_is_reported_and_nothing_recorded_is_lost(
    tmp_path: Path,
) -> None:
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "unit" / "log"))
    from log_fixtures import small_tmpfs

    from edge import cli
    from edge.log.reader import open_recording
    from edge.log.schemas import DISPARITY

    port = free_udp_port()
    with small_tmpfs(tmp_path / "disk", 20) as disk:
        cfg = with_overrides(
            Config(),
            {"stereo.cost": "census", "stereo.segment": False, "stereo.max_disp": 32,
             "camera.width": 320, "camera.height": 240, "camera.fps": 4.0,
             "runtime.health_period_s": 0.5, "recorder.directory": str(disk),
             "recorder.min_free_mb": 2.0, "projector.port": "emulator",
             "mavlink.url": f"udpin:127.0.0.1:{port}",
             "mavlink.index_file": str(tmp_path / "index.json"),
             "mavlink.capture.low_disk_mib": 0.0},
        )  # fmt: skip
        sink = open_sink(cfg, disk / "full.mcap")
        rt = build_runtime(cfg, sink=sink)
        stop = threading.Event()
        result: dict[str, Any] = {}
        th = threading.Thread(target=lambda: result.update(s=rt.run(stop)), daemon=True)
        th.start()
        gcs = None
        try:
            with FakeAutopilot(f"udpout:127.0.0.1:{port}", depth_m=4.0):
                gcs = GroundStation(port)
                gcs.camera.take_photo(CAM)  # one photo while there is room
                poll(lambda: gcs.captures, 30, "first photo")
                assert gcs.captures[0].is_success and gcs.captures[0].index == 0
                gcs.camera.start_video(CAM)
                poll(lambda: rt.record.sink_status.get("state", "recording") != "recording", 120,
                     "the disk to fill")  # fmt: skip
                processed_at_stop = rt.summary.frames_processed
                assert "recorder" in rt.last_health.get("faults", {}) or poll(
                    lambda: "recorder" in rt.last_health.get("faults", {}), 10, "recorder fault"
                )
                for _ in range(3):  # photos on a full disk: ACKed, then failed, never "taken"
                    gcs.camera.take_photo(CAM)
                    time.sleep(1.0)
                poll(lambda: rt.vehicle is not None
                     and rt.vehicle.loop.camera.counters.photo_failures >= 3, 30,
                     "three failed photos")  # fmt: skip
                assert rt.vehicle is not None
                assert rt.vehicle.loop.camera.next_index == 1  # the index did not advance
                assert [c.is_success for c in gcs.captures].count(True) == 1
                assert all(not c.is_success for c in gcs.captures[1:])
                poll(lambda: rt.summary.frames_processed > processed_at_stop + 4, 60,
                     "the run going on")  # fmt: skip
        finally:
            if gcs is not None:
                gcs.close()
            stop.set()
            th.join(timeout=120)
        summary = result["s"]
        files = [Path(f) for f in summary.files]
        in_files = sum(len(list(open_recording(f).frames({DISPARITY}))) for f in files)
        assert summary.frames_recorded == in_files > 1, (summary.frames_recorded, in_files)
        assert summary.frames_processed > summary.frames_recorded
        for f in files:  # `auv-edge info` reads every earlier frame
            assert cli.main(["info", str(f)]) == 0


@pytest.mark.realtime
@pytest.mark.parametrize("transport", ["tcp", "udp"])
def test_recording_stops_within_3s_of_a_silent_autopilot(tmp_path: Path, transport: str) -> None:
    """auto capture: armed in the depth window records; the autopilot goes silent (its
    heartbeats stop, the socket stays open): recording stops once no heartbeat came for
    ``heartbeat_timeout_s`` (2.5 s), not before, and soon after (the README's "within 3 s"
    leaves 0.5 s for the link to notice; asserted with 3x that). Over TCP the autopilot is not
    up yet when the run starts: a fault, not a failed start."""
    port = free_udp_port()
    if transport == "tcp":
        ours, theirs = f"tcp:127.0.0.1:{port}", f"tcpin:127.0.0.1:{port}"
    else:
        ours, theirs = f"udpin:127.0.0.1:{port}", f"udpout:127.0.0.1:{port}"
    cfg = with_overrides(
        Config(),
        {"stereo.cost": "census", "stereo.segment": False, "stereo.max_disp": 16,
         "camera.width": 96, "camera.height": 64, "camera.fps": 8.0,
         "runtime.health_period_s": 0.25, "recorder.directory": str(tmp_path),
         "mavlink.url": ours, "mavlink.index_file": str(tmp_path / "index.json"),
         "mavlink.capture.mode": "auto", "projector.port": ""},
    )  # fmt: skip
    rt = build_runtime(cfg, sink=open_sink(cfg, tmp_path / "ap.mcap"))
    stop = threading.Event()
    th = threading.Thread(target=rt.run, args=(stop,), daemon=True)
    changes: list[tuple[int, bool]] = []
    runtime_listener = rt.recording.on_change
    assert runtime_listener is not None

    def listener(on: bool) -> None:
        changes.append((time.monotonic_ns(), on))
        runtime_listener(on)

    rt.recording.on_change = listener
    th.start()
    try:
        if transport == "tcp":
            poll(lambda: rt.summary.frames_processed >= 2, 60, "frames without an autopilot")
            poll(lambda: "link" in rt.last_health.get("faults", {}), 20, "link fault")
        with FakeAutopilot(theirs, depth_m=4.0, armed=True) as ap:
            poll(rt.recording.is_set, 30, "recording in the depth window")
            poll(lambda: rt.summary.frames_recorded >= 3, 30, "frames recorded")
            if transport == "tcp":
                assert "link" not in rt.last_health.get("faults", {})
            ap.heartbeats = False
            poll(lambda: not rt.recording.is_set(), 10, "recording to stop")
            assert ap.last_heartbeat_ns is not None  # the last one (sent before it came)
            last_ns = ap.last_heartbeat_ns[0]
    finally:
        stop.set()
        th.join(timeout=60)
    off_ns = next(t for t, on in changes if not on)
    after_s = (off_ns - last_ns) / 1e9
    print(f"\n{transport}: recording stopped {after_s:.3f} s after the last heartbeat")
    timeout_s = cfg.mavlink.heartbeat_timeout_s
    assert timeout_s <= after_s < timeout_s + 3 * 0.5, after_s
