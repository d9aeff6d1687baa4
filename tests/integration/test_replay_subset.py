"""Any subset of a recording replays bit for bit: each frame carries its hint (what it took
from the frames before it: the target window's band), so frames the vehicle computed but did
not record (a photo now and then, a recording switched on late) change nothing. A recording
made before hints replays as it always did, from the frames before."""

from __future__ import annotations

import json
import threading
from pathlib import Path
from typing import Any

import pytest

from edge.cli import main
from edge.core.config import Config, with_overrides
from edge.log.reader import open_recording
from edge.log.schemas import LEFT_IMAGE, STEREO_HINT
from edge.runtime.compose import build_runtime
from edge.runtime.sink import open_sink

# the default path (segmentation, the target window) on a small frame, census for speed
SMALL = {
    "camera.width": 160, "camera.height": 120, "camera.sim.realtime": False,
    "stereo.cost": "census", "stereo.max_disp": 32, "projector.port": "",
}  # fmt: skip


class Only:
    """The real MCAP sink writing only the frames whose seq is in ``keep`` (as a vehicle
    records only its photos); ``hints=False`` records them as before hints existed."""

    def __init__(self, inner: Any, keep: set[int] | None, hints: bool = True) -> None:
        self.inner, self.keep, self.hints = inner, keep, hints

    def write_frame(self, slot: Any, *args: Any, **kw: Any) -> bool:
        if self.keep is not None and slot.seq not in self.keep:
            return False
        if not self.hints:
            slot.hint = None  # the record thread holds the slot now
        return bool(self.inner.write_frame(slot, *args, **kw))

    def __getattr__(self, name: str) -> Any:  # write_json, poll, status, close
        return getattr(self.inner, name)


def _record(
    path: Path, frames: int, keep: set[int] | None, hints: bool = True, **over: Any
) -> Path:
    cfg = with_overrides(Config(), {**SMALL, **over})
    rt = build_runtime(cfg, sink=Only(open_sink(cfg, path), keep, hints), frames=frames)
    summary = rt.run(threading.Event())
    assert summary.frames_processed == frames
    assert summary.frames_recorded == (frames if keep is None else len(keep))
    return Path(summary.files[0])


def _replay(args: list[str], capsys: pytest.CaptureFixture[str]) -> dict[str, Any]:
    code = main(["replay", *args, "--quiet", "--json"])
    out = capsys.readouterr()
    assert code == 0, out.err
    return json.loads(out.out)  # type: ignore[no-any-return]


