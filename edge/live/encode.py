"""Live frames -> Foxglove message bytes, through the recorder's codecs (edge.log.codec).

The live view sends the recording's topics and schemas, scaled for the tether: the left
image as a JPEG (CompressedImage, as a PNG recording's image topics), the disparity as a
colour-mapped JPEG (CompressedImage) or RawImage 16UC1 in 1/16 px (0 = invalid), the
decimated cloud as the recording's PointCloud. Scaled images go into buffers allocated here.
"""

from __future__ import annotations

import cv2
import numpy as np

from edge.core.config import LiveConfig
from edge.formats.images import colorize_disparity
from edge.live.mailbox import LiveFrame
from edge.log import codec, schemas
from edge.log.schemas import TopicSpec

FRAME_TOPICS = (schemas.LEFT_IMAGE, schemas.DISPARITY, schemas.POINTS)
JSON_TOPICS = (schemas.HEALTH, schemas.VEHICLE_STATE, schemas.STEREO_BAND)
# topics handed over already encoded, as recorded (the runtime's /stereo/measurement: a
# foxglove.SceneUpdate, edge.measure.scene), forwarded as they are at the image's rate
MESSAGE_TOPICS = (schemas.MEASUREMENT,)


def live_specs(cfg: LiveConfig) -> dict[str, TopicSpec]:
    """The schema of each live topic (from edge.log.schemas: one schema layer)."""
    disparity = (
        schemas.COMPRESSED_DISPARITY_SPEC
        if cfg.disparity == "colour"
        else schemas.TOPICS[schemas.DISPARITY]
    )
    return {
        schemas.LEFT_IMAGE: schemas.COMPRESSED_IMAGE_SPECS[schemas.LEFT_IMAGE],
        schemas.DISPARITY: disparity,
        schemas.POINTS: schemas.TOPICS[schemas.POINTS],
        **{t: schemas.TOPICS[t] for t in JSON_TOPICS},
        **{t: schemas.TOPICS[t] for t in MESSAGE_TOPICS},
    }


def live_rates(cfg: LiveConfig) -> dict[str, float]:
    return {
        schemas.LEFT_IMAGE: cfg.image_hz,
        schemas.DISPARITY: cfg.disparity_hz,
        schemas.POINTS: cfg.points_hz,
        schemas.HEALTH: cfg.health_hz,
        schemas.VEHICLE_STATE: cfg.state_hz,
        schemas.STEREO_BAND: cfg.state_hz,
        schemas.MEASUREMENT: cfg.image_hz,  # the axis is drawn over the image
    }


class LiveEncoder:
    """Encodes the live topics of frames of ``shape`` (H, W); ``max_disp`` scales the colour
    map (the search range's top is red)."""

    def __init__(self, cfg: LiveConfig, shape: tuple[int, int], max_disp: float) -> None:
        h, w = shape
        self.size = (max(1, round(w * cfg.image_scale)), max(1, round(h * cfg.image_scale)))
        sw, sh = self.size
        self.quality = cfg.jpeg_quality
        self.colour_disparity = cfg.disparity == "colour"
        self.max_disp = float(max_disp)
        self._img = np.zeros((sh, sw, 3), np.uint8)
        self._disp = np.zeros((sh, sw), np.float32)
        self._d16 = np.zeros((sh, sw), np.uint16)
        self._packer = codec.PointPacker()

    def encode(self, topic: str, f: LiveFrame) -> bytes | None:
        """One frame topic's message, or None (no points: an uncalibrated rig)."""
        if topic == schemas.LEFT_IMAGE:
            cv2.resize(f.colour, self.size, dst=self._img, interpolation=cv2.INTER_AREA)
            return codec.encode_jpeg_image(self._img, f.stamp_ns, schemas.LEFT_FRAME_ID,
                                           self.quality)  # fmt: skip
        if topic == schemas.DISPARITY:
            # nearest: averaging across an edge or a NaN would invent disparities
            cv2.resize(f.disparity, self.size, dst=self._disp, interpolation=cv2.INTER_NEAREST)
            if self.colour_disparity:
                rgb = colorize_disparity(self._disp, self.max_disp)
                return codec.encode_jpeg_image(rgb, f.stamp_ns, schemas.LEFT_FRAME_ID,
                                               self.quality)  # fmt: skip
            d = np.nan_to_num(self._disp * 16.0, nan=0.0, posinf=0.0, neginf=0.0)
            np.copyto(self._d16, np.clip(d, 0, 65535), casting="unsafe")
            return codec.encode_raw_image(self._d16, f.stamp_ns, schemas.LEFT_FRAME_ID)
        if topic == schemas.POINTS:
            n = f.n_points
            if n == 0:
                return None
            return self._packer.encode(f.xyz[:n], f.rgb[:n], f.stamp_ns, schemas.LEFT_FRAME_ID)
        raise ValueError(f"not a live frame topic: {topic!r}")


__all__ = [
    "FRAME_TOPICS", "JSON_TOPICS", "MESSAGE_TOPICS", "LiveEncoder", "live_rates", "live_specs",
]  # fmt: skip
