"""auv-edge: on-board dense 3-D vision for AUVs."""

__version__ = "0.1.0"
