"""Whole-file writes that survive a crash or a power cut: ``path`` holds either its old content
or the complete new one, never a part, and a failed write leaves no temporary file behind.

    write_text_atomic(path, text)            # or write_bytes_atomic(path, data)
    with atomic_text(path) as f:             # a writer that streams into a file object
        json.dump(doc, f)                    # (atomic_binary for bytes: an MCAP Writer)
    with atomic_path(path) as tmp:           # a writer that wants a name (numpy's open_memmap)
        write_somehow(tmp)

The steps, in one place: a temporary file ``.NAME.XXXXXXXX.tmp`` created (exclusively) in
``path``'s folder, so that the rename stays on one file system; written, flushed and fsync(2)ed;
``os.replace``d over ``path``; then the folder fsync(2)ed, so that the new name survives a power
cut with the data. An exception before the replace removes the temporary file and leaves
``path`` as it was. An error of the folder's fsync (other than a file system that refuses it,
see :func:`fsync_dir`) is raised after the replace: the new file is in place but must not be
reported durable.

Text is UTF-8. Whole files only: a file that is appended to while it is being made (an MCAP
recording) has its own durability logic (``edge.log.recorder``).
"""

from __future__ import annotations

import contextlib
import errno
import os
import uuid
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO, Any, BinaryIO, TextIO, cast

StrPath = str | os.PathLike[str]


def fsync_dir(directory: StrPath, fsync: Callable[[int], None] | None = None) -> None:
    """fsync(2) a folder, so that a new name in it survives a power cut. A file system that
    refuses fsync on a folder (EINVAL, ENOTSUP) is tolerated; any other error (EIO) raises:
    what was renamed there must not be reported durable. ``fsync``: a seam for tests
    (default ``os.fsync``, looked up at the call)."""
    fd = os.open(directory, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    try:
        (fsync or os.fsync)(fd)
    except OSError as exc:
        if exc.errno not in (errno.EINVAL, errno.ENOTSUP):
            raise
    finally:
        os.close(fd)


def temp_name(path: StrPath) -> Path:
    """A fresh hidden name beside ``path`` (``.NAME.XXXXXXXX.tmp``) for its temporary file."""
    p = Path(path)
    return p.with_name(f".{p.name}.{uuid.uuid4().hex[:8]}.tmp")


def _commit(tmp: Path, dst: Path) -> None:
    os.replace(tmp, dst)
    fsync_dir(dst.parent)


@contextlib.contextmanager
def _atomic_open(path: StrPath, binary: bool, newline: str | None) -> Iterator[IO[Any]]:
    dst = Path(path)
    tmp = temp_name(dst)
    try:
        if binary:
            f: IO[Any] = open(tmp, "xb")
        else:
            f = open(tmp, "x", encoding="utf-8", newline=newline)
        with f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        _commit(tmp, dst)
    finally:
        tmp.unlink(missing_ok=True)  # gone after the replace; the litter of a failure


def atomic_text(
    path: StrPath, *, newline: str | None = None
) -> contextlib.AbstractContextManager[TextIO]:
    """A UTF-8 text file open on a temporary name beside ``path``; it replaces ``path`` when
    the block ends without an exception (see the module doc). ``newline`` as for ``open``."""
    return cast("contextlib.AbstractContextManager[TextIO]", _atomic_open(path, False, newline))


def atomic_binary(path: StrPath) -> contextlib.AbstractContextManager[BinaryIO]:
    """A binary file open on a temporary name beside ``path``; it replaces ``path`` when the
    block ends without an exception (see the module doc)."""
    return cast("contextlib.AbstractContextManager[BinaryIO]", _atomic_open(path, True, None))


def write_text_atomic(path: StrPath, text: str) -> None:
    """``path`` holds ``text`` (UTF-8, newlines as given), or what it held before."""
    with atomic_text(path, newline="") as f:
        f.write(text)


def write_bytes_atomic(path: StrPath, data: bytes) -> None:
    """``path`` holds ``data``, or what it held before."""
    with atomic_binary(path) as f:
        f.write(data)


@contextlib.contextmanager
def atomic_path(path: StrPath) -> Iterator[Path]:
    """A temporary name beside ``path`` for a writer that creates a file by name; when the
    block ends without an exception, the file made there is fsync(2)ed and replaces ``path``
    (see the module doc). FileNotFoundError if the block made no file."""
    dst = Path(path)
    tmp = temp_name(dst)
    try:
        yield tmp
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        _commit(tmp, dst)
    finally:
        tmp.unlink(missing_ok=True)


__all__ = [
    "atomic_binary",
    "atomic_path",
    "atomic_text",
    "fsync_dir",
    "temp_name",
    "write_bytes_atomic",
    "write_text_atomic",
]
