"""firmware_interface.common.files: the one atomic whole-file write (temporary file, fsync,
replace, fsync of
the folder), and the writers that use it."""

from __future__ import annotations

import errno
import json
import math
import os
import stat
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from firmware_interface.common.files import (
    atomic_binary,
    atomic_path,
    atomic_text,
    fsync_dir,
    write_bytes_atomic,
    write_text_atomic,
)

REAL_FSYNC = os.fsync
REAL_REPLACE = os.replace
REPO = Path(__file__).resolve().parents[3]


class Spy:
    """Notes every fsync (a folder or a file, by inode) and replace, in order; both really run."""

    def __init__(self, monkeypatch: pytest.MonkeyPatch) -> None:
        self.events: list[tuple[str, int, int]] = []
        monkeypatch.setattr(os, "fsync", self.fsync)
        monkeypatch.setattr(os, "replace", self.replace)

    def fsync(self, fd: int) -> None:
        st = os.fstat(fd)
        kind = "fsync-dir" if stat.S_ISDIR(st.st_mode) else "fsync-file"
        self.events.append((kind, st.st_dev, st.st_ino))
        REAL_FSYNC(fd)

    def replace(self, src: str | os.PathLike[str], dst: str | os.PathLike[str]) -> None:
        st = os.stat(src)
        self.events.append(("replace", st.st_dev, st.st_ino))
        REAL_REPLACE(src, dst)

    def durable(self, path: Path) -> bool:
        """``path``'s file was fsynced, then renamed into place, then its folder fsynced."""
        st, folder = os.stat(path), os.stat(path.parent)
        file_ = ("fsync-file", st.st_dev, st.st_ino)
        moved = ("replace", st.st_dev, st.st_ino)
        if file_ not in self.events or moved not in self.events:
            return False
        i, j = self.events.index(file_), self.events.index(moved)
        return i < j and ("fsync-dir", folder.st_dev, folder.st_ino) in self.events[j + 1 :]


def litter(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.endswith(".tmp"))


