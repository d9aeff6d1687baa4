"""U-Net for the target region (the paper's segmentation stage), 5 resolution levels.

Ronneberger et al.'s encoder-decoder: at each level two 3x3 convolutions (batch norm, ReLU),
then 2x2 max pooling; the decoder up-samples with 2x2 transposed convolutions and
concatenates the encoder features of the same level (skip connections). Ichimaru et al.
found 2-3 levels insufficient and settled on 5 levels (4 poolings), as here. Widths double
per level from ``base`` (8: 8, 16, 32, 64, 128 channels, about 0.47 M parameters, < 2 MB).

Input: (N, 1, H, W) float32, the grey image standardised per image
((g - mean) / max(std, 1), :func:`standardise`); H and W multiples of 16 (2^4, one
halving per pooling).
Output: (N, 2, H, W) float32 logits, channel 0 background, channel 1 target; trained with
cross-entropy; the mask is ``argmax`` over the channels (target where logit1 > logit0).
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

LEVELS = 5
MULTIPLE = 2 ** (LEVELS - 1)  # H and W must be multiples of this


def standardise(grey: np.ndarray) -> np.ndarray:
    """uint8 (H, W) grey -> float32 (H, W): (g - mean) / max(std, 1) (grey levels), as
    edge.infer.segment does at run time."""
    g = grey.astype(np.float32)
    return ((g - g.mean()) / max(float(g.std()), 1.0)).astype(np.float32)


class DoubleConv(nn.Sequential):
    """(3x3 conv, batch norm, ReLU) x 2."""

    def __init__(self, in_ch: int, out_ch: int) -> None:
        super().__init__(
            nn.Conv2d(in_ch, out_ch, 3, padding=1, bias=False),
            nn.BatchNorm2d(out_ch),
            nn.ReLU(inplace=True),
            nn.Conv2d(out_ch, out_ch, 3, padding=1, bias=False),
            nn.BatchNorm2d(out_ch),
            nn.ReLU(inplace=True),
        )


class UNet(nn.Module):
    """``levels``-level U-Net, widths ``base`` x 2^level; (N, 1, H, W) -> (N, classes, H, W)."""

    def __init__(self, base: int = 8, levels: int = LEVELS, classes: int = 2) -> None:
        super().__init__()
        if levels < 2 or base < 1:
            raise ValueError(f"need levels >= 2 and base >= 1, got {levels}, {base}")
        self.levels = levels
        widths = [base * 2**i for i in range(levels)]
        self.down = nn.ModuleList(
            DoubleConv(1 if i == 0 else widths[i - 1], widths[i]) for i in range(levels)
        )
        self.pool = nn.MaxPool2d(2)
        self.upconv = nn.ModuleList(
            nn.ConvTranspose2d(widths[i + 1], widths[i], 2, stride=2) for i in range(levels - 1)
        )
        self.up = nn.ModuleList(DoubleConv(2 * widths[i], widths[i]) for i in range(levels - 1))
        self.head = nn.Conv2d(widths[0], classes, 1)

    @property
    def multiple(self) -> int:
        """H and W of the input must be multiples of this."""
        return 2 ** (self.levels - 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        skips = []
        for i, block in enumerate(self.down):
            x = block(x if i == 0 else self.pool(x))
            skips.append(x)
        x = skips.pop()
        for i in reversed(range(self.levels - 1)):
            x = self.up[i](torch.cat([skips.pop(), self.upconv[i](x)], dim=1))
        return self.head(x)


def iou(pred: np.ndarray, truth: np.ndarray) -> float:
    """Intersection over union of two boolean masks; NaN when both are empty."""
    p, t = pred.astype(bool), truth.astype(bool)
    union = int(np.count_nonzero(p | t))
    return float(np.count_nonzero(p & t)) / union if union else float("nan")
