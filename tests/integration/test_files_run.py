"""`auv-edge run` on someone's own pairs (a ``files`` folder): the folder's size is the
camera's, a bad pair among good ones is skipped and counted, and a run that fails before its
first frame leaves no file (so the retry can use the same name)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from edge.camera import FrameInfo, PinholeRig, SourceDefaults, SourceError, check_buffers
from edge.cli import main
from edge.commands.runtime import _build_and_run
from edge.core.config import Config, with_overrides
from edge.log.reader import open_recording
from edge.log.schemas import DISPARITY, HEALTH, LEFT_IMAGE

SHIFT = 6  # px: the right image is the left one moved by this, so the disparity is SHIFT
FAST = ["--set", "stereo.cost=census", "--quiet", "--json"]  # the default CNN is slower


def _pairs(folder: Path, n: int, size: tuple[int, int], seed: int = 0) -> None:
    """``n`` textured grey pairs of ``size`` (H, W) in folder/left + folder/right."""
    h, w = size
    (folder / "left").mkdir(parents=True, exist_ok=True)
    (folder / "right").mkdir(exist_ok=True)
    rng = np.random.default_rng(seed)
    for i in range(n):
        tex = cv2.GaussianBlur(rng.uniform(0, 255, (h, w + SHIFT)).astype(np.float32), (0, 0), 1.5)
        tex = cv2.normalize(tex, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
        cv2.imwrite(str(folder / "left" / f"{i:03d}.png"), tex[:, :w])
        # right[x - d] = left[x]
        cv2.imwrite(str(folder / "right" / f"{i:03d}.png"), tex[:, SHIFT:])


def _run(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, dict, str]:
    rc = main(["run", "--source", "files", *args, *FAST])
    out, err = capsys.readouterr()
    return rc, (json.loads(out) if rc == 0 else {}), err


def test_a_files_folder_of_another_size_runs_without_settings(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """707x481 pairs with the default camera.width/height (640x480): the folder's size is
    the camera's, recorded as such, and the pairs match (disparity SHIFT)."""
    _pairs(tmp_path / "own", 2, (481, 707))
    out = tmp_path / "own.mcap"
    rc, s, err = _run(capsys, "--path", str(tmp_path / "own"), "-o", str(out))
    assert rc == 0, err
    assert s["frames_recorded"] == 2 and s["faults"] == []
    frames = list(open_recording(out).frames({LEFT_IMAGE, DISPARITY}))
    assert [f.left.shape for f in frames] == [(481, 707), (481, 707)]
    d = frames[0].disparity
    assert np.nanmedian(d[:, 200:]) == pytest.approx(SHIFT, abs=0.5)


