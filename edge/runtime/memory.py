"""Keep the C heap from creeping: large blocks always come from mmap (glibc only).

glibc raises its mmap threshold dynamically after large blocks are freed, so that later
multi-megabyte buffers (an encoded frame, a compressed chunk) come from the heap arenas of
whichever thread asked, where they fragment and the process's RSS drifts up frame after
frame. Fixing the threshold (``M_MMAP_THRESHOLD``; setting it turns the dynamic adjustment
off) and the number of arenas makes every block of 256 KiB or more an mmap that goes back to
the kernel when freed, so peak RSS is the peak of live memory. A no-op off glibc.
"""

from __future__ import annotations

import ctypes
import ctypes.util

M_TRIM_THRESHOLD = -1
M_MMAP_THRESHOLD = -3
M_ARENA_MAX = -8
_done = False


def pin_malloc(mmap_threshold: int = 256 * 1024, arenas: int = 4) -> bool:
    """Apply the settings once per process; True when glibc accepted them."""
    global _done
    if _done:
        return True
    name = ctypes.util.find_library("c")
    if not name:
        return False
    try:
        libc = ctypes.CDLL(name)
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    mallopt.restype = ctypes.c_int
    ok = (
        mallopt(M_MMAP_THRESHOLD, mmap_threshold) == 1
        and mallopt(M_TRIM_THRESHOLD, 2 * mmap_threshold) == 1
        and mallopt(M_ARENA_MAX, arenas) == 1
    )
    _done = ok
    return ok


__all__ = ["pin_malloc"]
