"""Numba's on-disk cache, keyed by the source of this package.

Numba keys a cached function on its own file's timestamp only, so a kernel that inlines or
calls a function from another module keeps running the old code after that module changes
(it happened while tuning ``wta.py``). Pointing the cache at a folder named after a hash of
all kernel sources makes any edit start a clean cache. A user's NUMBA_CACHE_DIR wins.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path
from typing import Any

import numba


def configure_cache() -> Path | None:
    """Set numba.config.CACHE_DIR (before the kernels are decorated); returns the folder."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return None
    here = Path(__file__).resolve().parent
    digest = hashlib.sha256()
    for src in sorted(here.glob("*.py")):
        digest.update(src.name.encode())
        digest.update(src.read_bytes())
    root = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    folder = root / "auv-edge" / "numba" / f"{numba.__version__}-{digest.hexdigest()[:16]}"
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None  # not writable: Numba falls back to __pycache__ beside the sources
    config: Any = numba.config  # a module whose attributes mypy cannot see
    config.CACHE_DIR = str(folder)
    return folder
