"""edge.log.codec: arrays <-> foxglove protobuf bytes, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest
from foxglove_schemas_protobuf.PointCloud_pb2 import PointCloud
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage

from edge.log import codec
from edge.log.records import CalibrationRecord


def test_raw_image_equals_protobuf_built_message() -> None:
    img = np.arange(12, dtype=np.uint8).reshape(3, 4)
    ours = RawImage()
    ours.ParseFromString(codec.encode_raw_image(img, 1_500_000_007, "cam"))
    ref = RawImage(
        timestamp=codec.stamp(1_500_000_007), frame_id="cam", width=4, height=3,
        encoding="mono8", step=4, data=img.tobytes(),
    )  # fmt: skip
    assert ours == ref
    assert codec.stamp_ns(ours.timestamp) == 1_500_000_007


@pytest.mark.parametrize(
    ("shape", "dtype", "enc"),
    [((5, 7), np.uint8, "mono8"), ((5, 7, 3), np.uint8, "rgb8"), ((5, 7), np.float32, "32FC1")],
)
def test_raw_image_round_trip_bit_exact(shape: tuple[int, ...], dtype: type, enc: str) -> None:
    rng = np.random.default_rng(1)
    img: np.ndarray = (rng.random(shape) * 200).astype(dtype)
    if dtype is np.float32:
        img[0, 0] = np.nan
        img[1, 1] = -0.0
    data = codec.encode_raw_image(img, 3, "f")
    back, t = codec.decode_image("foxglove.RawImage", data)
    assert t == 3
    assert back.shape == img.shape and back.dtype == img.dtype
    assert back.tobytes() == img.tobytes()  # NaN payload and -0.0 included
    assert codec.image_encoding(img) == enc


def test_non_contiguous_input_is_packed() -> None:
    img = np.arange(100, dtype=np.uint8).reshape(10, 10)[:, ::2]
    back, _ = codec.decode_image("foxglove.RawImage", codec.encode_raw_image(img, 0, "f"))
    np.testing.assert_array_equal(back, img)


def test_png_round_trip_lossless() -> None:
    pytest.importorskip("cv2")
    img = np.random.default_rng(2).integers(0, 256, (9, 11, 3), dtype=np.uint8)
    back, t = codec.decode_image("foxglove.CompressedImage", codec.encode_png_image(img, 9, "f"))
    assert t == 9
    np.testing.assert_array_equal(back, img)


def test_bad_images_raise_value_error() -> None:
    with pytest.raises(ValueError, match="cannot record"):
        codec.encode_raw_image(np.zeros((4, 4), np.int16), 0, "f")
    with pytest.raises(ValueError, match="cannot record"):
        codec.encode_raw_image(np.zeros((4, 4, 4), np.uint8), 0, "f")


def test_live_encodings_round_trip_16uc1_and_jpeg() -> None:
    d16 = np.arange(12, dtype=np.uint16).reshape(3, 4) * 1000  # 1/16 px disparities
    back, t = codec.decode_image("foxglove.RawImage", codec.encode_raw_image(d16, 5, "f"))
    assert t == 5 and back.dtype == np.dtype("<u2")
    np.testing.assert_array_equal(back, d16)
    img = np.zeros((16, 16, 3), np.uint8)
    img[:, :, 0] = 200  # red, RGB in and out
    back, _ = codec.decode_image(
        "foxglove.CompressedImage", codec.encode_jpeg_image(img, 1, "f", 90)
    )
    assert back.shape == (16, 16, 3) and abs(int(back[8, 8, 0]) - 200) < 8 and back[8, 8, 2] < 10
    with pytest.raises(ValueError, match="jpeg"):
        codec.encode_jpeg_image(np.zeros((4, 4), np.float32), 0, "f")  # type: ignore[arg-type]


def test_decode_rejects_garbage_and_inconsistent_sizes() -> None:
    with pytest.raises(codec.CodecError):
        codec.decode_image("foxglove.RawImage", b"\xff\xff\xff\xff")
    lying = RawImage(width=4, height=4, encoding="mono8", step=4, data=b"\0" * 3)
    with pytest.raises(codec.CodecError, match="do not match"):
        codec.decode_image("foxglove.RawImage", lying.SerializeToString())
    with pytest.raises(codec.CodecError, match="unsupported encoding"):
        codec.decode_image("foxglove.RawImage", RawImage(encoding="yuv422").SerializeToString())


def test_points_round_trip_and_layout() -> None:
    rng = np.random.default_rng(3)
    pts = rng.normal(size=(20, 3)).astype(np.float32)
    cols = rng.integers(0, 256, (20, 3), dtype=np.uint8)
    packer = codec.PointPacker()
    data = packer.encode(pts, cols, 5, "stereo_left")
    msg = PointCloud()
    msg.ParseFromString(data)
    assert msg.point_stride == 16 and len(msg.data) == 20 * 16
    assert [f.name for f in msg.fields] == ["x", "y", "z", "red", "green", "blue", "alpha"]
    # hand check of point 0: x at offset 0, red (= colours[..., 0], RGB input) at offset 12
    assert np.frombuffer(msg.data[0:4], "<f4")[0] == pts[0, 0]
    assert msg.data[12:15] == bytes(cols[0])
    p2, c2, t = codec.decode_points(data)
    assert t == 5
    np.testing.assert_array_equal(p2, pts)
    assert c2 is not None
    np.testing.assert_array_equal(c2, cols)


def test_point_packer_reuses_its_buffer() -> None:
    packer = codec.PointPacker()
    big = np.zeros((100, 3), np.float32)
    packer.encode(big, None, 0, "f")
    buf = packer._buf
    packer.encode(big[:10], None, 0, "f")
    assert packer._buf is buf  # a smaller cloud does not allocate a new buffer
    p, c, _ = codec.decode_points(packer.encode(big[:10], None, 0, "f"))
    assert p.shape == (10, 3) and c is not None and (c == 255).all()


def test_points_bad_shapes() -> None:
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        codec.PointPacker().encode(np.zeros((4, 2), np.float32), None, 0, "f")
    with pytest.raises(ValueError, match="colours"):
        codec.PointPacker().encode(np.zeros((4, 3), np.float32), np.zeros((3, 3), np.uint8), 0, "f")


def test_calibration_round_trip_keeps_baseline() -> None:
    K = np.array([[400.0, 0, 320], [0, 401.0, 240], [0, 0, 1]])
    cal = CalibrationRecord(K=K, width=640, height=480, baseline_m=0.08)
    left = codec.decode_calibration(codec.encode_calibration(cal, 0, right=False))
    right = codec.decode_calibration(codec.encode_calibration(cal, 0, right=True))
    assert left.P[3] == 0.0 and right.P[3] == pytest.approx(-400.0 * 0.08)
    back = codec.calibration_record(left, right)
    np.testing.assert_array_equal(back.K, K)
    assert (back.width, back.height) == (640, 480)
    assert back.baseline_m == pytest.approx(0.08)


def test_calibration_record_validates() -> None:
    with pytest.raises(ValueError, match="3x3"):
        CalibrationRecord(K=np.eye(2), width=1, height=1, baseline_m=1.0)
    with pytest.raises(ValueError, match="baseline"):
        CalibrationRecord(K=np.eye(3), width=1, height=1, baseline_m=0.0)
