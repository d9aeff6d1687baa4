"""A recording opens, indexed, in Foxglove's TypeScript @mcap/core and every message decodes
with the schema embedded in the file (protobufjs from the FileDescriptorSet, JSON.parse).

Needs node and ``npm ci --prefix tests/integration/mcap_ts``; skipped with a reason otherwise.
"""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from edge.core.config import RecorderConfig
from edge.log import schemas
from edge.log.recorder import Recorder
from edge.log.records import CalibrationRecord, FrameRecord, TransformRecord

TS_DIR = Path(__file__).with_name("mcap_ts")
N_FRAMES = 4
CLOCK_OFFSET_NS = -1_766_000_000_123_456_789  # autopilot boot minus Unix ns: beyond 2**53
H, W = 48, 64


def _write(directory: Path, image_encoding: str) -> Path:
    rng = np.random.default_rng(0)
    cal = CalibrationRecord(np.array([[80.0, 0, 32], [0, 80, 24], [0, 0, 1]]), W, H, 0.1)
    cfg = RecorderConfig(image_encoding=image_encoding, min_free_mb=0, chunk_mb=0.02, fsync="off")
    with Recorder(cfg, directory, "ts") as rec:
        rec.write_json(schemas.RUN_CONFIG, 1, {"stereo": {"max_disp": 64}})
        for i in range(N_FRAMES):
            t = 10**9 + i * 10**8
            left = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
            disp = rng.random((H, W), dtype=np.float32)
            disp[0, :] = np.nan
            pts = rng.normal(size=(30, 3)).astype(np.float32)
            cols = rng.integers(0, 256, (30, 3), dtype=np.uint8)
            tf = (TransformRecord("base_link", "stereo_left", (0.2, 0.0, 0.1)),)
            rec.write_frame(FrameRecord(i, t, left, left, disp, pts, cols, cal, tf))
            health = {"fps": 10.0, "latency_ms": {"sgm": 50.0}, "recording": False,
                      "faults": {"autopilot": "no heartbeat from autopilot 1 since ..."},
                      "recording_reason": "surfaced: depth 0.20 m < 0.5 m"}  # fmt: skip
            rec.write_json(schemas.HEALTH, t, health)
            rec.write_json(schemas.VEHICLE_STATE, t, {"depth_m": 12.5, "heading_rad": np.pi,
                           "roll_rad": np.nan, "clock_offset_ns": CLOCK_OFFSET_NS})  # fmt: skip
    return rec.files[0]


@pytest.fixture
def node() -> str:
    exe = shutil.which("node")
    if exe is None:
        pytest.skip("node is not installed")
    if not (TS_DIR / "node_modules" / "@mcap" / "core").is_dir():
        pytest.skip("run `npm ci --prefix tests/integration/mcap_ts` first")
    return exe


@pytest.mark.parametrize("image_encoding", ["raw", "png"])
def test_typescript_reader_decodes_every_message(
    tmp_path: Path, node: str, image_encoding: str
) -> None:
    path = _write(tmp_path, image_encoding)
    res = subprocess.run(
        [node, str(TS_DIR / "verify.mjs"), str(path)],
        capture_output=True, timeout=120, check=False, cwd=TS_DIR,
    )  # fmt: skip
    assert res.returncode == 0, res.stdout.decode()[-2000:] + res.stderr.decode()[-2000:]
    out = json.loads(res.stdout)
    assert out["indexed"] is True and out["errors"] == []
    assert out["chunks"] >= 2
    per_frame = [schemas.LEFT_IMAGE, schemas.RIGHT_IMAGE, schemas.LEFT_CALIBRATION,
                 schemas.RIGHT_CALIBRATION, schemas.DISPARITY, schemas.POINTS, schemas.TF,
                 schemas.HEALTH, schemas.VEHICLE_STATE]  # fmt: skip
    expected = {t: N_FRAMES for t in per_frame} | {schemas.RUN_CONFIG: 1}
    assert out["messages"] == expected
    assert out["decoded"] == expected
    assert out["statisticsMessageCount"] == sum(expected.values())
    names = {s["name"] for s in out["schemas"]}
    image = "foxglove.CompressedImage" if image_encoding == "png" else "foxglove.RawImage"
    assert {image, "foxglove.RawImage", "foxglove.PointCloud", "foxglove.CameraCalibration",
            "foxglove.FrameTransform"} <= names  # fmt: skip
    enc = {s["name"]: s["encoding"] for s in out["schemas"]}
    assert enc["foxglove.PointCloud"] == "protobuf" and enc["auv_edge.Health"] == "jsonschema"
    # the decoded content is what was written
    disp = out[f"first:{schemas.DISPARITY}"]
    assert (disp["width"], disp["height"], disp["encoding"]) == (W, H, "32FC1")
    assert disp["data"] == {"bytes": W * H * 4}
    cal = out[f"first:{schemas.RIGHT_CALIBRATION}"]
    assert cal["P"][3] == pytest.approx(-80.0 * 0.1)
    pc = out[f"first:{schemas.POINTS}"]
    assert pc["point_stride"] == 16 and pc["data"] == {"bytes": 30 * 16}
    state = out[f"first:{schemas.VEHICLE_STATE}"]
    assert state["heading_rad"] == pytest.approx(np.pi) and state["roll_rad"] is None
    # JavaScript's numbers are doubles: the offset decodes to within 256 ns (2**-53 of it)
    assert abs(state["clock_offset_ns"] - CLOCK_OFFSET_NS) <= 256
    health = out[f"first:{schemas.HEALTH}"]
    assert health["faults"]["autopilot"].startswith("no heartbeat")
    assert out[f"first:{schemas.TF}"]["translation"]["x"] == pytest.approx(0.2)
    if image_encoding == "raw":
        assert (
            out[f"first:{schemas.LEFT_IMAGE}"]["encoding"] == "rgb8"
        )  # colour is RGB throughout edge.log
    else:
        assert out[f"first:{schemas.LEFT_IMAGE}"]["format"] == "png"


