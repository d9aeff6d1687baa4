"""`auv-edge run` end to end on the sim rig: records every frame, replays bit for bit,
survives a stalled camera, stops cleanly on SIGTERM, and refuses bad input clearly."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from edge.camera import FrameInfo, PinholeRig, SourceDefaults, grey_to_colour
from edge.camera.sim_worker import shm_name_prefix
from edge.cli import main
from edge.core.config import Config, with_overrides
from edge.log.reader import open_recording
from edge.log.schemas import DISPARITY, HEALTH, LEFT_IMAGE

REPO = Path(__file__).resolve().parents[2]
BASE = {
    "camera.width": "160", "camera.height": "120", "stereo.max_disp": "48",
    "camera.sim.realtime": "false", "stereo.cost": "census", "stereo.segment": "false",
}  # fmt: skip


def _small(**over: str) -> list[str]:
    """--set arguments of a small, fast, deterministic run (``over``: key__sub=value)."""
    sets = dict(BASE)
    sets.update({k.replace("__", "."): v for k, v in over.items()})
    return [x for k, v in sets.items() for x in ("--set", f"{k}={v}")] + ["--quiet", "--json"]


SMALL = _small()


def _run(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, dict, str]:
    code = main(args)
    out = capsys.readouterr()
    try:
        summary = json.loads(out.out)
    except ValueError:
        summary = {}
    return code, summary, out.err


def _disparities(path: str | Path) -> list[np.ndarray]:
    rec = open_recording(path)
    return [np.array(f.disparity) for f in rec.frames({DISPARITY})]


def test_run_then_replay_bit_for_bit(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, s, err = _run(["run", "--frames", "5", "-o", str(tmp_path / "run.mcap"), *SMALL], capsys)
    assert code == 0, err
    assert s["frames_processed"] == 5 and s["frames_recorded"] == 5
    assert s["dropped_capture"] == 0
    (first,) = s["files"]
    assert first == str(tmp_path / "run.mcap")  # -o names the file exactly
    rec = open_recording(first)
    assert rec.indexed
    counts = rec.message_counts()
    assert counts[LEFT_IMAGE] == 5 and counts[DISPARITY] == 5 and counts[HEALTH] >= 1
    assert rec.config is not None and rec.config["stereo"]["max_disp"] == 48
    d0 = _disparities(first)
    assert all(np.isfinite(d).mean() > 0.3 for d in d0)

    code, s2, err = _run(
        ["replay", first, "-o", str(tmp_path / "again.mcap"), "--quiet", "--json"], capsys
    )
    assert code == 0, err
    assert s2["replay_counts"] == {"identical": 5, "different": 0, "no_recorded": 0}
    d1 = _disparities(s2["files"][0])
    assert len(d1) == 5
    for a, b in zip(d0, d1, strict=True):
        assert np.array_equal(a.view(np.uint32), b.view(np.uint32))

    # an override changes the result, and the replay says so
    code, s3, _ = _run(
        [
            "replay",
            first,
            "-o",
            str(tmp_path / "p4.mcap"),
            "--set",
            "stereo.paths=4",
            "--quiet",
            "--json",
        ],
        capsys,
    )
    assert code == 0 and s3["replay_counts"]["different"] >= 1
    assert "stereo.paths" in s3["replay"]


def test_cnn_segment_replay_bit_for_bit(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    args = _small(stereo__cost="cnn", stereo__segment="true")
    code, s, err = _run(["run", "--frames", "3", "-o", str(tmp_path / "cnn.mcap"), *args], capsys)
    assert code == 0, err
    assert s["latency_ms"]["features"] > 0 and s["latency_ms"]["segment"] > 0
    code, s2, err = _run(
        ["replay", s["files"][0], "-o", str(tmp_path / "r.mcap"), "--quiet", "--json"], capsys
    )
    assert code == 0, err
    assert s2["replay_counts"]["identical"] == 3


class StallingSource(SourceDefaults):
    """Delivers ``n`` frames, then nothing (a camera whose cable came loose)."""

    name = "stalling"
    live = True
    stall_s = 0.5

    def __init__(self, n: int, size: tuple[int, int] = (120, 160)) -> None:
        self.n, self.size, self.i = n, size, 0
        self.calibration = PinholeRig.default(size)
        rng = np.random.default_rng(1)
        self.img = rng.integers(0, 255, size, dtype=np.uint8)

    def open(self) -> None:
        pass

    def read(
        self,
        left: np.ndarray,
        right: np.ndarray,
        timeout_s: float,
        colour: np.ndarray | None = None,
    ) -> FrameInfo | None:
        if self.i >= self.n:
            time.sleep(timeout_s)
            return None
        time.sleep(0.25)  # a 4 fps camera
        left[...] = self.img
        right[...] = np.roll(self.img, -5, axis=1)
        grey_to_colour(left, colour)
        self.i += 1
        return FrameInfo(time.time_ns(), self.i - 1)

    def close(self) -> None:
        pass


def test_stalled_camera_is_a_fault_and_loses_nothing(tmp_path: Path) -> None:
    from edge.runtime.compose import build_runtime
    from edge.runtime.sink import open_sink

    cfg = with_overrides(
        Config(),
        {"stereo.cost": "census", "stereo.segment": False, "stereo.max_disp": 32,
         "camera.width": 160, "camera.height": 120, "runtime.health_period_s": 0.2},
    )  # fmt: skip
    sink = open_sink(cfg, tmp_path / "stall.mcap")
    rt = build_runtime(cfg, source=StallingSource(4), sink=sink)
    healths: list[dict] = []
    rt.on_health.append(healths.append)
    summary = rt.run(threading.Event(), duration_s=3.0)
    assert summary.frames_captured == 4
    assert summary.frames_recorded == summary.frames_processed == 4 - summary.dropped_capture
    assert summary.frames_recorded >= 2
    assert any("camera" in h["faults"] and "no frame" in h["faults"]["camera"] for h in healths)
    assert summary.faults == ["camera: no frame for over 0.5 s"]  # reported once
    rec = open_recording(summary.files[0])
    assert rec.indexed and rec.message_counts()[LEFT_IMAGE] == summary.frames_recorded


def test_bad_input_is_one_clear_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    typo = tmp_path / "typo.toml"
    typo.write_text("[stereo]\ncots = 'cnn'\n")
    assert main(["run", "--config", str(typo), "--frames", "1"]) == 2
    err = capsys.readouterr().err
    assert "stereo.cots" in err and "cost" in err

    junk = tmp_path / "junk.mcap"
    junk.write_bytes(os.urandom(5000))
    assert main(["replay", str(junk), "-o", str(tmp_path / "o.mcap")]) == 2
    err = capsys.readouterr().err
    assert "junk.mcap" in err and err.count("\n") == 1

    from mcap.writer import Writer

    foreign = tmp_path / "foreign.mcap"
    with open(foreign, "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("x", "jsonschema", b"{}")
        cid = w.register_channel("/other", "json", sid)
        w.add_message(cid, 1, b"{}", 1)
        w.finish()
    assert main(["replay", str(foreign), "-o", str(tmp_path / "o2.mcap")]) == 2
    err = capsys.readouterr().err
    assert "foreign.mcap" in err
    assert not list(tmp_path.glob("o*.mcap"))  # nothing half-written


def test_bad_model_after_the_sim_started_leaks_nothing(tmp_path: Path) -> None:
    """The sim's process and shared memory start before the models load: a missing model is
    still one line, and the renderer and its shared memory end with the run."""
    args = _small(stereo__cost="cnn", stereo__model="no_such_net")
    cmd = [sys.executable, "-m", "edge.cli", "run", "--frames", "1", "-o",
           str(tmp_path / "r.mcap"), *args]  # fmt: skip
    p = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 2, err
    assert "no_such_net.onnx" in err and err.strip().count("\n") == 0, err
    # its own segments (named after the run's process); other runs on the machine make theirs
    assert not list(Path("/dev/shm").glob(shm_name_prefix(p.pid) + "*"))


def _spawn_run(tmp_path: Path, *extra: str) -> subprocess.Popen[str]:
    args = _small(camera__sim__realtime="true", camera__fps="10")
    cmd = [sys.executable, "-m", "edge.cli", "run", "--duration", "60", "-o",
           str(tmp_path / "long.mcap"), *args, *extra]  # fmt: skip
    return subprocess.Popen(
        cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )


def _wait_for_frames(
    path_glob: Path, n_bytes: int, proc: subprocess.Popen[str], timeout: float
) -> None:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        files = list(path_glob.parent.glob(path_glob.name))
        if files and files[0].stat().st_size > n_bytes:
            return
        if proc.poll() is not None:
            raise AssertionError(f"run ended early: {proc.communicate()}")
        time.sleep(0.2)
    proc.kill()
    raise AssertionError("no recording appeared")


def test_sigterm_closes_the_file(tmp_path: Path) -> None:
    proc = _spawn_run(tmp_path)
    try:
        _wait_for_frames(tmp_path / "long*.mcap", 200_000, proc, 120)
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 0, err
    s = json.loads(out)
    rec = open_recording(s["files"][0])
    assert rec.indexed
    assert rec.message_counts()[LEFT_IMAGE] == s["frames_recorded"] >= 1


@pytest.mark.realtime
def test_kill9_loses_at_most_about_a_second(tmp_path: Path) -> None:
    from edge.log.recover import recover

    proc = _spawn_run(tmp_path)
    try:
        _wait_for_frames(tmp_path / "long*.mcap", 400_000, proc, 120)
        time.sleep(2.0)
        t_kill = time.time_ns()
        proc.kill()
        proc.wait(timeout=30)
    finally:
        proc.kill()
        proc.communicate()
    (path,) = tmp_path.glob("long*.mcap")
    with pytest.raises(Exception, match="recover"):
        open_recording(path)
    rec = open_recording(path, stream=True)
    stamps = [f.stamp_ns for f in rec.frames({LEFT_IMAGE})]
    assert stamps, "nothing readable after kill -9"
    # health stamps are wall-clock; the last health message tells how current the file was:
    # one health period and one chunk's age (chunk_flush_s) at most (1 s each, the defaults
    # the run uses), 3x for a run the scheduler held back just before the kill
    from edge.core.config import Config

    c = Config()
    bound_s = 3 * (c.runtime.health_period_s + c.recorder.chunk_flush_s)
    last_health = max(t for t, _ in rec.json(HEALTH))
    assert t_kill - last_health < bound_s * 1e9, (t_kill - last_health) / 1e9
    out = tmp_path / "fixed.mcap"
    recover(path, out)
    fixed = open_recording(out)
    assert fixed.indexed
    assert fixed.message_counts()[LEFT_IMAGE] == len(stamps)


def _ideal_calibration(path: Path, size: tuple[int, int], distances: tuple[float, ...]) -> None:
    """A calibration set whose bands are all the sim rig's ideal rectified pinhole."""
    import cv2

    from edge.geometry.calibration import Band, CalibrationSet, band_edges, write_calibration

    h, w = size
    f = 0.9 * w
    K = np.array([[f, 0, w / 2 - 0.5], [0, f, h / 2 - 0.5], [0, 0, 1]], np.float64)
    D = np.zeros(5)
    T = np.array([-0.1, 0.0, 0.0])
    R1, R2, P1, P2, Q, _, _ = cv2.stereoRectify(
        K, D, K, D, (w, h), np.eye(3), T.reshape(3, 1), alpha=0
    )
    edges = band_edges(distances)
    bands = tuple(
        Band(d, lo, hi, K, D, K, D, np.eye(3), T, R1, R2, P1, P2, Q, 0.0, 1)
        for d, (lo, hi) in zip(distances, edges, strict=True)
    )
    write_calibration(path, CalibrationSet((w, h), bands))


