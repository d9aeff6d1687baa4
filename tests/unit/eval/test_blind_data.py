"""The blind evaluation pairs load, and their files are the ones their meta.json records."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np

from edge.eval.datasets import find_scenes, load_scene

BLIND = Path(__file__).resolve().parents[3] / "bench" / "data" / "blind"


def test_blind_scenes_load_with_their_recorded_hashes() -> None:
    scenes = find_scenes(BLIND)
    assert scenes, f"no blind scenes under {BLIND}"
    for path in scenes:
        meta = json.loads((path / "meta.json").read_text())
        assert meta["split"] == "blind"
        for name, info in meta["files"].items():
            got = hashlib.sha256((path / name).read_bytes()).hexdigest()
            assert got == info["sha256"], f"{path / name} changed"
        sc = load_scene(path)
        assert sc.left.shape[:2] == sc.right.shape[:2] == sc.gt.shape
        valid = np.isfinite(sc.gt)
        assert valid.mean() > 0.5
        assert 0 < np.nanmin(sc.gt) and np.nanmax(sc.gt) < sc.max_disp
