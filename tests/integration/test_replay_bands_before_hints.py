"""A recording made before hints, with depth bands, of which the vehicle recorded only some
frames: each frame's band is the one its recorded calibration names (edge.runtime.compute
``_band_of``, edge.frame ``FrameFeedback.resolve``), not the band the replay's own frames
before would choose, so every recorded frame replays bit for bit."""

from __future__ import annotations

import json
import threading
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

from edge.cli import main
from edge.core.config import Config, with_overrides
from edge.geometry.calibration import Band, CalibrationSet, band_edges, write_calibration
from edge.log.reader import open_recording
from edge.log.schemas import LEFT_IMAGE, STEREO_HINT
from edge.runtime.compose import build_runtime
from edge.runtime.sink import open_sink

H, W = 120, 160
DISTANCES = (0.5, 0.6, 0.7, 0.8, 0.9)


def _bands_of_their_own_focal(path: Path) -> None:
    """Bands whose rectified pinholes differ (each its own focal length), so a frame's
    calibration record names the band it was rectified with, and whose lenses differ (each
    its own radial distortion), so each band rectifies the raw pair differently."""
    T = np.array([-0.1, 0.0, 0.0])
    bands = []
    for i, (d, (lo, hi)) in enumerate(zip(DISTANCES, band_edges(DISTANCES), strict=True)):
        f = 0.9 * W * (1.0 + 0.02 * i)
        K = np.array([[f, 0, W / 2 - 0.5], [0, f, H / 2 - 0.5], [0, 0, 1]], np.float64)
        D = np.array([0.03 * i, 0.0, 0.0, 0.0, 0.0])
        R1, R2, P1, P2, Q, _, _ = cv2.stereoRectify(
            K, D, K, D, (W, H), np.eye(3), T.reshape(3, 1), alpha=0
        )
        bands.append(Band(d, lo, hi, K, D, K, D, np.eye(3), T, R1, R2, P1, P2, Q, 0.0, 1))
    write_calibration(path, CalibrationSet((W, H), tuple(bands)))


class BeforeHints:
    """The real MCAP sink writing only the frames in ``keep``, without their hints (as
    recordings were made before hints existed)."""

    def __init__(self, inner: Any, keep: set[int]) -> None:
        self.inner, self.keep = inner, keep

    def write_frame(self, slot: Any, *args: Any, **kw: Any) -> bool:
        if slot.seq not in self.keep:
            return False
        slot.hint = None  # the record thread holds the slot now
        return bool(self.inner.write_frame(slot, *args, **kw))

    def __getattr__(self, name: str) -> Any:  # write_json, poll, status, close
        return getattr(self.inner, name)


def test_a_subset_recorded_before_hints_replays_each_frame_in_its_recorded_band(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cal = tmp_path / "cal.toml"
    _bands_of_their_own_focal(cal)
    # a frame, then frames after the band moved at frame 2, which is not recorded (the sim's
    # bands here: 2, 1, 1, 2, 3, 4, ...: the target's range moves them)
    keep = {1, 3, 9}
    cfg = with_overrides(Config(), {
        "camera.width": W, "camera.height": H, "camera.sim.realtime": False,
        "stereo.cost": "census", "stereo.window": False, "stereo.max_disp": 48,
        "projector.port": "", "calibration.file": str(cal), "calibration.median_frames": 1,
    })  # fmt: skip
    bands: dict[int, int] = {}
    rt = build_runtime(cfg, sink=BeforeHints(open_sink(cfg, tmp_path / "old.mcap"), keep),
                       frames=10)  # fmt: skip
    rt.on_frame.append(lambda slot: bands.__setitem__(slot.seq, slot.stats["band"]))
    summary = rt.run(threading.Event())
    assert summary.frames_recorded == len(keep)
    src = open_recording(summary.files[0])
    counts = src.message_counts()
    assert STEREO_HINT not in counts and counts[LEFT_IMAGE] == len(keep)
    kept = [bands[s] for s in sorted(keep)]
    # the band moved after frame 2, which is not in the file: a replay's own selector, fed
    # frame 1 only, would rectify frame 3 with frame 2's band
    assert bands[3] != bands[2] == bands[1], bands
    code = main(["replay", str(summary.files[0]), "-o", str(tmp_path / "out.mcap"), "--quiet",
                 "--json"])  # fmt: skip
    out = capsys.readouterr()
    assert code == 0, out.err
    s = json.loads(out.out)
    n = len(keep)
    assert s["replay_counts"] == {"identical": n, "different": 0, "no_recorded": 0}, s
    assert not s["faults"], s["faults"]
    new = list(open_recording(s["files"][0]).frames())
    assert [f.hint["depth_band"] for f in new if f.hint] == kept
    for x, y in zip(src.frames(), new, strict=True):  # the points too: each band's pinhole
        assert x.stamp_ns == y.stamp_ns and x.points is not None and y.points is not None
        assert np.array_equal(x.points.view(np.uint8), y.points.view(np.uint8)), x.stamp_ns
