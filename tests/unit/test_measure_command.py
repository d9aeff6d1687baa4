"""``auv-edge measure``: a real MCAP recording of the simulated rig in, the two CSVs out."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from edge import cli
from edge.core.config import RecorderConfig
from edge.log.recorder import Recorder
from edge.log.records import CalibrationRecord, FrameRecord
from edge.measure.table import FRAME_COLUMNS, TARGET_COLUMNS
from edge.sim.rig import SimRig

LENGTH_M = 0.3
FRAMES = (10, 12, 14, 16, 18, 20)


class _Clock:
    def __call__(self) -> int:
        return 0


def _rig() -> SimRig:
    return SimRig((480, 640), seed=1002, bubbles=False, depth_range_m=(0.7, 0.8),
                  target_length_m=LENGTH_M)  # fmt: skip


def _record(folder: Path, disparity: bool = True) -> Path:
    rig = _rig()
    h, w = rig.size
    k = np.array([[rig.focal_px, 0, (w - 1) / 2], [0, rig.focal_px, (h - 1) / 2], [0, 0, 1]])
    cal = CalibrationRecord(K=k, width=w, height=h, baseline_m=rig.baseline_m)
    cfg = RecorderConfig(min_free_mb=0, fsync="off")
    with Recorder(cfg, folder, "rig", _Clock()) as rec:
        for seq, i in enumerate(FRAMES):
            fr = rig.frame(i)
            disp = fr.disparity.astype(np.float32) if disparity else None  # the rig's own
            rec.write_frame(FrameRecord(seq, (i + 1) * 500_000_000, fr.left, fr.right, disp,
                                        calibration=cal))  # fmt: skip
    return rec.files[0]


@pytest.fixture(autouse=True)
def _register(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr("edge.cli.COMMAND_MODULES", ("edge.commands.measure",))


def test_measure_writes_the_csvs(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = _record(tmp_path / "rec")
    out = tmp_path / "out" / "m.csv"
    assert cli.main(["measure", str(path), "-o", str(out)]) == 0
    captured = capsys.readouterr()
    assert "no target mask is recorded; recomputing it with the segmenter" in captured.err
    with open(out, newline="") as f:
        reader = csv.DictReader(f)
        assert tuple(reader.fieldnames or ()) == FRAME_COLUMNS
        rows = list(reader)
    assert rows, "no frame measured"
    used = [r for r in rows if r["used"] == "1"]
    assert len(used) >= 3
    rig = _rig()
    truth = {seq: rig.true_length_m(i) for seq, i in enumerate(FRAMES)}
    errs = [float(r["length_m"]) / truth[int(r["seq"])] - 1 for r in used]
    assert float(np.median(np.abs(errs))) < 0.05
    for r in rows:  # every field parses; a flagged row names its flags
        float(r["sigma_length_m"]), float(r["range_m"]), float(r["azimuth_deg"])
        assert (r["used"] == "1") == (r["flags"] == "")
    with open(tmp_path / "out" / "m-targets.csv", newline="") as f:
        reader = csv.DictReader(f)
        assert tuple(reader.fieldnames or ()) == TARGET_COLUMNS
        targets = list(reader)
    best = max(targets, key=lambda t: int(t["n_used"]))
    mean_truth = float(
        np.mean([truth[int(r["seq"])] for r in used if r["target_id"] == best["target_id"]])
    )
    assert float(best["length_m"]) == pytest.approx(mean_truth, rel=0.05)
    assert float(best["length_lo95_m"]) < float(best["length_m"]) < float(best["length_hi95_m"])
    assert f"wrote {out}" in captured.out


def test_measure_without_disparity_says_so(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = _record(tmp_path / "rec", disparity=False)
    assert cli.main(["measure", str(path), "-o", str(tmp_path / "m.csv")]) == 2
    err = capsys.readouterr().err
    assert "cannot measure" in err and "/stereo/disparity" in err
    assert not (tmp_path / "m.csv").exists()
