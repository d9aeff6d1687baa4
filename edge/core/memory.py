"""Fixed memory: buffers resident from start-up, and a C heap that does not creep (glibc).

Committed buffers. ``np.empty`` and ``np.zeros`` of more than a few pages get fresh
anonymous pages that the kernel backs only when first written. A buffer a frame fills only
in part (a target window packed at the front of the SGM workspace, the points of a cloud, a
speckle region's queue) is then resident only up to the largest part any frame has written
so far, and the process's RSS creeps up with every new largest window for as long as the
run lasts (issue 25: +10 MB from frame 30 to 300 of a live-rendered run, 5.6 MB of it the
SGM workspace). :func:`commit` writes every page of a buffer at start-up, so the memory a
buffer holds is its size from the first frame on.

The C heap. glibc raises its mmap threshold dynamically after large blocks are freed, so
that later multi-megabyte buffers (an encoded frame, a compressed chunk, a rendered image's
temporaries) come from the heap arenas of whichever thread asked, where they fragment and
the process's RSS drifts up frame after frame. Fixing the threshold (``M_MMAP_THRESHOLD``;
setting it turns the dynamic adjustment off) and the number of arenas makes every block of
256 KiB or more an mmap that goes back to the kernel when freed, so peak RSS is the peak of
live memory. :func:`pin_malloc` is a no-op off glibc.

What stays below the threshold can still strand free pages inside the heap, under a block
still in use (the sim renderer's thousands of small OpenCV and NumPy blocks a frame: its
RssAnon rose 8-16 MB over 270 frames, all of it given back by ``malloc_trim(0)``).
:func:`trim` hands them back; a process that makes such garbage every frame calls it once a
frame.

Library pages. The shared libraries' code and read-only data are file-backed and clean, but
count in the RSS (and its peak, VmHWM) for as long as they stay mapped in: importing Numba
alone makes 70-100 MB of libllvmlite resident (its static initialisers and the loader's
read-ahead), and loading the cached kernels another ~55 MB, none of it touched again once
the kernels run. :func:`release_library_pages` asks the kernel to reclaim the read-only
pages of every mapped shared library (``madvise(MADV_PAGEOUT)``, Linux >= 5.4): what is
used again faults back from the page cache (a minor fault, no disk read while the file is
cached), so the RSS that remains is the libraries' working set. It never changes what a
page holds (pages shared with another process, and dirty or anonymous ones without swap,
stay), so calling it at any time is safe; it costs ~10 ms.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools
from typing import Any

import numpy as np

M_TRIM_THRESHOLD = -1
M_MMAP_THRESHOLD = -3
M_ARENA_MAX = -8
MADV_PAGEOUT = 21  # linux/mman.h, since 5.4
_done = False


@functools.cache
def _glibc(symbol: str, *argtypes: Any) -> Any:
    """The C library's function ``symbol`` (returning int), or None off glibc; looked up once."""
    name = ctypes.util.find_library("c")
    try:
        fn = getattr(ctypes.CDLL(name), symbol) if name else None
    except (OSError, AttributeError):
        return None
    if fn is not None:
        fn.argtypes = list(argtypes)
        fn.restype = ctypes.c_int
    return fn


def pin_malloc(mmap_threshold: int = 256 * 1024, arenas: int = 4) -> bool:
    """Apply the settings once per process; True when glibc accepted them."""
    global _done
    if _done:
        return True
    mallopt = _glibc("mallopt", ctypes.c_int, ctypes.c_int)
    if mallopt is None:
        return False
    ok = (
        mallopt(M_MMAP_THRESHOLD, mmap_threshold) == 1
        and mallopt(M_TRIM_THRESHOLD, 2 * mmap_threshold) == 1
        and mallopt(M_ARENA_MAX, arenas) == 1
    )
    _done = ok
    return ok


def trim() -> bool:
    """Return the C heap's free pages to the kernel (glibc's ``malloc_trim(0)``; well under a
    millisecond on a heap of tens of MB). False off glibc."""
    malloc_trim = _glibc("malloc_trim", ctypes.c_size_t)
    if malloc_trim is None:
        return False
    malloc_trim(0)
    return True


def release_library_pages(maps: str = "/proc/self/maps") -> int:
    """Ask the kernel to reclaim the resident pages of the read-only mappings of shared
    libraries (``*.so*`` files: code, read-only data) of this process (module docstring).
    Returns the number of mappings advised; 0 where unsupported (no /proc, no glibc, a
    kernel before 5.4), which changes nothing else."""
    madvise = _glibc("madvise", ctypes.c_void_p, ctypes.c_size_t, ctypes.c_int)
    if madvise is None:
        return 0
    try:
        with open(maps) as fh:
            lines = fh.readlines()
    except OSError:
        return 0
    n = 0
    for line in lines:
        parts = line.split(maxsplit=5)
        if len(parts) < 6 or "w" in parts[1] or ".so" not in parts[5].rsplit("/", 1)[-1]:
            continue  # writable (a relocated or private copy) or not a library's file
        lo, hi = (int(x, 16) for x in parts[0].split("-"))
        n += madvise(lo, hi - lo, MADV_PAGEOUT) == 0  # EINVAL before 5.4: nothing done
    return n


def commit(*arrays: np.ndarray) -> None:
    """Write zeros into every element of each array now, so that all its pages are resident
    from here on (the arrays' contents become zeros). For buffers allocated at start-up and
    reused: call it once, where they are allocated."""
    for a in arrays:
        a.fill(0)


__all__ = ["commit", "pin_malloc", "release_library_pages", "trim"]
