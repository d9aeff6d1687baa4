"""Shared helpers of the benchmark scripts: repo paths, test images, machine facts, output.

The scripts are modules of the ``bench`` package, run from the repo root
(``.venv/bin/python -m bench.speed``, or through the registry, ``-m bench.run speed``): ``-m``
puts the repo root on ``sys.path``, so ``bench`` imports with no patch; ``edge`` and ``models``
come from the editable install.
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import re
import shlex
import subprocess
import sys
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import cv2
import numpy as np

REPO = Path(__file__).resolve().parents[1]
RESULTS = REPO / "bench" / "results"
DATA_DIR = REPO.parent / "shared" / "data" / "stereo"
# real pairs outside ../shared, kept for blind evaluation (bench/data/blind/README.md)
BLIND_DIR = REPO / "bench" / "data" / "blind"
PAIR = "middlebury2014/Adirondack"  # real images for speed/memory (quarter size, 718x496)


def load_pair(width: int, height: int, data_dir: Path = DATA_DIR) -> tuple[np.ndarray, np.ndarray]:
    """The Middlebury 2014 Adirondack pair, grey uint8, resized to ``width`` x ``height``
    (INTER_AREA when shrinking, INTER_LINEAR when enlarging; aspect ratio not kept)."""
    folder = data_dir / PAIR
    out = []
    for name in ("left.png", "right.png"):
        img = cv2.imread(str(folder / name), cv2.IMREAD_GRAYSCALE)
        if img is None:
            raise FileNotFoundError(folder / name)
        h, w = img.shape
        interp = cv2.INTER_AREA if width * height < w * h else cv2.INTER_LINEAR
        out.append(np.ascontiguousarray(cv2.resize(img, (width, height), interpolation=interp)))
    return out[0], out[1]


def load_average() -> tuple[float, float, float]:
    """1, 5 and 15 minute load averages (as ``uptime`` shows)."""
    return os.getloadavg()


def _lscpu_model() -> str:
    try:
        text = subprocess.run(["lscpu"], capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        return platform.processor() or "unknown"
    m = re.search(r"^Model name:\s*(.+)$", text, re.MULTILINE)
    return m.group(1).strip() if m else "unknown"


def stereo_source_digest() -> str:
    """sha256 (16 hex) of ``edge/stereo/*.py``: identifies the matcher code measured (the
    working tree may differ from the last commit)."""
    digest = hashlib.sha256()
    for src in sorted((REPO / "edge" / "stereo").glob("*.py")):
        digest.update(src.name.encode())
        digest.update(src.read_bytes())
    return digest.hexdigest()[:16]


def _git(*args: str) -> str:
    try:
        return subprocess.run(
            ["git", *args], cwd=REPO, capture_output=True, text=True, check=True
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def _command() -> list[str]:
    """This process's command line as run from the repo root (``-m bench.NAME ARGS``)."""
    script = Path(sys.argv[0]).resolve()
    if script.suffix == ".py" and script.is_relative_to(REPO):
        module = ".".join(script.relative_to(REPO).with_suffix("").parts)
        return ["-m", module, *sys.argv[1:]]
    return sys.argv


def machine() -> dict[str, Any]:
    """Facts to print next to any timing: CPU, cores, versions, threads, load, code state."""
    import numba

    return {
        "cpu": _lscpu_model(),
        "logical_cpus": os.cpu_count(),
        "memory_gb": round(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**30, 1),
        "kernel": platform.release(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "numba": numba.__version__,
        "opencv": cv2.__version__,
        "cv2_threads": cv2.getNumThreads(),
        "numba_threads": numba.get_num_threads(),
        "numba_threading_layer": str(numba.config.THREADING_LAYER),
        "git_head": _git("rev-parse", "--short", "HEAD"),
        "stereo_dirty": bool(_git("status", "--porcelain", "--", "edge/stereo")),
        "stereo_digest": stereo_source_digest(),
        "load_avg": [round(v, 2) for v in load_average()],
        "date": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "command": shlex.join([".venv/bin/python", *_command()]),
    }


def write_json(name: str, doc: dict[str, Any], out: Path | None = None) -> Path:
    """Write ``doc`` to ``out`` or ``bench/results/<name>.json``; returns the path."""
    path = out or RESULTS / f"{name}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(doc, indent=1, allow_nan=False) + "\n", encoding="utf-8")
    return path


def md_table(header: list[str], rows: list[list[str]], align: str = "") -> str:
    """A markdown table; ``align`` is one char per column, ``l`` or ``r`` (default ``r``,
    the first column ``l``)."""
    spec = align or "l" + "r" * (len(header) - 1)
    rule = ["---" if a == "l" else "---:" for a in spec]
    lines = [header, rule, *rows]
    return "\n".join("| " + " | ".join(cells) + " |" for cells in lines)
