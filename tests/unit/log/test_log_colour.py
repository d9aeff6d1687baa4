"""Colour in recordings: a colour left image is rgb8 (RGB in, RGB out, through a real MCAP
file), a grey one stays mono8, point colours are red, green, blue, and recordings from
before rgb8 (bgr8) still read as RGB."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from fakeclock import FakeClock
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.PointCloud_pb2 import PointCloud
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from log_fixtures import FrameFactory

from edge.camera.mcap_source import McapSource
from edge.core.config import RecorderConfig
from edge.log import codec, schemas
from edge.log.reader import open_recording
from edge.log.recorder import Recorder
from edge.log.records import FrameRecord


def _colour_frame(make_frame: FrameFactory, seq: int) -> FrameRecord:
    """A grey frame whose left image is replaced by a colour one (a colour camera's)."""
    f = make_frame(seq, 10**9 * (seq + 1))
    rgb = np.random.default_rng(seq).integers(0, 256, (*f.left.shape, 3), dtype=np.uint8)
    return FrameRecord(
        f.seq, f.stamp_ns, rgb, f.right, f.disparity, f.points, f.colours, f.calibration, f.tf
    )


@pytest.mark.parametrize("encoding", ["raw", "png"])
def test_colour_left_round_trips_through_a_real_mcap_file(
    tmp_path: Path, make_frame: FrameFactory, clock: FakeClock, encoding: str
) -> None:
    frames = [_colour_frame(make_frame, 0), make_frame(1, 2 * 10**9)]  # colour, then mono
    cfg = RecorderConfig(min_free_mb=0, image_encoding=encoding)
    with Recorder(cfg, tmp_path, "c", clock=clock) as rec:
        for f in frames:
            assert rec.write_frame(f)
    (path,) = rec.files
    recording = open_recording(path)
    if encoding == "raw":
        encodings = []
        for topic, _, msg in recording.messages({schemas.LEFT_IMAGE, schemas.RIGHT_IMAGE}):
            m = RawImage()
            m.ParseFromString(msg.data)
            encodings.append((topic, m.encoding))
        assert encodings == [
            (schemas.LEFT_IMAGE, "rgb8"), (schemas.RIGHT_IMAGE, "mono8"),
            (schemas.LEFT_IMAGE, "mono8"), (schemas.RIGHT_IMAGE, "mono8"),
        ]  # fmt: skip
    back = list(recording.frames())
    for f, g in zip(frames, back, strict=True):
        assert g.left is not None and g.right is not None and g.colours is not None
        np.testing.assert_array_equal(g.left, f.left)  # RGB in, RGB out; grey stays grey
        np.testing.assert_array_equal(g.right, f.right)
        np.testing.assert_array_equal(g.colours, f.colours)
    # as a source: the recorded colour is the colour, its grey by the camera's cvtColor
    src = McapSource(path)
    src.open()
    h, w = src.size
    left, right = np.zeros((h, w), np.uint8), np.zeros((h, w), np.uint8)
    colour = np.zeros((h, w, 3), np.uint8)
    info = src.read(left, right, 1.0, colour=colour)
    assert info is not None and info.colour
    np.testing.assert_array_equal(colour, frames[0].left)
    bgr = np.ascontiguousarray(frames[0].left[:, :, ::-1])  # what the camera delivered
    np.testing.assert_array_equal(left, cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY))
    info = src.read(left, right, 1.0, colour=colour)
    assert info is not None and not info.colour
    np.testing.assert_array_equal(left, frames[1].left)
    assert all(np.array_equal(colour[:, :, c], frames[1].left) for c in range(3))
    src.close()


def test_png_holds_the_colours_as_any_viewer_sees_them() -> None:
    rgb = np.zeros((2, 3, 3), np.uint8)
    rgb[..., 0] = 255  # pure red
    ci = codec.encode_png_image(rgb, 0, "f")
    msg = CompressedImage()
    msg.ParseFromString(ci)
    bgr = cv2.imdecode(np.frombuffer(msg.data, np.uint8), cv2.IMREAD_COLOR)
    assert tuple(bgr[0, 0]) == (0, 0, 255)  # a standard PNG: red is red


def test_bgr8_of_older_recordings_decodes_to_rgb() -> None:
    bgr = np.arange(2 * 3 * 3, dtype=np.uint8).reshape(2, 3, 3)
    data = RawImage(
        width=3, height=2, encoding="bgr8", step=9, data=bgr.tobytes()
    ).SerializeToString()
    img, _ = codec.decode_image("foxglove.RawImage", data)
    np.testing.assert_array_equal(img, bgr[:, :, ::-1])


def test_point_colours_are_red_green_blue() -> None:
    pts = np.zeros((1, 3), np.float32)
    data = codec.PointPacker().encode(pts, np.array([[200, 100, 50]], np.uint8), 0, "f")
    msg = PointCloud()
    msg.ParseFromString(data)
    offsets = {f.name: f.offset for f in msg.fields}
    assert [msg.data[offsets[c]] for c in ("red", "green", "blue")] == [200, 100, 50]
