"""Issue 28, the measurement in the runtime: ``auv-edge run`` on the simulated rig with
``measure.live = true`` records /stereo/measurement; Foxglove's TypeScript MCAP reader
(@mcap/core, protobufjs from the embedded schema) decodes it, and its lines and texts are what
Python computes from the recording (the recorded disparity, the segmenter's mask of the
recorded left image, edge.measure); ``auv-edge measure`` on it gives the same lengths.

Needs node and ``npm ci --prefix tests/integration/mcap_ts``; skipped with a reason otherwise.
"""

from __future__ import annotations

import csv
import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from edge.cli import main
from edge.core.config import Config
from edge.log import schemas

TS_DIR = Path(__file__).with_name("mcap_ts")
N_FRAMES = 4


@pytest.fixture
def node() -> str:
    exe = shutil.which("node")
    if exe is None:
        pytest.skip("node is not installed")
    if not (TS_DIR / "node_modules" / "@mcap" / "core").is_dir():
        pytest.skip("run `npm ci --prefix tests/integration/mcap_ts` first")
    return exe


def _python_measurements(
    path: Path,
) -> list[tuple[int, list[tuple[str, np.ndarray, float]]]]:
    """Per frame (stamp, [(label, ends (2, 3), length)]) from the recording, as auv-edge measure
    computes them: the recorded disparity, the U-Net on the recorded left image, the
    recorded calibration's pinhole."""
    from edge.infer import SessionConfig, load_model
    from edge.infer.segment import Segmenter
    from edge.log.reader import open_recording
    from edge.measure.frame import MeasureCamera, measure_frame
    from edge.measure.scene import label

    cfg = Config()
    rec = open_recording(path)
    out = []
    seg = None
    topics = {schemas.LEFT_IMAGE, schemas.DISPARITY, schemas.LEFT_CALIBRATION}
    for fr in rec.frames(topics):
        assert fr.left is not None and fr.disparity is not None and fr.calibration is not None
        grey = np.ascontiguousarray(fr.left)
        if seg is None:
            seg = Segmenter(load_model(cfg.stereo.seg_model), grey.shape, SessionConfig(threads=2))
        k = fr.calibration.K
        cam = MeasureCamera(float(k[0, 0]), float(k[0, 2]), float(k[1, 2]),
                            float(fr.calibration.baseline_m))  # fmt: skip
        disp = np.ascontiguousarray(fr.disparity, np.float32)
        found = measure_frame(disp, seg(grey), cam, cfg.measure)
        out.append(
            (fr.stamp_ns, [(label(m, i), m.ends_m, m.length_m) for i, m in enumerate(found, 1)])
        )
    return out


def test_a_live_measurement_decodes_in_foxglove_reader(
    tmp_path: Path, node: str, capsys: pytest.CaptureFixture[str]
) -> None:
    args = ["run", "--frames", str(N_FRAMES), "-o", str(tmp_path / "rig.mcap"), "--quiet",
            "--json"]  # fmt: skip
    for kv in ("camera.sim.realtime=false", 'projector.port=""', "camera.sim.bubbles=false",
               "measure.live=true"):  # fmt: skip
        args += ["--set", kv]
    assert main(args) == 0
    (path,) = json.loads(capsys.readouterr().out)["files"]
    res = subprocess.run(
        [node, str(TS_DIR / "verify.mjs"), path, "--keep", schemas.MEASUREMENT],
        capture_output=True, timeout=120, check=False, cwd=TS_DIR,
    )  # fmt: skip
    assert res.returncode == 0, res.stdout.decode()[-2000:] + res.stderr.decode()[-2000:]
    out = json.loads(res.stdout)
    assert out["errors"] == [] and out["decoded"] == out["messages"]
    assert out["messages"][schemas.MEASUREMENT] == N_FRAMES
    (ch,) = [c for c in out["channels"] if c["topic"] == schemas.MEASUREMENT]
    assert ch["schema"] == "foxglove.SceneUpdate" and ch["messageEncoding"] == "protobuf"
    decoded = out[f"all:{schemas.MEASUREMENT}"]
    want = _python_measurements(Path(path))
    assert len(decoded) == len(want) == N_FRAMES
    n_targets = 0
    for msg, (stamp, targets) in zip(decoded, want, strict=True):
        assert int(msg["logTime"]) == stamp
        ents = msg["message"].get("entities", [])
        assert len(ents) == len(targets)
        for i, (ent, (text, ends, _)) in enumerate(zip(ents, targets, strict=True), 1):
            n_targets += 1
            assert ent["id"] == f"target-{i}" and ent["frame_id"] == schemas.LEFT_FRAME_ID
            t = ent["timestamp"]
            assert int(t.get("seconds", 0)) * 10**9 + int(t.get("nanos", 0)) == stamp
            (line,) = ent["lines"]
            got = np.array([[p.get(a, 0.0) for a in "xyz"] for p in line["points"]])
            np.testing.assert_allclose(got, ends, rtol=1e-12, atol=1e-15)
            (txt,) = ent["texts"]
            assert txt["text"] == text
            mid = txt["pose"]["position"]
            np.testing.assert_allclose([mid.get(a, 0.0) for a in "xyz"], ends.mean(axis=0),
                                       rtol=1e-12, atol=1e-15)  # fmt: skip
    assert n_targets >= N_FRAMES - 1  # the rig's fish, in (nearly) every frame
    # auv-edge measure on the recording: the same lengths (it recomputes from the recorded
    # disparity, which the live step measured)
    assert main(["measure", path, "-o", str(tmp_path / "m.csv"), "--quiet"]) == 0
    with open(tmp_path / "m.csv", newline="", encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    lengths = [float(r["length_m"]) for r in rows]
    computed = [ln for _, targets in want for _, _, ln in targets]
    assert len(lengths) == len(computed)
    np.testing.assert_allclose(lengths, computed, rtol=0, atol=5e-6)  # the CSV's 5 decimals
    # a replay of the live recording computes the same frames: the disparity and the scene
    # bit for bit (the grown search and the measurement are pure given the frame and hint)
    again = tmp_path / "again.mcap"
    assert main(["replay", path, "-o", str(again), "--quiet", "--json"]) == 0
    capsys.readouterr()
    from edge.log.reader import open_recording

    recorded, replayed = open_recording(Path(path)), open_recording(again)
    topics = (schemas.DISPARITY, schemas.MEASUREMENT)
    a = [(t, bytes(m.data)) for t, _, m in recorded.messages(topics)]
    b = [(t, bytes(m.data)) for t, _, m in replayed.messages(topics)]
    assert len(a) == 2 * N_FRAMES and a == b