def test_frames_recorded_between_unrecorded_ones_replay_bit_for_bit(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    src = _record(tmp_path / "sub.mcap", 9, {3, 6, 8})
    hints = [f.hint for f in open_recording(src).frames({STEREO_HINT})]
    assert len(hints) == 3 and all(h is not None and h["target_band"] for h in hints)
    s = _replay([str(src), "-o", str(tmp_path / "out.mcap")], capsys)
    assert s["replay_counts"] == {"identical": 3, "different": 0, "no_recorded": 0}
    assert not s["faults"], s["faults"]
    # the replay records the same hints: a replay of the replay reproduces it too
    assert [f.hint for f in open_recording(s["files"][0]).frames({STEREO_HINT})] == hints


def test_a_recording_without_hints_replays_from_the_frames_before(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    src = _record(tmp_path / "old.mcap", 5, None, hints=False)
    counts = open_recording(src).message_counts()
    assert STEREO_HINT not in counts and counts[LEFT_IMAGE] == 5
    s = _replay([str(src), "-o", str(tmp_path / "out.mcap")], capsys)
    assert s["replay_counts"] == {"identical": 5, "different": 0, "no_recorded": 0}
    assert open_recording(s["files"][0]).message_counts()[STEREO_HINT] == 5


def test_a_hint_that_does_not_fit_the_config_is_a_fault(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    src = _record(tmp_path / "sub.mcap", 6, {4, 5})
    hints = [f.hint for f in open_recording(src).frames({STEREO_HINT})]
    assert all(h is not None and h["target_band"][1] > 15 for h in hints), hints
    s = _replay([str(src), "-o", str(tmp_path / "out.mcap"), "--set", "stereo.max_disp=16"], capsys)
    assert s["frames_processed"] == 2 and s["replay_counts"]["identical"] == 0
    named = [f for f in s["faults"] if f.startswith("hint: ")]
    assert len(named) == 1 and named[0].startswith("hint: seq 4: hint target_band"), s["faults"]


def _bands_alike_but_for_distortion(path: Path, size: tuple[int, int], n: int) -> None:
    """A calibration set of ``n`` bands (0.5 m apart from 0.5 m) with one rectified pinhole
    (P1, P2: what a frame's calibration record holds) and each its own lens distortion, so
    each band rectifies the raw pair differently: only the band's number tells them apart."""
    import cv2
    import numpy as np

    from edge.geometry.calibration import Band, CalibrationSet, band_edges, write_calibration

    h, w = size
    f = 0.9 * w
    K = np.array([[f, 0, w / 2 - 0.5], [0, f, h / 2 - 0.5], [0, 0, 1]], np.float64)
    T = np.array([-0.1, 0.0, 0.0])
    R1, R2, P1, P2, Q, _, _ = cv2.stereoRectify(
        K, np.zeros(5), K, np.zeros(5), (w, h), np.eye(3), T.reshape(3, 1), alpha=0
    )
    distances = [0.5 + 0.1 * i for i in range(n)]
    bands = []
    for i, (d, (lo, hi)) in enumerate(zip(distances, band_edges(distances), strict=True)):
        D = np.array([0.03 * i, 0.0, 0.0, 0.0, 0.0])
        bands.append(Band(d, lo, hi, K, D, K, D, np.eye(3), T, R1, R2, P1, P2, Q, 0.0, 1))
    write_calibration(path, CalibrationSet((w, h), tuple(bands)))


def test_the_depth_band_of_each_frame_is_replayed_from_its_hint(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The depth band follows the target's median depth over the frames before; bands whose
    rectified pinholes are alike cannot be told apart by the recorded calibration, so the
    replay takes each frame's band from its hint."""
    cal = tmp_path / "cal.toml"
    _bands_alike_but_for_distortion(cal, (120, 160), 5)
    keep = {0, *range(2, 12, 3)}  # the first at the start band, the rest after it moved
    # no target window here: the depth band is the only feedback
    over = {"calibration.file": str(cal), "calibration.median_frames": 1, "stereo.segment": False}
    src = _record(tmp_path / "bands.mcap", 12, keep, **over)
    bands = [f.hint["depth_band"] for f in open_recording(src).frames({STEREO_HINT}) if f.hint]
    assert len(bands) == len(keep) and len(set(bands)) >= 2, bands  # the band moved
    s = _replay([str(src), "-o", str(tmp_path / "out.mcap")], capsys)
    n = len(keep)
    assert s["replay_counts"] == {"identical": n, "different": 0, "no_recorded": 0}
    again = [f.hint["depth_band"] for f in open_recording(s["files"][0]).frames({STEREO_HINT})
             if f.hint]  # fmt: skip
    assert again == bands


def test_a_kept_pipeline_starts_each_run_without_the_band_of_the_last() -> None:
    """A fleet worker keeps its pipeline from recording to recording: the target band the
    first run ended with must not reach the second's first frame."""
    from edge.runtime.compose import build_pipeline, open_source

    cfg = with_overrides(Config(), SMALL)
    src = open_source(cfg, 4)
    pipe = build_pipeline(cfg.stereo, src.size)
    build_runtime(cfg, source=src, frames=4, pipeline=pipe).run(threading.Event())
    src.close()
    assert pipe.band.band is not None  # the first run learnt a band
    second = open_source(cfg, 1)
    try:
        build_runtime(cfg, source=second, frames=1, pipeline=pipe)
        assert pipe.band.band is None  # as a new pipeline's
    finally:
        second.close()
