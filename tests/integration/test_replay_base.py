"""A recording made by an earlier commit replays bit for bit on this code.

``tests/data/base_2155c7b.mcap`` was recorded at commit 2155c7b (before issue 27's
refactor) with the default config on a small frame, the sim's non-realtime source:

    auv-edge run --frames 3 --quiet --set camera.width=160 --set camera.height=120 \\
        --set camera.sim.realtime=false --set stereo.max_disp=32 -o tests/data/base_2155c7b.mcap

(the default pipeline: CNN features fused with census, the segmenter, the target window,
``stereo.levels = 0`` choosing 2 levels here). Its replay must give the same disparity,
points and colours, frame by frame, and the replay's own hints must be the recorded ones.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from edge.cli import main
from edge.log.reader import open_recording

BASE = Path(__file__).resolve().parents[1] / "data" / "base_2155c7b.mcap"
FRAMES = 3


def test_a_recording_of_the_base_commit_replays_bit_for_bit(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out.mcap"
    code = main(["replay", str(BASE), "-o", str(out), "--quiet", "--json"])
    res = capsys.readouterr()
    assert code == 0, res.err
    s = json.loads(res.out)
    assert s["replay_counts"] == {"identical": FRAMES, "different": 0, "no_recorded": 0}
    assert not s["faults"], s["faults"]
    old, new = open_recording(BASE), open_recording(Path(s["files"][0]))
    a, b = list(old.frames()), list(new.frames())
    assert len(a) == len(b) == FRAMES
    for x, y in zip(a, b, strict=True):
        assert x.seq == y.seq
        for name in ("left", "right", "disparity", "points", "colours"):
            u, v = getattr(x, name), getattr(y, name)
            assert u is not None and v is not None, name
            assert u.dtype == v.dtype and u.shape == v.shape, name
            assert np.array_equal(u.view(np.uint8), v.view(np.uint8)), (name, x.seq)
        assert x.hint is not None and x.hint == y.hint, x.seq