def test_band_follows_the_target_depth(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cal = tmp_path / "cal.toml"
    _ideal_calibration(cal, (120, 160), (0.5, 0.6, 0.7, 0.8, 0.9))
    args = _small(calibration__file=f'"{cal}"', calibration__median_frames="1")
    code, s, err = _run(["run", "--frames", "30", "-o", str(tmp_path / "b.mcap"), *args], capsys)
    assert code == 0, err
    assert s["latency_ms"]["rectify"] > 0
    rec = open_recording(s["files"][0])
    changes = [m for _, m in rec.json("/stereo/band")]
    assert changes, "the band never changed while the target swam 0.5-1.0 m"
    assert all(0 <= c["band"] < 5 for c in changes)
    healths = [m for _, m in rec.json(HEALTH)]
    assert all("band" in h for h in healths)


def test_unbindable_link_is_one_line_and_leaves_nothing_open(tmp_path: Path) -> None:
    """The link is started after the projector (the emulator's thread) and the recorder: a
    port that cannot be bound ends the run at once, with the file closed and no thread left."""
    import socket

    from mcap.reader import make_reader

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as busy:
        busy.bind(("127.0.0.1", 0))
        url = f"udpin:127.0.0.1:{busy.getsockname()[1]}"
        cmd = [sys.executable, "-m", "edge.cli", "run", "--frames", "2", "--mavlink", url,
               "-o", str(tmp_path / "r.mcap"), *SMALL]  # fmt: skip
        p = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=120)
    assert p.returncode == 2, p.stderr
    assert "in use" in p.stderr and p.stderr.strip().count("\n") == 0, p.stderr
    for path in tmp_path.glob("r*.mcap"):
        with open(path, "rb") as f:
            assert make_reader(f).get_summary() is not None, f"{path} left without its index"


