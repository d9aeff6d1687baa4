"""Topic names and their schemas: the one place a recording's layout is defined.

Every topic auv-edge records is a :class:`TopicSpec` in :data:`TOPICS`. Foxglove protobuf
topics embed their schema as a ``google.protobuf.FileDescriptorSet`` (schema encoding
``protobuf``, the file and all its dependencies, e.g. ``google/protobuf/timestamp.proto``) so
any MCAP reader can decode them without our code; JSON topics carry a JSON Schema (schema
encoding ``jsonschema``, message encoding ``json``).

A topic's type never changes: the Recorder registers each topic once per file from this table
and refuses topics that are not in it.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.PointCloud_pb2 import PointCloud
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from google.protobuf.descriptor import FileDescriptor
from google.protobuf.descriptor_pb2 import FileDescriptorSet

# --- topics -------------------------------------------------------------------------------
LEFT_IMAGE = "/stereo/left/image"
RIGHT_IMAGE = "/stereo/right/image"
LEFT_CALIBRATION = "/stereo/left/calibration"
# the right camera's calibration carries the baseline (P[3] = -fx * baseline_m, ROS convention)
RIGHT_CALIBRATION = "/stereo/right/calibration"
DISPARITY = "/stereo/disparity"
# the left image with the projected pattern and the bubbles removed ([texture] enabled)
LEFT_RESTORED = "/stereo/left/image_restored"
POINTS = "/stereo/points"
# what the frame's computation took from the frames before it (edge.pipeline.FrameHint), a
# JSON object recorded with the frame (its seq and stamp): a replay of any subset reproduces
STEREO_HINT = "/stereo/hint"
TF = "/tf"
VEHICLE_STATE = "/vehicle/state"
HEALTH = "/health"
PROJECTOR_STATUS = "/projector/status"
STEREO_BAND = "/stereo/band"
CAMERA_CAPTURE = "/camera/capture"
RUN_CONFIG = "/run/config"
# the target's measured axis and length (foxglove.SceneUpdate, edge.measure.scene), recorded
# with the frame only when the runtime measures (``measure.live``)
MEASUREMENT = "/stereo/measurement"

FRAME_TOPICS = (
    LEFT_IMAGE, RIGHT_IMAGE, LEFT_CALIBRATION, RIGHT_CALIBRATION, DISPARITY, POINTS, LEFT_RESTORED,
    STEREO_HINT, MEASUREMENT,
)  # fmt: skip
JSON_TOPICS = (VEHICLE_STATE, HEALTH, PROJECTOR_STATUS, STEREO_BAND, CAMERA_CAPTURE, RUN_CONFIG)

# frame ids (foxglove frame_id fields and /tf)
LEFT_FRAME_ID = "stereo_left"
RIGHT_FRAME_ID = "stereo_right"

# written into the MCAP header so a reader can tell our files from foreign ones
PROFILE = ""
LIBRARY = "auv-edge"


def file_descriptor_set(file: FileDescriptor) -> bytes:
    """Serialized FileDescriptorSet of ``file`` and all it imports, dependencies first."""
    fds = FileDescriptorSet()
    seen: set[str] = set()

    def add(fd: FileDescriptor) -> None:
        if fd.name in seen:
            return
        seen.add(fd.name)
        for dep in fd.dependencies:
            add(dep)
        fd.CopyToProto(fds.file.add())

    add(file)
    return fds.SerializeToString()


@dataclass(frozen=True, slots=True)
class TopicSpec:
    """How one topic is written: schema name, encodings and schema bytes."""

    topic: str
    schema_name: str
    schema_encoding: str  # "protobuf" | "jsonschema"
    message_encoding: str  # "protobuf" | "json"
    schema_data: bytes


def _proto(topic: str, cls: Any) -> TopicSpec:
    desc = cls.DESCRIPTOR
    return TopicSpec(topic, desc.full_name, "protobuf", "protobuf", file_descriptor_set(desc.file))


def _json(topic: str, title: str, schema: dict[str, Any]) -> TopicSpec:
    doc = {"$schema": "https://json-schema.org/draft/2020-12/schema", "title": title, **schema}
    return TopicSpec(topic, title, "jsonschema", "json", json.dumps(doc, sort_keys=True).encode())


_NUM = {"type": ["number", "null"]}

# /health: what the report plots. Every field is optional; units are in the names.
HEALTH_SCHEMA: dict[str, Any] = {
    "type": "object",
    "properties": {
        "fps": {**_NUM, "description": "frames per second computed over the last interval"},
        "latency_ms": {
            "type": "object",
            "description": "per stage latency in milliseconds, e.g. capture, rectify, sgm, record",
            "additionalProperties": _NUM,
        },
        "target_range_m": {**_NUM, "description": "median range to the target, metres"},
        "valid_ratio": {**_NUM, "description": "fraction of valid disparity pixels, 0..1"},
        "recorder": {
            "type": "object",
            "properties": {"state": {"type": "string"}, "reason": {"type": "string"}},
        },
        "faults": {
            "type": "object",
            "description": "the faults now, by name (camera, recorder, projector, link: the "
            "MAVLink transport is down, autopilot: its heartbeats stopped), each saying what, "
            "since when (UTC) and where; a fault that clears is gone from the next message",
            "additionalProperties": {"type": "string"},
        },
        "recording": {"type": "boolean", "description": "continuous recording on"},
        "recording_reason": {
            "type": "string",
            "description": "why recording last went on or off, with the limit and the value "
            "(e.g. 'depth 0.42 m above window 0.5 m')",
        },
        "link": {
            "type": "object",
            "description": "the vehicle link: open, link_ok, capture (why the capture policy "
            "records or not, now), outages (count), last_outage (what, since, back at)",
            "additionalProperties": True,
        },
    },
    "additionalProperties": True,
}

# /vehicle/state: the autopilot's telemetry at most 10 Hz. One clock: the recording's (Unix
# ns, every message's log time); clock_offset_ns maps the autopilot's time onto it.
VEHICLE_STATE_SCHEMA: dict[str, Any] = {
    "type": "object",
    "properties": {
        "autopilot_sysid": {"type": "integer", "description": "0 until one is heard"},
        "link_ok": {"type": "boolean", "description": "its heartbeat came in time"},
        "armed": {"type": "boolean"},
        "roll_rad": _NUM,
        "pitch_rad": _NUM,
        "yaw_rad": _NUM,
        "lat_deg": _NUM,
        "lon_deg": _NUM,
        "alt_m": {**_NUM, "description": "above mean sea level (negative under water)"},
        "depth_m": {**_NUM, "description": "metres below the surface"},
        "heading_deg": _NUM,
        "climb_m_s": _NUM,
        "water_temp_c": _NUM,
        "clock_offset_ns": {
            "type": ["integer", "null"],
            "description": "the autopilot's boot clock minus the recording's clock (Unix ns, "
            "the log time of every message): an autopilot time_boot_ms (or a DataFlash "
            "TimeUS) is the recording's stamp time_boot_ms * 1e6 - clock_offset_ns; from "
            "TIMESYNC (within half its round trip), else SYSTEM_TIME; null before either",
        },
    },
    "additionalProperties": True,
}

_OPEN_OBJECT: dict[str, Any] = {"type": "object", "additionalProperties": True}

# /stereo/hint (edge.pipeline.FrameHint.as_json): the frame's feedback from the frames before
HINT_SCHEMA: dict[str, Any] = {
    "type": "object",
    "properties": {
        "target_band": {
            "type": ["array", "null"],
            "items": {"type": "integer"},
            "minItems": 2,
            "maxItems": 2,
            "description": "disparities (px, inclusive) the target window was planned over; "
            "null: the full range",
        },
        "depth_band": {
            "type": ["integer", "null"],
            "description": "the calibration set's band the pair was rectified with; null: none",
        },
    },
    "additionalProperties": True,
}

TOPICS: dict[str, TopicSpec] = {
    s.topic: s
    for s in (
        _proto(LEFT_IMAGE, RawImage),
        _proto(RIGHT_IMAGE, RawImage),
        _proto(LEFT_CALIBRATION, CameraCalibration),
        _proto(RIGHT_CALIBRATION, CameraCalibration),
        _proto(DISPARITY, RawImage),
        _proto(LEFT_RESTORED, RawImage),
        _proto(POINTS, PointCloud),
        _proto(TF, FrameTransform),
        _proto(MEASUREMENT, SceneUpdate),
        _json(STEREO_HINT, "auv_edge.FrameHint", HINT_SCHEMA),
        _json(VEHICLE_STATE, "auv_edge.VehicleState", VEHICLE_STATE_SCHEMA),
        _json(HEALTH, "auv_edge.Health", HEALTH_SCHEMA),
        _json(PROJECTOR_STATUS, "auv_edge.ProjectorStatus", _OPEN_OBJECT),
        _json(STEREO_BAND, "auv_edge.StereoBand", _OPEN_OBJECT),
        _json(CAMERA_CAPTURE, "auv_edge.CameraCapture", _OPEN_OBJECT),
        _json(RUN_CONFIG, "auv_edge.RunConfig", _OPEN_OBJECT),
    )
}

# image topics switch to foxglove.CompressedImage (PNG) when RecorderConfig.image_encoding="png"
COMPRESSED_IMAGE_SPECS: dict[str, TopicSpec] = {
    t: _proto(t, CompressedImage) for t in (LEFT_IMAGE, RIGHT_IMAGE)
}

# the live view (edge.live) sends the disparity colour-mapped as a JPEG when [live] disparity =
# "colour"; a recording's disparity is always RawImage 32FC1
COMPRESSED_DISPARITY_SPEC = _proto(DISPARITY, CompressedImage)

# the schema names a topic may carry in a file we wrote
ACCEPTED_SCHEMAS: dict[str, frozenset[str]] = {
    t: frozenset(
        {s.schema_name} | ({"foxglove.CompressedImage"} if t in COMPRESSED_IMAGE_SPECS else set())
    )
    for t, s in TOPICS.items()
}
