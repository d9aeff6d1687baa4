"""The fused matching cost: census and the CNN's cosine cost in the AD-Census form.

Each cost is mapped by rho(c, lambda) = 1 - exp(-c / lambda) into [0, 1) and the two are
summed with a weight (Mei et al. 2011's AD-Census combination, here census + learned):

    C = round(scale * (rho(1 - cos, lambda_cnn) + weight * rho(hamming, lambda_census))
              / (1 + weight))

so C is uint8 in 0..scale whatever the weight. The kernel never evaluates exp: the CNN cost
is first quantised to q = round(Q_SCALE (1 - cos)) in 0..255 (1/127.5 steps, four times
finer than the plain CNN cost's) and C is read from a uint8 (65, 256) table indexed by
(hamming, q), 16 KB that stays in L1. The table is built here once per parameter set.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

Q_SCALE = 127.5  # q = round(Q_SCALE (1 - cos)): 1 - cos in [0, 2] -> 0..255
HAMMING_ROWS = 65  # census costs 0..64 (a 64-bit window at most)


@dataclass(frozen=True, slots=True)
class FusedCost:
    """lambda_census in Hamming bits, lambda_cnn in units of 1 - cos, weight of census
    against the CNN, scale of the summed cost (the SGM penalties are in these units)."""

    lambda_census: float = 20.0
    lambda_cnn: float = 0.5
    weight: float = 1.0
    scale: float = 64.0

    def __post_init__(self) -> None:
        if not self.lambda_census > 0 or not self.lambda_cnn > 0:
            raise ValueError(
                f"lambdas must be > 0, got {self.lambda_census} (census), {self.lambda_cnn} (cnn)"
            )
        if not 0 <= self.weight <= 100 or not math.isfinite(self.weight):
            raise ValueError(f"weight must be in [0, 100], got {self.weight}")
        if not 1 <= self.scale <= 255:
            raise ValueError(f"scale must be in [1, 255], got {self.scale}")

    def table(self) -> np.ndarray:
        """uint8 (65, 256): the fused cost of (hamming, q)."""
        h = np.arange(HAMMING_ROWS, dtype=np.float64)[:, None]
        c = np.arange(256, dtype=np.float64)[None, :] / Q_SCALE
        rho_c = 1.0 - np.exp(-h / self.lambda_census)
        rho_f = 1.0 - np.exp(-c / self.lambda_cnn)
        v = self.scale * (rho_f + self.weight * rho_c) / (1.0 + self.weight)
        return np.clip(np.rint(v), 0, 255).astype(np.uint8)

    @property
    def max_cost(self) -> int:
        """The largest cost the table holds (the matcher's out-of-range cost)."""
        return int(self.table().max())
