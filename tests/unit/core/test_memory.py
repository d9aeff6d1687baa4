"""edge.core.memory: a committed buffer is resident (and zero) before its first use."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from edge.core.memory import commit, pin_malloc, release_library_pages, trim


def _rss_anon_kib() -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("RssAnon:"):
            return int(line.split()[1])
    pytest.skip("no RssAnon in /proc/self/status (Linux >= 4.5)")


def test_commit_makes_a_fresh_buffer_resident_and_zero() -> None:
    pin_malloc()  # a fresh mmap, as in the runtime
    # ... or a free chunk of the heap the tests before left (malloc reuses one that fits
    # before it maps new pages): trimmed, its pages are fresh too
    trim()
    before = _rss_anon_kib()
    a = np.empty((32, 2**20), np.uint8)  # 32 MiB of fresh pages, none written
    assert _rss_anon_kib() - before < 8 * 1024
    commit(a)
    assert _rss_anon_kib() - before >= 31 * 1024
    assert not a.any()
    written = _rss_anon_kib()
    a[:] = 7  # in use: nothing more to back
    assert _rss_anon_kib() - written < 1024


def test_trim_returns_free_pages_stranded_under_a_live_block() -> None:
    """64 MB of small blocks freed under one still in use (as a rendered frame's garbage):
    the heap keeps them until :func:`trim` hands them back."""
    if not pin_malloc():
        pytest.skip("not glibc")
    blocks = [bytearray(b"k" * 4000) for _ in range(16_000)]  # malloc'd, under the threshold
    keeper = blocks.pop()  # the last made, at the heap's top: it cannot shrink past it
    before = _rss_anon_kib()
    del blocks
    freed = _rss_anon_kib()
    assert trim()
    after = _rss_anon_kib()
    assert keeper[0] == ord("k")
    assert freed - after > 32 * 1024, (before, freed, after)


def _lib_private_kib(name: str) -> int:
    """Resident KiB of the shared library ``name`` that no other process maps (another
    process of the same venv shares the pages it has resident too, and those stay)."""
    total, cur = 0, False
    with open("/proc/self/smaps") as fh:
        for line in fh:
            head = line.split()
            if "-" in head[0] and not head[0].endswith(":"):
                cur = len(head) > 5 and name in head[5]
            elif cur and head[0] in ("Private_Clean:", "Private_Dirty:"):
                total += int(head[1])  # pages no other process maps: the ones it can release
    return total


@pytest.mark.skipif(not Path("/proc/self/smaps").exists(), reason="needs Linux /proc")
def test_released_library_pages_leave_the_rss_and_the_code_still_runs() -> None:
    """Issue 26 item 4: libllvmlite's clean pages (70-100 MB after importing Numba and
    loading kernels) stayed resident for the whole run. Released, they leave the RSS; a
    kernel already loaded runs without them, and a new compile faults back what it needs."""
    import numba

    @numba.njit(cache=False)
    def _twice(a: np.ndarray) -> np.ndarray:
        return a * 2

    x = np.arange(5.0)
    assert np.array_equal(_twice(x), 2 * x)  # LLVM compiled it: its pages are resident
    before = _lib_private_kib("libllvmlite")
    if before < 10 * 1024:
        pytest.skip(f"libllvmlite: {before} KiB private (another process shares its pages)")
    assert release_library_pages() > 0
    after = _lib_private_kib("libllvmlite")
    assert after < before / 4, f"libllvmlite resident {before} -> {after} KiB"
    assert np.array_equal(_twice(x), 2 * x)

    @numba.njit(cache=False)
    def _thrice(a: np.ndarray) -> np.ndarray:
        return a * 3

    assert np.array_equal(_thrice(x), 3 * x)  # the compiler works after the release
