"""The texture-recovery network: three resolutions, one small CNN each, coarse to fine.

As the paper's texture network: the grey image at full, half and quarter resolution (2x2
average pooling); an independent CNN per resolution; each CNN's output is up-sampled
(bilinear, x2) and concatenated to the next finer resolution's image as that CNN's input;
the finest CNN outputs one channel. ``residual=True`` (the remover R) adds it to the input
image, so an untrained net is close to the identity and learns only what to take away;
``residual=False`` (the pattern detector D of the unsupervised variant) outputs it as it is,
the difference image.

CNN at resolution s: (3x3 conv, ReLU) x layers[s], widths[s] channels, then a 3x3 conv to
``features`` channels (the finest: to 1). No batch norm: the nets are fully convolutional on
whole frames at run time, where batch statistics of training crops would not hold.
Default widths (12, 16, 24) from fine to coarse, about 13 k parameters, 50 kB of ONNX.

Input: (N, 1, H, W) float32 grey / 255 (in [0, 1]); H and W multiples of 4.
Output: (N, 1, H, W) float32 on the same scale (restored image, or the difference for D).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

SCALES = 3
MULTIPLE = 2 ** (SCALES - 1)  # H and W must be multiples of this


def _cnn(in_ch: int, width: int, layers: int, out_ch: int) -> nn.Sequential:
    mods: list[nn.Module] = []
    ch = in_ch
    for _ in range(layers):
        mods += [nn.Conv2d(ch, width, 3, padding=1), nn.ReLU(inplace=True)]
        ch = width
    mods.append(nn.Conv2d(ch, out_ch, 3, padding=1))
    return nn.Sequential(*mods)


class TextureNet(nn.Module):
    """See the module docstring. ``widths``/``layers``: per resolution, fine to coarse."""

    def __init__(
        self,
        widths: tuple[int, int, int] = (12, 16, 24),
        layers: tuple[int, int, int] = (3, 3, 4),
        features: int = 8,
        residual: bool = True,
    ) -> None:
        super().__init__()
        self.residual = residual
        self.coarse = _cnn(1, widths[2], layers[2], features)
        self.middle = _cnn(1 + features, widths[1], layers[1], features)
        self.fine = _cnn(1 + features, widths[0], layers[0], 1)
        last = self.fine[-1]
        if residual and isinstance(last, nn.Conv2d):  # start at the identity: output 0
            nn.init.zeros_(last.weight)
            if last.bias is not None:
                nn.init.zeros_(last.bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        half = F.avg_pool2d(x, 2)
        quarter = F.avg_pool2d(half, 2)
        f = self.coarse(quarter)
        f = F.interpolate(f, scale_factor=2.0, mode="bilinear", align_corners=False)
        f = self.middle(torch.cat([half, f], 1))
        f = F.interpolate(f, scale_factor=2.0, mode="bilinear", align_corners=False)
        out = self.fine(torch.cat([x, f], 1))
        return x + out if self.residual else out


__all__ = ["MULTIPLE", "SCALES", "TextureNet"]
