"""Pure codecs between arrays and foxglove protobuf message bytes (no I/O).

Large byte fields (image and point data) are appended to the serialized message by hand:
protobuf's wire format is a sequence of fields, so ``msg.SerializeToString()`` of the small
fields followed by ``tag, length, bytes`` of the data field is the same message as one built
with ``data=`` set, without an extra copy of the array. One copy remains: the array's buffer
into the returned ``bytes``.

Colour is RGB throughout, as in edge.formats.images: images (H, W, 3) are recorded as
``rgb8`` (a PNG holds the same pixels) and point colours are (N, 3) red, green, blue.
Recordings from before this convention hold ``bgr8`` images; they decode to RGB too.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.PackedElementField_pb2 import PackedElementField
from foxglove_schemas_protobuf.PointCloud_pb2 import PointCloud
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from google.protobuf.message import DecodeError
from google.protobuf.timestamp_pb2 import Timestamp
from numpy.typing import NDArray

from edge.log.records import CalibrationRecord, TransformRecord

_NS = 1_000_000_000
POINT_DTYPE = np.dtype(
    [("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("red", "u1"), ("green", "u1"), ("blue", "u1"),
     ("alpha", "u1")]
)  # fmt: skip
_F32 = PackedElementField.NumericType.FLOAT32
_U8 = PackedElementField.NumericType.UINT8
_POINT_FIELDS = [
    PackedElementField(name=n, offset=off, type=_F32 if n in "xyz" else _U8)
    for n, off in (("x", 0), ("y", 4), ("z", 8), ("red", 12), ("green", 13), ("blue", 14),
                   ("alpha", 15))
]  # fmt: skip
assert all(POINT_DTYPE.fields[f.name][1] == f.offset for f in _POINT_FIELDS)  # type: ignore[index]


class CodecError(ValueError):
    """Message bytes that do not decode to what the topic promises."""


def stamp(ns: int) -> Timestamp:
    """google.protobuf.Timestamp of a time in nanoseconds (>= 0)."""
    return Timestamp(seconds=ns // _NS, nanos=ns % _NS)


def stamp_ns(ts: Timestamp) -> int:
    return int(ts.seconds) * _NS + int(ts.nanos)


def _bytes_field(number: int, length: int) -> bytes:
    out = bytearray()
    v = (number << 3) | 2
    while True:  # two varints: tag, then length
        while v >= 0x80:
            out.append((v & 0x7F) | 0x80)
            v >>= 7
        out.append(v)
        if length < 0:
            return bytes(out)
        v, length = length, -1


def _with_data(head: bytes, number: int, data: NDArray[np.generic] | bytes) -> bytes:
    buf = memoryview(np.ascontiguousarray(data)).cast("B") if isinstance(data, np.ndarray) else data  # type: ignore[arg-type]
    return b"".join((head, _bytes_field(number, len(buf)), buf))


_RAW_DATA = RawImage.DESCRIPTOR.fields_by_name["data"].number
_PC_DATA = PointCloud.DESCRIPTOR.fields_by_name["data"].number
_CI_DATA = CompressedImage.DESCRIPTOR.fields_by_name["data"].number


def image_encoding(img: NDArray[np.generic]) -> str:
    """foxglove RawImage encoding of an array: mono8, rgb8, 16UC1 or 32FC1 (ValueError
    otherwise)."""
    if img.dtype == np.uint8 and img.ndim == 2:
        return "mono8"
    if img.dtype == np.uint16 and img.ndim == 2:
        return "16UC1"
    if img.dtype == np.uint8 and img.ndim == 3 and img.shape[2] == 3:
        return "rgb8"
    if img.dtype == np.float32 and img.ndim == 2:
        return "32FC1"
    raise ValueError(f"cannot record an image of dtype {img.dtype} and shape {img.shape}")


def encode_raw_image(img: NDArray[np.generic], stamp_ns_: int, frame_id: str) -> bytes:
    """foxglove.RawImage bytes of uint8 (H, W) / (H, W, 3) RGB, uint16 (H, W) or float32
    (H, W) (little endian)."""
    enc = image_encoding(img)
    h, w = img.shape[:2]
    if img.dtype.byteorder == ">":
        img = img.astype(img.dtype.newbyteorder("<"))
    head = RawImage(
        timestamp=stamp(stamp_ns_), frame_id=frame_id, width=w, height=h, encoding=enc,
        step=w * img.itemsize * (img.shape[2] if img.ndim == 3 else 1),
    ).SerializeToString()  # fmt: skip
    return _with_data(head, _RAW_DATA, img)


def encode_png_image(img: NDArray[np.uint8], stamp_ns_: int, frame_id: str) -> bytes:
    """foxglove.CompressedImage bytes (format png) of uint8 (H, W) or (H, W, 3) RGB; lossless."""
    import cv2  # only here: the raw path needs no OpenCV

    image_encoding(img)
    if img.dtype != np.uint8:
        raise ValueError(f"png images must be uint8, got {img.dtype}")
    # OpenCV writes BGR
    arr = cv2.cvtColor(np.ascontiguousarray(img), cv2.COLOR_RGB2BGR) if img.ndim == 3 else img
    ok, png = cv2.imencode(".png", arr, [cv2.IMWRITE_PNG_COMPRESSION, 1])
    if not ok:
        raise ValueError("OpenCV could not encode the image as PNG")
    head = CompressedImage(
        timestamp=stamp(stamp_ns_), frame_id=frame_id, format="png"
    ).SerializeToString()
    return _with_data(head, _CI_DATA, png)


def encode_jpeg_image(
    img: NDArray[np.uint8], stamp_ns_: int, frame_id: str, quality: int = 70
) -> bytes:
    """foxglove.CompressedImage bytes (format jpeg, ``quality`` 1-100) of uint8 (H, W) or
    (H, W, 3) RGB; lossy, for the live view's bandwidth (recordings stay raw or PNG)."""
    import cv2

    if img.dtype != np.uint8 or image_encoding(img) not in ("mono8", "rgb8"):
        raise ValueError(f"jpeg images must be uint8 (H, W) or (H, W, 3), got {img.dtype}")
    arr = cv2.cvtColor(np.ascontiguousarray(img), cv2.COLOR_RGB2BGR) if img.ndim == 3 else img
    ok, jpg = cv2.imencode(".jpg", arr, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise ValueError("OpenCV could not encode the image as JPEG")
    head = CompressedImage(
        timestamp=stamp(stamp_ns_), frame_id=frame_id, format="jpeg"
    ).SerializeToString()
    return _with_data(head, _CI_DATA, jpg)


def encode_calibration(cal: CalibrationRecord, stamp_ns_: int, right: bool) -> bytes:
    """foxglove.CameraCalibration of the rectified left (right=False) or right camera.

    The right camera's projection has P[3] = -fx * baseline_m (ROS/foxglove stereo convention).
    """
    K = np.asarray(cal.K, dtype=np.float64)
    tx = -K[0, 0] * cal.baseline_m if right else 0.0
    P = [K[0, 0], K[0, 1], K[0, 2], tx, K[1, 0], K[1, 1], K[1, 2], 0.0, 0.0, 0.0, 1.0, 0.0]
    msg = CameraCalibration(
        timestamp=stamp(stamp_ns_), frame_id=cal.right_frame_id if right else cal.frame_id,
        width=cal.width, height=cal.height, distortion_model="plumb_bob", D=[0.0] * 5,
        K=K.ravel().tolist(), R=[1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0], P=P,
    )  # fmt: skip
    return msg.SerializeToString()


def encode_transform(tf: TransformRecord, stamp_ns_: int) -> bytes:
    """foxglove.FrameTransform bytes (translation in metres, rotation quaternion x y z w)."""
    msg = FrameTransform(
        timestamp=stamp(stamp_ns_), parent_frame_id=tf.parent_frame_id,
        child_frame_id=tf.child_frame_id,
    )  # fmt: skip
    msg.translation.x, msg.translation.y, msg.translation.z = map(float, tf.translation_m)
    r = msg.rotation
    r.x, r.y, r.z, r.w = map(float, tf.rotation_xyzw)
    return msg.SerializeToString()


class PointPacker:
    """Packs float32 (N, 3) points and uint8 (N, 3) RGB colours into foxglove.PointCloud bytes.

    Layout per point (stride 16): x y z float32 metres, red green blue alpha uint8. The packing
    buffer is kept and reused; it grows only when a larger cloud arrives (so it reaches the
    largest N once and stays there).
    """

    def __init__(self) -> None:
        self._buf = np.zeros(0, dtype=POINT_DTYPE)

    def encode(
        self,
        points: NDArray[np.float32],
        colours: NDArray[np.uint8] | None,
        stamp_ns_: int,
        frame_id: str,
    ) -> bytes:
        pts = np.asarray(points)
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise ValueError(f"points must be (N, 3), got shape {pts.shape}")
        n = pts.shape[0]
        if colours is not None and np.shape(colours) != (n, 3):
            raise ValueError(f"colours must be ({n}, 3) uint8, got shape {np.shape(colours)}")
        if self._buf.shape[0] < n:
            self._buf = np.zeros(n, dtype=POINT_DTYPE)
        b = self._buf[:n]
        b["x"], b["y"], b["z"] = pts[:, 0], pts[:, 1], pts[:, 2]
        if colours is None:
            b["red"] = b["green"] = b["blue"] = 255
        else:
            b["red"], b["green"], b["blue"] = colours[:, 0], colours[:, 1], colours[:, 2]
        b["alpha"] = 255
        head = PointCloud(
            timestamp=stamp(stamp_ns_), frame_id=frame_id, point_stride=POINT_DTYPE.itemsize,
            fields=_POINT_FIELDS,
        )  # fmt: skip
        head.pose.orientation.w = 1.0
        return _with_data(head.SerializeToString(), _PC_DATA, b)


# --- decoding ----------------------------------------------------------------------------
_RAW_DTYPES: dict[str, tuple[np.dtype[Any], int]] = {
    "mono8": (np.dtype(np.uint8), 1),
    "rgb8": (np.dtype(np.uint8), 3),
    "bgr8": (np.dtype(np.uint8), 3),  # recordings from before rgb8: flipped to RGB on decoding
    "16UC1": (np.dtype("<u2"), 1),
    "32FC1": (np.dtype("<f4"), 1),
}


def _parse(cls: Any, data: bytes, what: str) -> Any:
    msg = cls()
    try:
        msg.ParseFromString(data)
    except DecodeError as exc:
        raise CodecError(f"{what}: not a valid {cls.DESCRIPTOR.full_name}: {exc}") from exc
    return msg


def decode_image(schema_name: str, data: bytes) -> tuple[NDArray[np.generic], int]:
    """(image, stamp_ns) of a foxglove.RawImage (mono8, rgb8, bgr8, 16UC1, 32FC1) or
    CompressedImage (png, jpeg); a colour image is (H, W, 3) RGB."""
    if schema_name == "foxglove.CompressedImage":
        import cv2

        ci = _parse(CompressedImage, data, "image")
        arr = np.frombuffer(ci.data, dtype=np.uint8)
        img = cv2.imdecode(arr, cv2.IMREAD_UNCHANGED) if arr.size else None
        if img is None:
            raise CodecError(f"image: cannot decode {ci.format!r} data of {arr.size} bytes")
        if img.ndim == 3:  # OpenCV reads BGR(A)
            code = cv2.COLOR_BGRA2RGB if img.shape[2] == 4 else cv2.COLOR_BGR2RGB
            img = cv2.cvtColor(img, code)
        return img, stamp_ns(ci.timestamp)
    msg = _parse(RawImage, data, "image")
    if msg.encoding not in _RAW_DTYPES:
        raise CodecError(f"image: unsupported encoding {msg.encoding!r}")
    dtype, ch = _RAW_DTYPES[msg.encoding]
    itemsize = dtype.itemsize
    h, w = msg.height, msg.width
    if msg.step != w * ch * itemsize or len(msg.data) != h * msg.step:
        raise CodecError(
            f"image: {len(msg.data)} bytes do not match {w}x{h} {msg.encoding} step {msg.step}"
        )
    img = np.frombuffer(msg.data, dtype=dtype).reshape((h, w, ch) if ch > 1 else (h, w))
    if msg.encoding == "bgr8":
        img = img[:, :, ::-1]  # a view: RGB without a copy
    return img, stamp_ns(msg.timestamp)


def decode_transform(data: bytes) -> tuple[TransformRecord, int]:
    """(transform, stamp_ns) of a foxglove.FrameTransform (the inverse of encode_transform)."""
    msg = _parse(FrameTransform, data, "transform")
    t, r = msg.translation, msg.rotation
    tf = TransformRecord(
        msg.parent_frame_id, msg.child_frame_id, (t.x, t.y, t.z), (r.x, r.y, r.z, r.w)
    )
    return tf, stamp_ns(msg.timestamp)


def decode_calibration(data: bytes) -> CameraCalibration:
    """The foxglove.CameraCalibration message (K, P, width, height, frame_id)."""
    msg = _parse(CameraCalibration, data, "calibration")
    if len(msg.K) != 9 or len(msg.P) != 12:
        raise CodecError(f"calibration: K has {len(msg.K)} and P {len(msg.P)} values (9, 12)")
    return msg


def calibration_record(left: CameraCalibration, right: CameraCalibration) -> CalibrationRecord:
    """Rebuild a CalibrationRecord from the left and right foxglove calibrations."""
    K = np.array(left.K, dtype=np.float64).reshape(3, 3)
    fx = right.P[0]
    if fx == 0 or right.P[3] == 0:
        raise CodecError("calibration: right projection has no baseline (P[3] == 0)")
    return CalibrationRecord(
        K=K, width=left.width, height=left.height, baseline_m=-right.P[3] / fx,
        frame_id=left.frame_id, right_frame_id=right.frame_id,
    )  # fmt: skip


def decode_points(data: bytes) -> tuple[NDArray[np.float32], NDArray[np.uint8] | None, int]:
    """(points float32 (N, 3) m, colours uint8 (N, 3) RGB or None, stamp_ns) of a PointCloud."""
    msg = _parse(PointCloud, data, "points")
    fields = {f.name: f for f in msg.fields}
    stride = msg.point_stride
    if not all(n in fields and fields[n].type == _F32 for n in "xyz") or stride <= 0:
        raise CodecError("points: the cloud has no float32 x, y, z fields")
    if len(msg.data) % stride:
        raise CodecError(f"points: {len(msg.data)} bytes are not a multiple of stride {stride}")
    raw = np.frombuffer(msg.data, dtype=np.uint8).reshape(-1, stride)
    n = raw.shape[0]
    pts = np.empty((n, 3), dtype=np.float32)
    for i, name in enumerate("xyz"):
        off = fields[name].offset
        pts[:, i] = raw[:, off : off + 4].copy().view("<f4")[:, 0]
    cols: NDArray[np.uint8] | None = None
    if all(c in fields and fields[c].type == _U8 for c in ("red", "green", "blue")):
        cols = np.stack([raw[:, fields[c].offset] for c in ("red", "green", "blue")], axis=1)
    return pts, cols, stamp_ns(msg.timestamp)
