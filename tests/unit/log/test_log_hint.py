"""/stereo/hint: a frame's hint is written with the frame (its seq and stamp) and read back
with it; a recording made before hints reads as frames without one."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
from fakeclock import FakeClock
from log_fixtures import FrameFactory

from edge.camera.mcap_source import McapSource
from edge.core.config import RecorderConfig
from edge.core.errors import FormatError
from edge.log import schemas
from edge.log.reader import open_recording
from edge.log.recorder import Recorder

CFG = RecorderConfig(min_free_mb=0, fsync="off")


def test_hint_round_trip_and_frames_without_one(tmp_path: Path, make_frame: FrameFactory) -> None:
    hint = {"target_band": [3, 17], "depth_band": 2}
    with Recorder(CFG, tmp_path, "r", FakeClock()) as rec:
        rec.write_frame(dataclasses.replace(make_frame(0, 10**8), hint=hint))
        rec.write_frame(make_frame(1, 2 * 10**8))  # as before hints: no /stereo/hint
        rec.write_frame(dataclasses.replace(make_frame(2, 3 * 10**8), hint={"target_band": None}))
    recording = open_recording(rec.files[0])
    assert recording.schema_names()[schemas.STEREO_HINT] == "auv_edge.FrameHint"
    assert recording.message_counts()[schemas.STEREO_HINT] == 2
    a, b, c = recording.frames()
    assert (a.seq, a.hint) == (0, hint)
    assert b.hint is None
    assert c.hint == {"target_band": None}
    # only what is asked is decoded; the source hands each frame's hint to the runtime
    assert all(f.hint is None for f in recording.frames({schemas.LEFT_IMAGE}))
    src = McapSource(rec.files[0])
    src.open()
    f0 = make_frame(0, 0)
    infos = [src.read(f0.left.copy(), f0.right.copy(), 1.0) for _ in range(3)]
    assert [i.hint if i else "none" for i in infos] == [hint, None, {"target_band": None}]


def test_a_hint_that_is_not_an_object_is_a_format_error(
    tmp_path: Path, make_frame: FrameFactory
) -> None:
    with Recorder(CFG, tmp_path, "r", FakeClock()) as rec:
        rec.write_frame(dataclasses.replace(make_frame(0, 10**8), hint=[1, 2]))  # type: ignore[arg-type]
    with pytest.raises(FormatError, match="/stereo/hint is not a JSON object"):
        list(open_recording(rec.files[0]).frames())
