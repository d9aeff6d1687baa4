"""ONNX export with a model card: ``<name>.onnx`` + ``<name>.json`` side by side.

The card records what a user needs to trust a shipped file: its sha256 (checked again by
``edge.infer`` when it loads the model), architecture, parameter count, training data,
validation figures and the command that reproduces it. Files stay under 5 MB.
"""

from __future__ import annotations

import hashlib
import json
import warnings
from collections.abc import Sequence
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import torch

OPSET = 17
MAX_BYTES = 5 * 2**20


def sha256_file(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def export_onnx(
    model: torch.nn.Module,
    example: torch.Tensor,
    onnx_path: Path,
    card: dict[str, Any],
    *,
    input_name: str = "image",
    output_names: Sequence[str] = ("output",),
    dynamic_hw: bool = True,
) -> dict[str, Any]:
    """Export ``model`` (eval mode, on ``example`` (N, C, H, W)) to ``onnx_path`` and write
    the card next to it (``.json``). Batch, height and width are dynamic axes unless told not;
    the runtime still feeds fixed tile shapes. Returns the card as written."""
    onnx_path = Path(onnx_path)
    onnx_path.parent.mkdir(parents=True, exist_ok=True)
    model = model.eval()
    axes = {input_name: {0: "batch", 2: "height", 3: "width"}}
    axes.update({n: {0: "batch", 2: "height", 3: "width"} for n in output_names})
    with warnings.catch_warnings():
        # the TorchScript exporter is deprecated in favour of one that needs onnxscript;
        # it is still the one that exports these plain conv nets without extra packages
        warnings.simplefilter("ignore")
        torch.onnx.export(
            model,
            (example,),
            str(onnx_path),
            opset_version=OPSET,
            dynamo=False,
            input_names=[input_name],
            output_names=list(output_names),
            dynamic_axes=axes if dynamic_hw else None,
        )
    size = onnx_path.stat().st_size
    if size > MAX_BYTES:
        raise ValueError(f"{onnx_path}: {size / 2**20:.1f} MB exceeds the 5 MB limit")
    full = {
        "file": onnx_path.name,
        "sha256": sha256_file(onnx_path),
        "bytes": size,
        "opset": OPSET,
        "parameters": int(sum(p.numel() for p in model.parameters())),
        "input": {"name": input_name, "shape": ["N", example.shape[1], "H", "W"]},
        "outputs": list(output_names),
        "exported": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "torch": torch.__version__,
        **card,
    }
    onnx_path.with_suffix(".json").write_text(json.dumps(full, indent=1) + "\n")
    return full
