"""The pre-rendered clip: the rig's frames exactly, cached on disk, never half-written."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from edge.camera.sources import SimSource
from edge.sim.clip import Clip
from edge.sim.rig import ProceduralBackgrounds, SimRig

SIZE = (96, 128)


def _rig(seed: int = 3) -> SimRig:
    return SimRig(SIZE, seed=seed, backgrounds=ProceduralBackgrounds())


def test_a_clip_holds_the_rigs_frames_and_is_rendered_once(tmp_path: Path) -> None:
    rig = _rig()
    clip = Clip.open_or_render(rig, 4, {"seed": 3}, tmp_path)
    for i in range(4):
        f = rig.frame(i)
        left, right = clip.pair(i)
        assert np.array_equal(left, f.left) and np.array_equal(right, f.right)
        assert clip.depth_m[i] == rig.pose(i)[2]
    assert not clip.images.flags.writeable  # mapped read-only
    files = sorted(p.name for p in tmp_path.iterdir())
    assert len(files) == 1 and not any(n.startswith(".") for n in files)  # one file
    stamp = clip.path.stat().st_mtime_ns
    again = Clip.open_or_render(_rig(), 4, {"seed": 3}, tmp_path)
    assert again.path == clip.path and again.path.stat().st_mtime_ns == stamp
    # another rig, or another length, is another clip
    other = Clip.open_or_render(_rig(seed=4), 4, {"seed": 4}, tmp_path)
    assert other.path != clip.path and not np.array_equal(other.images, clip.images)
    assert Clip.open_or_render(rig, 2, {"seed": 3}, tmp_path).path != clip.path


def test_a_corrupt_clip_is_rendered_again_and_a_failed_render_leaves_none(
    tmp_path: Path,
) -> None:
    rig = _rig()
    clip = Clip.open_or_render(rig, 3, {"seed": 3}, tmp_path)
    path = clip.path
    del clip
    path.write_bytes(path.read_bytes()[:1000])  # truncated (a full disk, a crash)
    fixed = Clip.open_or_render(rig, 3, {"seed": 3}, tmp_path)
    assert np.array_equal(fixed.pair(2)[0], rig.frame(2).left)

    class Failing(SimRig):
        def frame(self, index: int):  # type: ignore[no-untyped-def]
            if index == 2:
                raise RuntimeError("renderer died")
            return super().frame(index)

    bad = Failing(SIZE, seed=5, backgrounds=ProceduralBackgrounds())
    with pytest.raises(RuntimeError, match="renderer died"):
        Clip.open_or_render(bad, 4, {"seed": 5}, tmp_path / "f")
    assert list((tmp_path / "f").iterdir()) == []  # no clip that looks whole, no temp file


def test_the_sim_source_plays_the_clip_in_a_loop(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """In its child process, from the cache folder; frame i is clip frame i mod N, the
    timestamps keep counting."""
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    src = SimSource(SIZE, realtime=False, frames=5, seed=2, clip=3, fps=2.0)
    try:
        src.open()
        left, right = np.zeros(SIZE, np.uint8), np.zeros(SIZE, np.uint8)
        got = []
        for _ in range(5):
            info = src.read(left, right, 5.0)
            assert info is not None
            got.append((info.index, info.stamp_ns, left.copy(), right.copy()))
    finally:
        src.close()
    assert len(list((tmp_path / "auv-edge" / "sim").glob("clip-*.npy"))) == 1
    rig = SimRig(SIZE, seed=2, fps=2.0)
    for i, stamp, lft, rgt in got:
        f = rig.frame(i % 3)
        assert np.array_equal(lft, f.left) and np.array_equal(rgt, f.right)
        assert stamp - got[0][1] == i * 500_000_000
    with pytest.raises(ValueError, match="simulator process"):
        SimSource(SIZE, process=False, clip=3)