def test_writes_text_and_bytes_durably(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    spy = Spy(monkeypatch)
    t, b = tmp_path / "a.txt", tmp_path / "b.bin"
    write_text_atomic(t, "één\nline\r\n")
    write_bytes_atomic(b, b"\x00\x01")
    assert t.read_bytes() == "één\nline\r\n".encode()  # UTF-8, newlines as given
    assert b.read_bytes() == b"\x00\x01"
    assert spy.durable(t) and spy.durable(b)
    with atomic_text(t) as f:
        json.dump({"k": 1}, f)
    assert json.loads(t.read_text()) == {"k": 1} and spy.durable(t)
    assert litter(tmp_path) == []
    assert stat.S_IMODE(t.stat().st_mode) == 0o666 & ~_umask()  # as open() makes a file


def _umask() -> int:
    old = os.umask(0)
    os.umask(old)
    return old


@pytest.mark.parametrize("where", ["in the block", "fsync of the file", "replace"])
def test_a_failure_before_the_replace_leaves_the_old_file_and_no_litter(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, where: str
) -> None:
    path = tmp_path / "state.json"
    path.write_text("old")

    def boom(*_a: object) -> None:
        raise OSError(errno.EIO, "injected")

    if where == "fsync of the file":
        monkeypatch.setattr(os, "fsync", boom)
    elif where == "replace":
        monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(OSError, match="injected"), atomic_binary(path) as f:
        f.write(b"new, written in full")
        if where == "in the block":
            boom()
    assert path.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["state.json"]


def test_the_folder_fsync_error_is_raised_after_the_replace(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = tmp_path / "x"

    def fail_dirs(fd: int) -> None:
        if stat.S_ISDIR(os.fstat(fd).st_mode):
            raise OSError(errno.EIO, "folder")
        REAL_FSYNC(fd)

    monkeypatch.setattr(os, "fsync", fail_dirs)
    with pytest.raises(OSError, match="folder"):
        write_text_atomic(path, "new")
    assert path.read_text() == "new" and litter(tmp_path) == []  # in place, not called durable


@pytest.mark.parametrize(("code", "raises"), [(errno.EINVAL, False), (errno.ENOTSUP, False),
                                              (errno.EIO, True)])  # fmt: skip
def test_fsync_dir_tolerates_only_a_file_system_that_refuses_it(
    tmp_path: Path, code: int, raises: bool
) -> None:
    def refuse(_fd: int) -> None:
        raise OSError(code, os.strerror(code))

    if raises:
        with pytest.raises(OSError):
            fsync_dir(tmp_path, refuse)
    else:
        fsync_dir(tmp_path, refuse)


def test_atomic_path_for_a_writer_that_wants_a_name(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    spy = Spy(monkeypatch)
    path = tmp_path / "clip.npy"
    with atomic_path(path) as tmp:
        assert tmp.parent == tmp_path and tmp.name.startswith(".clip.npy.")
        m = np.lib.format.open_memmap(tmp, "w+", np.uint8, (2, 3))
        m[:] = 7
        m.flush()
        del m
    assert np.load(path).tolist() == [[7] * 3] * 2 and spy.durable(path)
    with pytest.raises(FileNotFoundError), atomic_path(path):
        pass  # made nothing: an error, and the old file stays
    assert np.load(path).shape == (2, 3) and litter(tmp_path) == []


# --------------------------------------------------------------- the writers that use it


def _index_store(p: Path) -> None:
    from edge.control.vehicle_link import ImageIndexStore

    s = ImageIndexStore(p)
    s.save(41)
    assert s.load() == 41


def _timestamp_store(p: Path) -> None:
    from firmware_interface.mavlink.signing import TimestampStore

    TimestampStore(p).save(123)
    assert p.read_text() == "123\n"


def _manifest(p: Path) -> None:
    from edge.fleet.manifest import Manifest

    m = Manifest(p)
    m.ranges["a/0"] = {"output": "x"}
    m.save()
    assert Manifest(p).ranges == {"a/0": {"output": "x"}}


def _summary_csv(p: Path) -> None:
    from edge.fleet.job import SUMMARY_FIELDS, _write_csv

    _write_csv(p, [dict.fromkeys(SUMMARY_FIELDS, "1")])
    assert p.read_text().splitlines()[0] == ",".join(SUMMARY_FIELDS)


def _calibration(p: Path) -> None:
    from edge.geometry.calibration import Band, CalibrationSet, read_calibration, write_calibration

    k, eye = np.array([[500.0, 0, 32], [0, 500, 24], [0, 0, 1]]), np.eye(3)
    p1 = np.hstack([k, np.zeros((3, 1))])
    band = Band(
        distance_m=1.0, min_depth_m=0.0, max_depth_m=math.inf, K1=k, D1=np.zeros(5), K2=k,
        D2=np.zeros(5), R=eye, T=np.array([-0.1, 0, 0]), R1=eye, R2=eye, P1=p1, P2=p1,
        Q=np.eye(4), reprojection_error_px=0.1,
    )  # fmt: skip
    write_calibration(p, CalibrationSet((64, 48), (band,)))
    assert read_calibration(p).image_size == (64, 48)


WRITERS: dict[str, Callable[[Path], None]] = {
    "ImageIndexStore.save": _index_store,
    "TimestampStore.save": _timestamp_store,
    "Manifest.save": _manifest,
    "fleet summary.csv": _summary_csv,
    "write_calibration": _calibration,
}


@pytest.mark.parametrize("name", sorted(WRITERS))
def test_each_writer_writes_durably_and_leaves_no_litter(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, name: str
) -> None:
    path = tmp_path / "out"
    spy = Spy(monkeypatch)
    WRITERS[name](path)
    assert spy.durable(path), spy.events
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_no_hand_written_atomic_write_is_left() -> None:
    """Every rename-into-place is the helper's: a new ``os.replace`` / ``os.rename`` elsewhere
    is a second, hand-written atomic write (or an exception to list here, with its reason)."""
    allowed = {
        "firmware_interface/common/files.py",
        "edge/fleet/work.py",  # a folder renamed into place (a range's part), then fsync_dir
        "firmware_interface/projector/emulator.py",  # a symlink swapped, not a file written
        "bench/calibration.py",  # a cache folder renamed into place (Path.rename)
        "bench/sizes.py",  # the same: its board sets' cache folders
    }
    found = set()
    for top in ("edge", "firmware_interface", "bench", "models"):
        for src in (REPO / top).rglob("*.py"):
            text = src.read_text(encoding="utf-8")
            if "os.replace(" in text or "os.rename(" in text or ".rename(" in text:
                found.add(src.relative_to(REPO).as_posix())
    assert found <= allowed, sorted(found - allowed)
    assert "firmware_interface/common/files.py" in found
