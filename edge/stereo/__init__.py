"""Pure stereo kernels (Numba): census cost, semi-global matching, post-processing.

Functions take and return ndarrays, validate shape and dtype at the public function and
raise only ValueError. No I/O, logging, clocks or config.
"""

from edge.stereo._jit import configure_cache

JIT_CACHE_DIR = configure_cache()  # before any kernel module is imported

from edge.stereo.census import census_transform, hamming_cost_volume  # noqa: E402
from edge.stereo.matcher import SGMParams, StereoMatcher, plan_strips  # noqa: E402
from edge.stereo.ranges import RangeBudget, fit_ranges  # noqa: E402

__all__ = [
    "JIT_CACHE_DIR",
    "RangeBudget",
    "SGMParams",
    "StereoMatcher",
    "census_transform",
    "fit_ranges",
    "hamming_cost_volume",
    "plan_strips",
]
