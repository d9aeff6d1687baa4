"""A dive in a vehicle's configuration, end to end: a calibration file made by `auv-edge
calibrate` from rendered boards, `auv-edge run --mavlink` with MAVSDK as the ground station
and a pymavlink autopilot on the other end, the projector on the pty emulator; then the
recording replayed on its own, with only the calibration file named again."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "unit" / "mavlink"))
pytest.importorskip("mavsdk", minversion="4.0", reason="pip install 'mavsdk>=4'")
from mavlink_kit import FakeAutopilot, free_udp_port, poll
from test_vehicle_field import CAM, GroundStation, _cli

from edge.log.reader import open_recording
from edge.log.schemas import DISPARITY, HEALTH

ENV = {**os.environ, "PYTHONUNBUFFERED": "1"}


def _ok(*args: str) -> subprocess.CompletedProcess[str]:
    p = subprocess.run(_cli(*args), capture_output=True, text=True, timeout=600, env=ENV)
    assert p.returncode == 0, p.stderr[-3000:]
    return p


def test_calibrated_dive_with_mavsdk_and_the_projector_replays_on_its_own(tmp_path: Path) -> None:
    boards, cal = tmp_path / "boards", tmp_path / "cal.toml"
    _ok("sim", "boards", "-o", str(boards), "--size", "320x240", "--poses", "5", "--rays", "2")
    _ok("calibrate", str(boards), "-o", str(cal))
    port = free_udp_port()
    rec = tmp_path / "dive.mcap"
    vehicle = ["--set", "stereo.cost=census", "--set", "stereo.segment=false",
               "--set", "stereo.max_disp=48", "--set", "camera.width=320",
               "--set", "camera.height=240", "--set", "camera.fps=4.0",
               "--set", f"calibration.file={cal}", "--set", "projector.port=emulator",
               "--set", f"recorder.directory={tmp_path}",
               "--set", f"mavlink.index_file={tmp_path / 'index.json'}"]  # fmt: skip
    run = subprocess.Popen(
        _cli("run", "--mavlink", f"udpin:127.0.0.1:{port}", "-o", str(rec), "--json",
             "--duration", "300", *vehicle),
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV,
        start_new_session=True,
    )  # fmt: skip
    gcs = None
    try:
        with FakeAutopilot(f"udpout:127.0.0.1:{port}", depth_m=4.0):
            gcs = GroundStation(port)
            for k in range(2):
                gcs.camera.take_photo(CAM)
                poll(lambda k=k: len(gcs.captures) > k, 60, f"capture info {k + 1}")
            assert [c.is_success for c in gcs.captures] == [True, True], gcs.captures
        os.killpg(run.pid, signal.SIGINT)
        out, err = run.communicate(timeout=120)
    finally:
        if gcs is not None:
            gcs.close()
        if run.poll() is None:
            os.killpg(run.pid, signal.SIGKILL)
            run.communicate()
    assert run.returncode in (0, 130), err[-2000:]
    assert json.loads(out)["frames_recorded"] == 2
    recording = open_recording(rec)
    assert recording.config["calibration"]["file"] == str(cal)
    health = [m for _, _, m in recording.messages({HEALTH})]
    last = json.loads(health[-1].data) if health else {}
    assert last.get("calibrated") is True, last
    assert "projector" in json.dumps(last)  # the emulator's line was up and reported

    # another machine: the recording's own config, only the calibration file named again
    moved = tmp_path / "elsewhere.toml"
    moved.write_text(cal.read_text())
    cal.unlink()
    again = tmp_path / "again.mcap"
    bad = subprocess.run(_cli("replay", str(rec), "-o", str(again), "--json"),
                         capture_output=True, text=True, timeout=300, env=ENV)  # fmt: skip
    assert bad.returncode == 2 and "calibration.file" in bad.stderr
    assert not again.exists()
    rep = _ok("replay", str(rec), "-o", str(again), "--json",
              "--set", f"calibration.file={moved}")  # fmt: skip
    r = json.loads(rep.stdout)
    assert r["replay"].startswith("2 of 2 frames reproduce"), r["replay"]
    assert len(list(open_recording(again).frames({DISPARITY}))) == 2
