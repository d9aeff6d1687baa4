"""edge.log.schemas: every topic has a schema; protobuf schemas are self-contained."""

from __future__ import annotations

import json

import numpy as np
from google.protobuf import descriptor_pool, message_factory
from google.protobuf.descriptor_pb2 import FileDescriptorSet

from edge.log import codec, schemas


def test_every_topic_is_described_once() -> None:
    # /stereo/measurement: the live view's (edge.live.encode.MESSAGE_TOPICS) and the frame's
    described = set(schemas.FRAME_TOPICS) | set(schemas.JSON_TOPICS) | {schemas.TF}
    assert described | {schemas.MEASUREMENT} == set(schemas.TOPICS)
    for topic in schemas.JSON_TOPICS:
        spec = schemas.TOPICS[topic]
        assert (spec.schema_encoding, spec.message_encoding) == ("jsonschema", "json")
        doc = json.loads(spec.schema_data)
        assert doc["type"] == "object" and doc["title"] == spec.schema_name


def test_protobuf_schemas_are_file_descriptor_sets_with_dependencies() -> None:
    spec = schemas.TOPICS[schemas.POINTS]
    assert (spec.schema_name, spec.schema_encoding) == ("foxglove.PointCloud", "protobuf")
    fds = FileDescriptorSet.FromString(spec.schema_data)
    names = [f.name for f in fds.file]
    assert "google/protobuf/timestamp.proto" in names
    assert names[-1] == "foxglove/PointCloud.proto"  # dependencies come first


def test_embedded_schema_alone_decodes_a_message() -> None:
    # a fresh pool knows nothing but what the file carries (what a foreign reader does)
    spec = schemas.TOPICS[schemas.DISPARITY]
    pool = descriptor_pool.DescriptorPool()
    for fd in FileDescriptorSet.FromString(spec.schema_data).file:
        pool.Add(fd)
    cls = message_factory.GetMessageClass(pool.FindMessageTypeByName(spec.schema_name))
    disp = np.full((2, 3), 1.5, np.float32)
    msg = cls.FromString(codec.encode_raw_image(disp, 42, "stereo_left"))
    assert (msg.width, msg.height, msg.encoding, msg.timestamp.nanos) == (3, 2, "32FC1", 42)
    assert np.frombuffer(msg.data, "<f4").tolist() == [1.5] * 6


def test_compressed_image_variant_accepted_on_image_topics() -> None:
    assert schemas.ACCEPTED_SCHEMAS[schemas.LEFT_IMAGE] == {
        "foxglove.RawImage",
        "foxglove.CompressedImage",
    }
    assert schemas.ACCEPTED_SCHEMAS[schemas.DISPARITY] == {"foxglove.RawImage"}
