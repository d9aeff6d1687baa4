"""A measurement as a Foxglove ``SceneUpdate`` for ``/stereo/measurement`` (the 3-D panel
draws it): per target, a line between the axis's end points and the length as text beside
it, in the left camera's frame. Pure: values in, a protobuf message out.
"""

from __future__ import annotations

from collections.abc import Iterable

from foxglove_schemas_protobuf.Color_pb2 import Color
from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive
from foxglove_schemas_protobuf.Point3_pb2 import Point3
from foxglove_schemas_protobuf.SceneEntity_pb2 import SceneEntity
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from foxglove_schemas_protobuf.TextPrimitive_pb2 import TextPrimitive
from google.protobuf.duration_pb2 import Duration
from google.protobuf.timestamp_pb2 import Timestamp

from edge.log.schemas import LEFT_FRAME_ID, MEASUREMENT
from edge.measure.frame import FrameMeasurement

CHANNEL = MEASUREMENT
_GOOD = Color(r=0.1, g=0.9, b=0.3, a=1.0)  # an unflagged frame: counted in the estimate
_FLAGGED = Color(r=1.0, g=0.6, b=0.1, a=1.0)  # flagged: shown, not averaged
LIFETIME_NS = 1_000_000_000  # an entity stays this long unless the next frame replaces it


def label(m: FrameMeasurement, target_id: int) -> str:
    """The text drawn beside the axis: ``#1 0.312 m +- 0.004`` (and the flags)."""
    text = f"#{target_id} {m.length_m:.3f} m +- {m.sigma_length_m:.3f}"
    return text + (f" ({', '.join(m.flags)})" if m.flags else "")


def measurement_scene(
    stamp_ns: int,
    found: Iterable[tuple[int, FrameMeasurement]],
    frame_id: str = LEFT_FRAME_ID,
) -> SceneUpdate:
    """(target id, measurement) pairs of one frame -> a SceneUpdate: one entity per target
    (id ``target-<id>``), a LINE_LIST between its ends (m) and a billboard text at the
    axis's middle."""
    ts = Timestamp(seconds=stamp_ns // 1_000_000_000, nanos=stamp_ns % 1_000_000_000)
    life = Duration(seconds=LIFETIME_NS // 1_000_000_000, nanos=LIFETIME_NS % 1_000_000_000)
    update = SceneUpdate()
    for tid, m in found:
        colour = _FLAGGED if m.flags else _GOOD
        a, b = m.ends_m
        line = LinePrimitive(
            type=LinePrimitive.Type.LINE_LIST,
            thickness=3.0,
            scale_invariant=True,
            points=[Point3(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in (a, b)],
            color=colour,
        )
        mid = 0.5 * (a + b)
        text = TextPrimitive(
            billboard=True, font_size=14.0, scale_invariant=True, color=colour,
            text=label(m, tid),
        )  # fmt: skip
        text.pose.position.x, text.pose.position.y = float(mid[0]), float(mid[1])
        text.pose.position.z = float(mid[2])
        text.pose.orientation.w = 1.0
        ent = SceneEntity(
            timestamp=ts, frame_id=frame_id, id=f"target-{tid}", lifetime=life,
            lines=[line], texts=[text],
        )  # fmt: skip
        update.entities.append(ent)
    return update


__all__ = ["CHANNEL", "LIFETIME_NS", "label", "measurement_scene"]
