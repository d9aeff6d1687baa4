"""The StereoSource protocol is the whole contract: every source class carries every member
the runtime reads (issue 27 item 4), with its defined default, and the runtime never probes a
source with getattr / hasattr."""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

from edge.camera import PinholeRig, SourceDefaults, StereoSource
from edge.camera.mcap_source import McapSource
from edge.camera.sources import FilesSource, OpenCVSource, SimSource
from edge.core.config import Config, RecorderConfig
from edge.log.recorder import Recorder
from edge.log.records import CalibrationRecord, FrameRecord

SIZE = (48, 64)
EDGE = Path(__file__).resolve().parents[3] / "edge"
K = np.array([[50.0, 0.0, 31.5], [0.0, 50.0, 23.5], [0.0, 0.0, 1.0]])


def _files(tmp: Path) -> FilesSource:
    img = np.random.default_rng(0).integers(0, 256, SIZE, dtype=np.uint8)
    for side in ("left", "right"):
        (tmp / side).mkdir()
        cv2.imwrite(str(tmp / side / "000.png"), img)
    return FilesSource(tmp)


def _recording(tmp: Path) -> McapSource:
    h, w = SIZE
    img = np.random.default_rng(1).integers(0, 256, SIZE, dtype=np.uint8)
    disp = np.full(SIZE, 4.0, np.float32)
    cal = CalibrationRecord(K=K, width=w, height=h, baseline_m=0.12)
    frame = FrameRecord(7, 10**9, img, img, disp, np.zeros((0, 3), np.float32),
                        np.zeros((0, 3), np.uint8), cal, ())  # fmt: skip
    with Recorder(RecorderConfig(min_free_mb=0), tmp, "c") as rec:
        assert rec.write_frame(frame)
    return McapSource(rec.files[0])


def _opencv() -> OpenCVSource:
    o = Config().camera.opencv  # never opened: no device needed
    return OpenCVSource(o.left, o.right, SIZE, fps=2.0, pair_tolerance_ms=o.pair_tolerance_ms,
                        stall_s=o.timeout_s)  # fmt: skip


def _sources(tmp_path: Path) -> dict[type, Any]:
    (tmp_path / "files").mkdir()
    (tmp_path / "rec").mkdir()
    return {
        SimSource: SimSource(SIZE, process=False, realtime=True),
        FilesSource: _files(tmp_path / "files"),
        OpenCVSource: _opencv(),
        McapSource: _recording(tmp_path / "rec"),
    }


def test_every_source_class_satisfies_the_protocol(tmp_path: Path) -> None:
    srcs = _sources(tmp_path)
    # every source class of edge.camera is here: a new one has to be added (and checked)
    ours = {c for c in SourceDefaults.__subclasses__() if c.__module__.startswith("edge.")}
    assert ours == set(srcs)  # (the tests' own sources derive from it too)
    members = {"name": str, "live": bool, "size": tuple, "calibration": PinholeRig,
               "calibrated": bool, "stall_s": float, "unpaired": int}  # fmt: skip
    # the protocol's data members are exactly these (and the methods are callables)
    declared = set(StereoSource.__annotations__)
    assert declared == set(members)
    for cls, src in srcs.items():
        assert isinstance(src, StereoSource), cls
        for key, kind in members.items():
            assert isinstance(getattr(src, key), kind), (cls, key)
        counters = src.counters()
        assert isinstance(counters, dict) and all(type(v) is int for v in counters.values())


def test_the_defaults_and_what_each_source_knows_better(tmp_path: Path) -> None:
    srcs = _sources(tmp_path)
    sim, files, cam, rec = (srcs[c] for c in (SimSource, FilesSource, OpenCVSource, McapSource))
    opencv = Config().camera.opencv
    # calibration: the sim's pinhole is exact, a recording's is its recorded one
    assert (sim.calibrated, files.calibrated, cam.calibrated, rec.calibrated) == (
        True, False, False, True,
    )  # fmt: skip
    # stall: a live source's is camera.opencv.timeout_s; a source that is pulled never stalls
    assert sim.stall_s == cam.stall_s == opencv.timeout_s
    assert math.isinf(files.stall_s) and math.isinf(rec.stall_s)
    # device counters: only a live camera has one to lose
    assert cam.counters() == {"losses": 0, "reopens": 0}
    assert sim.counters() == files.counters() == rec.counters() == {}
    assert sim.unpaired == files.unpaired == rec.unpaired == cam.unpaired == 0
    # a recording knows each frame's calibration record once read; the others never do
    assert sim.recorded_calibration(0) is files.recorded_calibration(0) is None
    assert cam.recorded_calibration(0) is None
    assert rec.recorded_calibration(7) is None  # not read yet
    rec.open()
    left, right = np.zeros(SIZE, np.uint8), np.zeros(SIZE, np.uint8)
    info = rec.read(left, right, 1.0)
    assert info is not None and info.index == 7
    cal = rec.recorded_calibration(7)
    assert cal is not None and np.array_equal(cal.K, K) and cal.baseline_m == 0.12


PROBE = re.compile(r"\b(?:getattr|hasattr)\(\s*(?:self\.)?(?:_?source|src)\b")


@pytest.mark.parametrize("package", ["runtime", "commands", "pipeline.py", "fleet", "live"])
def test_the_runtime_reads_sources_by_the_protocol_never_by_probing(package: str) -> None:
    root = EDGE / package
    files = [root] if root.is_file() else sorted(root.rglob("*.py"))
    assert files
    probes = [f"{p.relative_to(EDGE)}:{n}: {line.strip()}"
              for p in files for n, line in enumerate(p.read_text().splitlines(), 1)
              if PROBE.search(line)]  # fmt: skip
    assert probes == []
