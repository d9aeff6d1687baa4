"""Pure stereo kernels (Numba): census cost, semi-global matching, post-processing.

Functions take and return ndarrays, validate shape and dtype at the public function and
raise only ValueError. No I/O, logging, clocks or config.
"""

from edge.stereo.census import census_transform, hamming_cost_volume
from edge.stereo.matcher import SGMParams, StereoMatcher, plan_strips

__all__ = ["SGMParams", "StereoMatcher", "census_transform", "hamming_cost_volume", "plan_strips"]
