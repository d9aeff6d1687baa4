"""The one progress line of the long commands (``auv-edge run`` / ``replay``, ``batch``), on
stderr, drawn by tqdm (the only user of tqdm: an import-linter contract says so).

    [#########.....................]  30% TEXT        the fraction done known
    TEXT                                              not known (a run without --frames)

On a terminal the line is redrawn in place at each update (tqdm: a carriage return, the line
cut to the terminal's width at the start, the rest of a longer line before it blanked), ended with a
newline by :meth:`ProgressLine.close`. Anywhere else (a pipe, a file, journald) each update is
a line of its own, at most one every ``every_s`` seconds, cut to ``width`` characters.
``quiet``: nothing at all.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from typing import TextIO

from tqdm import tqdm

BAR_FORMAT = "[{bar:30}] {percentage:3.0f}% {desc}"  # {desc}: the caller's text
TEXT_FORMAT = "{desc}"
BAR_CHARS = ".#"  # 30 cells, '#' for each whole 1/30 done, '.' for the rest


class _Bar(tqdm):
    monitor_interval = 0  # no monitor thread: the line is redrawn only when the caller updates


class ProgressLine:
    """One status line on ``file`` (default: stderr at construction). See the module doc."""

    def __init__(
        self,
        *,
        quiet: bool = False,
        every_s: float = 0.0,
        width: int | None = None,
        file: TextIO | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.file = file if file is not None else sys.stderr
        self.quiet, self.every_s, self.width, self.clock = quiet, every_s, width, clock
        self.tty = self.file.isatty()
        self._bar: _Bar | None = None
        self._last: float | None = None

    def update(self, frac: float | None, text: str) -> None:
        """Show ``text``, after a bar of ``frac`` (0..1, clipped) unless it is None."""
        if self.quiet:
            return
        fmt = TEXT_FORMAT if frac is None else BAR_FORMAT
        done = 0.0 if frac is None else min(1.0, max(0.0, frac))
        if self.tty:
            if self._bar is None:  # drawn first here, with the first values
                self._bar = _Bar(
                    total=1.0, initial=done, desc=text, bar_format=fmt, ascii=BAR_CHARS,
                    file=self.file, mininterval=0.0, leave=True,
                    nrows=20,  # one line at position 0: never hidden, whatever rows a pty claims
                )  # fmt: skip
                return
            bar = self._bar
            bar.n, bar.bar_format = done, fmt
            bar.set_description_str(text, refresh=False)
            bar.refresh()
            return
        now = self.clock()
        if self._last is not None and now - self._last < self.every_s:
            return
        self._last = now
        line = _Bar.format_meter(
            done, 1.0, 0.0, prefix=text, bar_format=fmt, ascii=BAR_CHARS
        )  # the same formatter as the terminal's line
        self.file.write((line if self.width is None else line[: self.width]) + "\n")
        self.file.flush()

    def close(self) -> None:
        """End a terminal's line with a newline (nothing if none was drawn)."""
        if self._bar is not None:
            self._bar.close()
            self._bar = None


__all__ = ["BAR_FORMAT", "ProgressLine"]
