"""Torch model definitions, training and ONNX export (the [train] extra).

Imports edge, never the reverse.
"""
