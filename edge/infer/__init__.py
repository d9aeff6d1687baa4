"""Model inference: the one place onnxruntime is imported.

``session``: the session factory (threads from config, no spinning, arena growing only by
what is requested) and model files checked against their cards. ``features``: tiled dense
features of the matching network into preallocated buffers. ``segment``: the target mask
of the U-Net and the per-pixel disparity range it implies.
"""

from edge.infer.features import FeatureExtractor
from edge.infer.session import ModelFile, SessionConfig, load_model, make_session

__all__ = ["FeatureExtractor", "ModelFile", "SessionConfig", "load_model", "make_session"]