def _cli(tmp_path: Path, threads: int, *args: str) -> dict:
    env = {**os.environ, "NUMBA_NUM_THREADS": str(threads)}
    cmd = [sys.executable, "-m", "edge.cli", *args]
    p = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    return json.loads(p.stdout)


def test_replay_on_a_machine_with_other_cores_is_bit_for_bit(tmp_path: Path) -> None:
    # the vehicle has 2 cores, the laptop that replays 1: the recording's /run/config
    # carries the SGM strips the run used (stereo.strips resolved), so the seams match
    rec = str(tmp_path / "vehicle.mcap")
    s = _cli(tmp_path, 2, "run", "--frames", "4", "-o", rec, *SMALL)
    assert open_recording(rec).config["stereo"]["strips"] == 2
    s2 = _cli(tmp_path, 1, "replay", rec, "-o", str(tmp_path / "laptop.mcap"), "--quiet", "--json")
    assert s["frames_recorded"] == 4
    assert s2["replay_counts"] == {"identical": 4, "different": 0, "no_recorded": 0}
    # and the strips do matter: the same replay cut for one worker differs
    s3 = _cli(tmp_path, 1, "replay", rec, "-o", str(tmp_path / "one.mcap"),
              "--set", "stereo.strips=1", "--quiet", "--json")  # fmt: skip
    assert s3["replay_counts"]["different"] >= 1
