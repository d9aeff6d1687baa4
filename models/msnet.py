"""Multi-scale matching network (the paper's ms-cnn-fcn-N), fully convolutional.

From the input, N scales are made by max-pooling (x1, x2, x4); each scale has its own fully
convolutional branch; the branches' features are up-sampled to full scale, concatenated
and fused by a further FCN (1x1 convolutions); the output is L2-normalised per pixel, so
the similarity of two pixels is the dot product (cosine) of their features. Left and
right share the weights (it is one network applied to both images). N = 1 is the
mc-cnn-like single-scale baseline of the paper's ablation.

Because it is fully convolutional, the runtime computes dense features for a whole tile in
one pass and the cost of disparity d at (x, y) is 1 - <f_L(x, y), f_R(x - d, y)>.
Input: (N, 1, H, W) float32, the grey image scaled to [0, 1] (g / 255). The first layer
normalises it locally (mean and standard deviation over a ``norm`` x ``norm`` window,
borders not padded with zeros), so brightness, attenuation, vignetting and flicker do not
reach the branches, and training crops see exactly what whole tiles see at run time.
The window and ``eps`` (added to the standard deviation) matter more than any other
setting measured: a 15 px window with eps 0.02 (1/50 of the grey range) fattened
foreground edges and flattened the cost on faint texture, where SGM then carried the
foreground's disparity across the background; 5 px with eps 0.001 (about a quarter of a
grey level) keeps the faint texture census sees (validation bad-2 of the same weights 9.9
-> 7.0 % before any fine-tuning; BENCHMARKS.md).
Output: (N, F, H, W) float32, unit length along F.

:class:`MCNet` is the small-receptive-field variant (MC-CNN-fast style, Zbontar & LeCun,
JMLR 2016): one scale, ``depth`` unpadded 3x3 convolutions (ReLU between, none after the
last), no pooling, no 1x1 fusion, the same input, output and cosine cost. Its local
normalisation takes the variance in one pass (E[x^2] - E[x]^2 over the same window), so the
whole patch that reaches one output is 2 (depth + norm // 2) + 1 px: 11 x 11 for depth 4,
norm 3, against 17 x 17 for the shipped single-scale nets (depth 4, norm 5 two-pass; the
multi-scale ones reach far wider). The normalised image is edge-replicated by ``depth`` px
before the convolutions, so the output keeps the input's size; training crops supervise
pixels at least 8 px from the crop border only, so every trained feature saw a whole patch.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


class Branch(nn.Module):
    """``depth`` 3x3 convolutions (ReLU between): receptive field 2 * depth + 1 px at its scale."""

    def __init__(self, in_ch: int, ch: int, depth: int) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        for i in range(depth):
            layers.append(nn.Conv2d(in_ch if i == 0 else ch, ch, 3, padding=1))
            if i < depth - 1:
                layers.append(nn.ReLU(inplace=True))
        self.body = nn.Sequential(*layers)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.body(x)


class LocalNorm(nn.Module):
    """(x - local mean) / (local std + eps) over a k x k window (mean over the pixels
    inside the image only, so a crop's border sees what the whole image's border sees).

    Two-pass (the shipped nets): the variance of x around each neighbour's own mean, which
    reaches 2 (k // 2) px. ``one_pass``: E[x^2] - E[x]^2 over the window, reach k // 2 px."""

    def __init__(self, k: int = 5, eps: float = 0.001, one_pass: bool = False) -> None:
        super().__init__()
        self.k, self.eps, self.one_pass = k, eps, one_pass

    @property
    def reach(self) -> int:
        """Pixels (each side) of the input that reach one output."""
        return (1 if self.one_pass else 2) * (self.k // 2)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        pool = nn.functional.avg_pool2d
        p = self.k // 2
        mean = pool(x, self.k, 1, p, count_include_pad=False)
        if self.one_pass:
            var = (pool(x * x, self.k, 1, p, count_include_pad=False) - mean * mean).clamp(min=0)
        else:
            var = pool((x - mean) ** 2, self.k, 1, p, count_include_pad=False)
        return (x - mean) / (torch.sqrt(var + 1e-8) + self.eps)


class MSNet(nn.Module):
    """ms-cnn-fcn-N: ``scales`` branches at x1, x2, x4 ... max-pooled inputs, fused."""

    def __init__(
        self,
        scales: int = 3,
        ch: int = 32,
        depth: int = 4,
        feat: int = 32,
        norm: int = 5,
        eps: float = 0.001,
    ) -> None:
        super().__init__()
        self.config = {
            "scales": scales,
            "ch": ch,
            "depth": depth,
            "feat": feat,
            "norm": norm,
            "eps": eps,
        }
        self.norm = LocalNorm(norm, eps)
        if not 1 <= scales <= 4:
            raise ValueError(f"scales must be 1..4, got {scales}")
        self.scales = scales
        self.feat = feat
        self.branches = nn.ModuleList(Branch(1, ch, depth) for _ in range(scales))
        self.fuse = nn.Sequential(
            nn.ReLU(inplace=False),
            nn.Conv2d(ch * scales, 2 * feat, 1),
            nn.ReLU(inplace=True),
            nn.Conv2d(2 * feat, feat, 1),
        )

    @property
    def receptive_field(self) -> int:
        """Pixels (full scale) that can influence one output pixel, an upper bound (used as
        the tiling halo, where the radius would do: conservative)."""
        depth = int(self.config["depth"])
        return (2 * depth + 1) * 2 ** (self.scales - 1) + 2 ** (self.scales - 1) + self.norm.k

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h, w = x.shape[-2:]
        x = self.norm(x)
        feats = []
        for s, branch in enumerate(self.branches):
            xs = x if s == 0 else F.max_pool2d(x, 2**s, ceil_mode=True)
            f = branch(xs)
            if s:
                f = F.interpolate(f, size=(h, w), mode="bilinear", align_corners=False)
            feats.append(f)
        out = self.fuse(torch.cat(feats, dim=1))
        return F.normalize(out, dim=1, eps=1e-6)


class MCNet(nn.Module):
    """MC-CNN-fast-style features: ``depth`` unpadded 3x3 convolutions on the normalised
    image (edge-replicated by ``depth`` px first), ``ch`` channels, ``feat`` unit features."""

    scales = 1  # one scale: tiles need no pooling alignment

    def __init__(
        self, ch: int = 32, depth: int = 4, feat: int = 16, norm: int = 3, eps: float = 0.001
    ) -> None:
        super().__init__()
        if not 1 <= depth <= 8 or norm < 3 or norm % 2 == 0:
            raise ValueError(f"need depth 1..8 and an odd norm window >= 3, got {depth}, {norm}")
        self.config = {"ch": ch, "depth": depth, "feat": feat, "norm": norm, "eps": eps}
        self.norm = LocalNorm(norm, eps, one_pass=True)
        self.feat, self.depth = feat, depth
        layers: list[nn.Module] = []
        for i in range(depth):
            last = i == depth - 1
            layers.append(nn.Conv2d(1 if i == 0 else ch, feat if last else ch, 3))
            if not last:
                layers.append(nn.ReLU(inplace=True))
        self.body = nn.Sequential(*layers)

    @property
    def receptive_field(self) -> int:
        """Side (px) of the patch that reaches one output pixel, exactly."""
        return 2 * (self.depth + self.norm.reach) + 1

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = F.pad(self.norm(x), (self.depth,) * 4, mode="replicate")
        return F.normalize(self.body(x), dim=1, eps=1e-6)