def test_a_bad_pair_among_good_ones_is_skipped_and_counted(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """An image that does not decode and a pair of another size: both skipped, each a fault
    (the run summary and /health), and the good pairs recorded."""
    folder = tmp_path / "mixed"
    _pairs(folder, 5, (120, 160))
    (folder / "left" / "001.png").write_bytes(b"\x89PNG\r\n\x1a\n truncated")
    _pairs(tmp_path / "other", 1, (96, 128))
    (tmp_path / "other" / "right" / "000.png").replace(folder / "right" / "003.png")
    out = tmp_path / "mixed.mcap"
    size = ["--set", "camera.width=160", "--set", "camera.height=120"]  # (as the folder's)
    rc, s, err = _run(capsys, "--path", str(folder), "-o", str(out), "--set", "stereo.max_disp=32",
                      *size)  # fmt: skip
    assert rc == 0, err
    assert s["frames_recorded"] == s["frames_processed"] == 3
    assert s["frames_skipped"] == 2
    assert len(s["faults"]) == 2
    assert "001.png" in s["faults"][0] and "not a readable image" in s["faults"][0]
    assert "003.png" in s["faults"][1] and "sizes differ (128x96 vs 160x120)" in s["faults"][1]
    rec = open_recording(out)
    assert rec.message_counts()[LEFT_IMAGE] == 3
    last = [h for _, h in rec.json(HEALTH)][-1]
    assert last["frames_skipped"] == 2 and "003.png" in last["faults"]["frames"]


def test_a_failed_start_leaves_no_file_and_the_retry_runs(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Each way a files run can fail before its first frame leaves no file under -o: no
    readable image (at construction), right images that never decode (at the first read),
    a folder too narrow for the disparities; the retry with the same name then records."""
    folder = tmp_path / "pairs"
    out = tmp_path / "run.mcap"
    _pairs(folder, 2, (120, 160))
    junk = {p: p.read_bytes() for p in sorted(folder.glob("*/*.png"))}
    for p in folder.glob("left/*.png"):
        p.write_bytes(b"junk")
    size = ["--set", "camera.width=160", "--set", "camera.height=120"]  # (as the folder's)
    rc, _, err = _run(capsys, "--path", str(folder), "-o", str(out), "--set", "stereo.max_disp=32",
                      *size)  # fmt: skip
    assert rc == 2 and not list(tmp_path.glob("*.mcap"))
    assert "no readable image" in err
    for p, data in junk.items():
        p.write_bytes(data if "left" in p.parts else b"junk")
    rc, _, err = _run(capsys, "--path", str(folder), "-o", str(out), "--set", "stereo.max_disp=32",
                      *size)  # fmt: skip
    assert rc == 2 and not list(tmp_path.glob("*.mcap"))
    assert "no pair can be read" in err
    _pairs(tmp_path / "narrow", 1, (120, 100))  # 128 disparities (the default) > 100 px
    rc, _, err = _run(capsys, "--path", str(tmp_path / "narrow"), "-o", str(out))
    assert rc == 2 and "stereo.max_disp" in err and "100 px" in err
    assert not list(tmp_path.glob("*.mcap"))
    for p, data in junk.items():
        p.write_bytes(data)
    rc, s, err = _run(capsys, "--path", str(folder), "-o", str(out), "--set", "stereo.max_disp=32")
    assert rc == 0, err
    assert s["frames_recorded"] == 2 and s["files"] == [str(out)]
    assert open_recording(out).message_counts()[LEFT_IMAGE] == 2


class _FailsAfter(SourceDefaults):
    """A finite camera that delivers ``good`` frames and then fails (a disk of pairs that
    goes away): the run ends with its error, after frames were recorded."""

    name = "failing"
    live = False
    calibrated = False

    def __init__(self, size: tuple[int, int], good: int) -> None:
        self.size = size
        self.calibration = PinholeRig.default(size)
        self.good = good
        self._i = 0
        rng = np.random.default_rng(1)
        self._img = rng.integers(0, 256, size, dtype=np.uint8)

    def open(self) -> None:
        self._i = 0

    def read(
        self,
        left: np.ndarray,
        right: np.ndarray,
        timeout_s: float,
        colour: np.ndarray | None = None,
    ) -> FrameInfo | None:
        check_buffers(self.size, left, right, colour)
        if self._i >= self.good:
            raise SourceError("failing:", "the pairs are gone")
        left[...] = self._img
        right[...] = np.roll(self._img, -SHIFT, axis=1)  # right[x - d] = left[x]
        if colour is not None:
            colour[...] = left[:, :, None]
        self._i += 1
        return FrameInfo(1_000_000_000 * self._i, self._i)

    def close(self) -> None:
        pass


def test_a_run_that_recorded_frames_keeps_its_file_when_it_fails(tmp_path: Path) -> None:
    cfg = with_overrides(Config(), {"stereo.cost": "census", "stereo.max_disp": 32})
    out = tmp_path / "kept.mcap"
    args = argparse.Namespace(quiet=True)
    with pytest.raises(SourceError, match="the pairs are gone"):
        _build_and_run(cfg, args, frames=None, duration=None, output=out, record=True,
                       source=_FailsAfter((120, 160), good=2))  # fmt: skip
    assert open_recording(out).message_counts()[LEFT_IMAGE] == 2
    # and one that failed at its first read leaves nothing
    with pytest.raises(SourceError, match="the pairs are gone"):
        _build_and_run(cfg, args, frames=None, duration=None, output=tmp_path / "none.mcap",
                       record=True, source=_FailsAfter((120, 160), good=0))  # fmt: skip
    assert sorted(p.name for p in tmp_path.glob("*.mcap")) == ["kept.mcap"]
