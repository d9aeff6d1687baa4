"""edge.measure.scene: the /stereo/measurement SceneUpdate encodes and decodes back."""

from __future__ import annotations

import numpy as np
import pytest
from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

from edge.log.schemas import LEFT_FRAME_ID
from edge.measure.frame import FLAG_EDGE, FrameMeasurement
from edge.measure.scene import CHANNEL, label, measurement_scene


def meas(flags=()) -> FrameMeasurement:
    ends = np.array([[-0.15, 0.02, 0.9], [0.16, 0.01, 0.95]])
    return FrameMeasurement(
        length_m=0.3117, sigma_length_m=0.0042, height_m=0.08, sigma_height_m=0.002,
        range_m=0.93, sigma_range_m=0.002, azimuth_rad=0.0, elevation_rad=0.0,
        sigma_bearing_rad=0.001, oblique_deg=5.0, ends_m=ends, ends_px=np.zeros((2, 2)),
        centroid_m=ends.mean(0), n_points=5000, n_end=100, area_px=6000, flags=flags,
    )  # fmt: skip


def test_channel_name() -> None:
    assert CHANNEL == "/stereo/measurement"


def test_round_trip_through_protobuf() -> None:
    stamp = 1_700_000_123_456_789_000
    msg = measurement_scene(stamp, [(3, meas()), (4, meas((FLAG_EDGE,)))])
    back = SceneUpdate.FromString(msg.SerializeToString())
    assert len(back.entities) == 2
    e = back.entities[0]
    assert e.id == "target-3" and e.frame_id == LEFT_FRAME_ID
    assert e.timestamp.seconds * 10**9 + e.timestamp.nanos == stamp
    (line,) = e.lines
    assert line.type == LinePrimitive.Type.LINE_LIST
    pts = [(p.x, p.y, p.z) for p in line.points]
    assert pts == [pytest.approx(tuple(p)) for p in meas().ends_m]
    (text,) = e.texts
    assert text.text == "#3 0.312 m +- 0.004" and text.billboard
    assert text.pose.position.z == pytest.approx(0.925)
    flagged = back.entities[1]
    assert flagged.texts[0].text.endswith("(edge)")
    assert flagged.lines[0].color != line.color  # flagged frames drawn in another colour


def test_empty_frame_is_an_empty_update() -> None:
    assert len(measurement_scene(0, []).entities) == 0
    assert label(meas(), 1).startswith("#1 ")