def test_typescript_reader_rejects_a_truncated_file(tmp_path: Path, node: str) -> None:
    path = _write(tmp_path, "raw")
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    res = subprocess.run(
        [node, str(TS_DIR / "verify.mjs"), str(cut)],
        capture_output=True, timeout=120, check=False, cwd=TS_DIR,
    )  # fmt: skip
    assert res.returncode == 1
    out = json.loads(res.stdout)
    assert out["indexed"] is False and out["errors"][0].startswith("open:")


def test_typescript_reader_opens_a_recovered_file(tmp_path: Path, node: str) -> None:
    from edge.log.reader import open_recording
    from edge.log.recover import recover

    path = _write(tmp_path, "raw")
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 3 // 4])
    rep = recover(cut, tmp_path / "fixed.mcap")
    res = subprocess.run(
        [node, str(TS_DIR / "verify.mjs"), str(tmp_path / "fixed.mcap")],
        capture_output=True, timeout=120, check=False, cwd=TS_DIR,
    )  # fmt: skip
    assert res.returncode == 0, res.stdout.decode()[-2000:]
    out = json.loads(res.stdout)
    assert out["indexed"] is True and sum(out["decoded"].values()) == rep.messages > 0
    assert out["messages"] == open_recording(cut, stream=True).message_counts()


def test_typescript_reader_opens_a_run_recording(
    tmp_path: Path, node: str, capsys: pytest.CaptureFixture[str]
) -> None:
    """What `make demo` writes (`auv-edge run`, default pipeline: sim, U-Net, CNN cost), at a
    small size so the test stays short."""
    from edge.cli import main

    args = ["run", "--frames", "3", "-o", str(tmp_path / "demo.mcap"), "--quiet", "--json"]
    for kv in ("camera.width=160", "camera.height=120", "stereo.max_disp=48",
               "camera.sim.realtime=false"):  # fmt: skip
        args += ["--set", kv]
    assert main(args) == 0
    (path,) = json.loads(capsys.readouterr().out)["files"]
    res = subprocess.run(
        [node, str(TS_DIR / "verify.mjs"), path],
        capture_output=True, timeout=120, check=False, cwd=TS_DIR,
    )  # fmt: skip
    assert res.returncode == 0, res.stdout.decode()[-2000:] + res.stderr.decode()[-2000:]
    out = json.loads(res.stdout)
    assert out["indexed"] is True and out["errors"] == []
    assert out["decoded"] == out["messages"]
    for topic in (schemas.LEFT_IMAGE, schemas.DISPARITY, schemas.POINTS, schemas.LEFT_CALIBRATION):
        assert out["messages"][topic] == 3
    assert out["messages"][schemas.HEALTH] >= 1 and out["messages"][schemas.RUN_CONFIG] == 1
    assert out["messages"][schemas.PROJECTOR_STATUS] >= 1  # the sim rig's projector emulator
    assert schemas.MEASUREMENT not in out["messages"]  # measure.live off: not recorded
    names = {s["name"] for s in out["schemas"]}
    assert {"foxglove.RawImage", "foxglove.PointCloud", "foxglove.CameraCalibration",
            "foxglove.FrameTransform"} <= names  # fmt: skip
    assert out[f"first:{schemas.LEFT_IMAGE}"]["encoding"] == "mono8"
