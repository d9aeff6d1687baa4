"""/stereo/left/image_restored: written with a frame's restored image, read back as it was."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from fakeclock import FakeClock
from log_fixtures import FrameFactory

from edge.core.config import RecorderConfig
from edge.log import schemas
from edge.log.reader import open_recording
from edge.log.recorder import Recorder


@pytest.mark.parametrize("colour", [False, True])
def test_restored_image_round_trip(tmp_path: Path, make_frame: FrameFactory, colour: bool) -> None:
    f = make_frame(0, 10**8, colour=colour)
    restored = (255 - f.left).astype(np.uint8)
    plain = make_frame(1, 2 * 10**8, colour=colour)
    with Recorder(RecorderConfig(min_free_mb=0, fsync="off"), tmp_path, "r", FakeClock()) as rec:
        rec.write_frame(dataclasses.replace(f, restored=restored))
        rec.write_frame(plain)
    recording = open_recording(rec.files[0])
    assert recording.schema_names()[schemas.LEFT_RESTORED] == "foxglove.RawImage"
    assert recording.message_counts()[schemas.LEFT_RESTORED] == 1
    a, b = recording.frames()
    assert a.restored is not None
    np.testing.assert_array_equal(a.restored, restored)
    assert b.restored is None


def test_restored_of_another_shape_is_refused(tmp_path: Path, make_frame: FrameFactory) -> None:
    f = make_frame(0, 10**8)
    bad = dataclasses.replace(f, restored=np.zeros((4, 4), np.uint8))
    with Recorder(RecorderConfig(min_free_mb=0, fsync="off"), tmp_path, "r", FakeClock()) as rec:
        with pytest.raises(ValueError, match="restored must be uint8"):
            rec.write_frame(bad)
