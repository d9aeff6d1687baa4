"""Issue 28 end to end: fish of known length rendered by the simulated rig, the default
config's pipeline (the disparity over the whole frame, as ``auv-edge measure --rematch``),
the real U-Net's seeds, and edge.measure: the length within bounds (with slack on a few
targets), the cut and the oblique frames flagged and left out of the target's value, and
``auv-edge measure --rematch`` on a real MCAP recording writing a CSV that parses."""

from __future__ import annotations

import csv
import dataclasses
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from edge import cli
from edge.core.config import Config, RecorderConfig
from edge.infer import SessionConfig, load_model
from edge.infer.segment import Segmenter
from edge.log.recorder import Recorder
from edge.log.records import CalibrationRecord, FrameRecord
from edge.measure.frame import FLAG_EDGE, FLAG_OBLIQUE, MeasureCamera, measure_frame
from edge.measure.track import combine
from edge.runtime.compose import build_pipeline
from edge.sim.rig import SimRig
from edge.stereo.postprocess import to_grey_into

SIZE = (480, 640)
CFG = Config()


@pytest.fixture(scope="module")
def stages() -> Iterator[tuple[object, Segmenter]]:
    pipe = build_pipeline(dataclasses.replace(CFG.stereo, segment=False), SIZE)
    seg = Segmenter(load_model(CFG.stereo.seg_model), SIZE, SessionConfig(threads=2))
    yield pipe, seg


def _grey(img: np.ndarray) -> np.ndarray:
    if img.ndim == 2:
        return img
    out = np.empty(img.shape[:2], np.uint8)
    to_grey_into(np.ascontiguousarray(img), out)
    return out


def _measure(stages, rig: SimRig, frames) -> list[tuple[int, object]]:
    pipe, seg = stages
    h, w = SIZE
    cam = MeasureCamera(rig.focal_px, (w - 1) / 2, (h - 1) / 2, rig.baseline_m)
    out = []
    for i in frames:
        fr = rig.frame(i)
        disp = pipe.process(fr.left, fr.right)
        found = measure_frame(disp, seg(_grey(fr.left)), cam, CFG.measure)
        if found:
            out.append((i, found[0]))
    return out


@pytest.mark.parametrize(("seed", "range_m", "length_m"), [(1002, 0.75, 0.30), (1005, 0.95, 0.40)])
def test_length_of_a_fish_of_known_size(stages, seed: int, range_m: float, length_m: float) -> None:
    rig = SimRig(SIZE, seed=seed, bubbles=False, depth_range_m=(range_m - 0.05, range_m + 0.05),
                 target_length_m=length_m)  # fmt: skip
    got = _measure(stages, rig, range(10, 22, 2))
    used = [(i, m) for i, m in got if m.ok]
    assert len(used) >= 3, [m.flags for _, m in got]
    est = combine([m.length_m for _, m in used], [m.sigma_length_m for _, m in used])
    truth = float(np.mean([rig.true_length_m(i) for i, _ in used]))
    assert est.value == pytest.approx(truth, rel=0.04)  # the bench's 2 %, with slack
    assert est.lo < est.value < est.hi < est.lo + 0.25 * truth  # an interval, not a shrug
    for _, m in used:
        assert m.range_m == pytest.approx(range_m, abs=0.12)


def test_a_cut_target_and_an_oblique_one_are_flagged_and_left_out(stages) -> None:
    # frames 0-6 of this seed: the fish at the left, its left end out of the right view
    rig = SimRig(SIZE, seed=1002, bubbles=False, depth_range_m=(0.7, 0.8), target_length_m=0.3)
    cut = _measure(stages, rig, (0, 2))
    assert cut and all(FLAG_EDGE in m.flags for _, m in cut)
    steep = SimRig(SIZE, seed=1002, bubbles=False, depth_range_m=(0.7, 0.8),
                   target_length_m=0.3, target_tilt_deg=55.0)  # fmt: skip
    obl = _measure(stages, steep, (12, 14))
    assert obl and all(FLAG_OBLIQUE in m.flags for _, m in obl)
    assert all(m.oblique_deg > CFG.measure.max_oblique_deg for _, m in obl)
    # one target over all those frames and two good ones: only the good ones count
    good = [m for _, m in _measure(stages, rig, (12, 14)) if m.ok]
    assert good
    frames = [m for _, m in cut + obl] + good
    ok = [m for m in frames if m.ok]
    assert len(ok) == len(good)
    est = combine([m.length_m for m in ok], [m.sigma_length_m for m in ok])
    assert est.value == pytest.approx(np.mean([m.length_m for m in good]), rel=0.02)


def test_measure_rematch_on_a_recording(tmp_path: Path) -> None:
    rig = SimRig(SIZE, seed=1005, bubbles=False, depth_range_m=(0.9, 1.0), target_length_m=0.4)
    h, w = SIZE
    k = np.array([[rig.focal_px, 0, (w - 1) / 2], [0, rig.focal_px, (h - 1) / 2], [0, 0, 1]])
    cal = CalibrationRecord(K=k, width=w, height=h, baseline_m=rig.baseline_m)
    frames = (10, 12, 14, 16)
    with Recorder(RecorderConfig(min_free_mb=0, fsync="off"), tmp_path / "rec", "rig",
                  lambda: 0) as rec:  # fmt: skip
        for seq, i in enumerate(frames):
            fr = rig.frame(i)  # no disparity recorded: --rematch computes it
            rec.write_frame(FrameRecord(seq, (i + 1) * 500_000_000, fr.left, fr.right,
                                        calibration=cal))  # fmt: skip
    out = tmp_path / "m.csv"
    assert cli.main(["measure", str(rec.files[0]), "-o", str(out), "--rematch", "--quiet"]) == 0
    with open(out, newline="") as f:
        rows = list(csv.DictReader(f))
    used = [r for r in rows if r["used"] == "1"]
    assert len(used) >= 2
    for r in used:
        truth = rig.true_length_m(frames[int(r["seq"])])
        assert float(r["length_m"]) == pytest.approx(truth, rel=0.05)
    assert (tmp_path / "m-targets.csv").read_text().startswith("target_id,")
