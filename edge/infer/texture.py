"""Texture recovery: the projected pattern and the bubbles removed from the left image.

The 3-resolution net of models/texture_net.py (card ``texture.json``) runs on whole frames
at one fixed input shape set at construction (ORT keeps its memory flat with fixed shapes):
(C, 1, Hp, Wp), C = 1 for a grey frame, 3 for an RGB one (each channel restored as a grey
image, as the net was trained on luma), Hp and Wp the frame's size rounded up to a
multiple of 4 by edge replication. Input float32 grey / 255; output clipped and rounded back
to uint8. The runtime restores the left image as the stereo
stages saw it (rectified, colour or grey as recorded) and the points take their colours
from the restored image (edge.frame ``FramePipeline.process``).
"""

from __future__ import annotations

import numpy as np
import onnxruntime as ort

from edge.core.errors import ShapeMismatchError
from edge.infer.session import ModelFile, SessionConfig, load_model, make_session

MULTIPLE = 4  # the net pools twice


class Restorer:
    """Restored copies (uint8, the input's shape) of uint8 (H, W) or (H, W, 3) frames of
    ``shape``; the result is a buffer reused by the next call."""

    def __init__(
        self,
        model: ModelFile,
        shape: tuple[int, ...],
        config: SessionConfig | None = None,
        session: ort.InferenceSession | None = None,  # one made from ``model`` already
    ) -> None:
        if len(shape) not in (2, 3) or (len(shape) == 3 and shape[2] != 3):
            raise ValueError(f"shape must be (H, W) or (H, W, 3), got {shape!r}")
        self.shape = tuple(int(v) for v in shape)
        h, w = self.shape[:2]
        c = 1 if len(self.shape) == 2 else 3
        hp, wp = -(-h // MULTIPLE) * MULTIPLE, -(-w // MULTIPLE) * MULTIPLE
        self.session = session if session is not None else make_session(model, config)
        self._in = np.zeros((c, 1, hp, wp), np.float32)
        self._out = np.zeros((c, 1, hp, wp), np.float32)
        self.restored = np.zeros(self.shape, np.uint8)
        self._io = self.session.io_binding()
        self._io.bind_ortvalue_input(
            self.session.get_inputs()[0].name, ort.OrtValue.ortvalue_from_numpy(self._in)
        )
        self._io.bind_ortvalue_output(
            self.session.get_outputs()[0].name, ort.OrtValue.ortvalue_from_numpy(self._out)
        )

    def __call__(self, image: np.ndarray) -> np.ndarray:
        if image.shape != self.shape or image.dtype != np.uint8:
            raise ShapeMismatchError(
                f"frame ({image.dtype}) vs the restorer's", image.shape, self.shape
            )
        h, w = self.shape[:2]
        planes = image[None] if image.ndim == 2 else np.moveaxis(image, 2, 0)
        x = self._in[:, 0]
        np.multiply(planes, np.float32(1.0 / 255.0), out=x[:, :h, :w])
        x[:, h:, :w] = x[:, h - 1 : h, :w]  # replicate the last row / column into the pad
        x[:, :, w:] = x[:, :, w - 1 : w]
        self.session.run_with_iobinding(self._io)
        y = self._out[:, 0, :h, :w]
        np.clip(y, 0.0, 1.0, out=y)
        y *= 255.0
        np.rint(y, out=y)
        out = self.restored if image.ndim == 3 else self.restored[..., None]
        np.copyto(np.moveaxis(out, 2, 0), y, casting="unsafe")
        return self.restored


class TextureStage:
    """``[texture]``: one or more removers applied in order (``model``, then ``pattern_model``
    when set), each a :class:`Restorer` built for the first frame's shape (one shape in a
    run, so fixed-shape sessions); ModelError at construction if a model is bad. Each
    stage takes the previous one's uint8 output, as the chain was scored
    (``models.train_texture --evaluate A.onnx B.onnx``)."""

    def __init__(self, *models: ModelFile, config: SessionConfig | None = None) -> None:
        if not models:
            raise ValueError("TextureStage needs at least one model")
        self.models = models
        self.config = config
        self._sessions = [make_session(m, config) for m in models]  # fail now, not later
        self._restorers: list[Restorer] = []

    def __call__(self, image: np.ndarray) -> np.ndarray:
        rs = self._restorers
        if not rs or rs[0].shape != image.shape:
            rs = self._restorers = [
                Restorer(m, image.shape, self.config, s)
                for m, s in zip(self.models, self._sessions, strict=True)
            ]
        out = image
        for r in rs:
            out = r(out)
        return out


def open_texture(model: str, threads: int, pattern_model: str) -> TextureStage:
    """The stage from ``[texture] model`` and ``pattern_model`` (names in models/ or paths;
    ``pattern_model`` "" = none) and ``threads`` (the section's; no defaults here)."""
    names = [model] + ([pattern_model] if pattern_model else [])
    return TextureStage(*(load_model(n) for n in names), config=SessionConfig(threads=threads))


__all__ = ["MULTIPLE", "Restorer", "TextureStage", "open_texture"]
