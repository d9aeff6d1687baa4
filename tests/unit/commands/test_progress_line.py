"""edge.commands.progress: the one progress line (tqdm), and the two commands that draw it."""

from __future__ import annotations

import io
import re
import threading
from types import SimpleNamespace

import pytest

from edge.commands.progress import ProgressLine


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def old_bar(frac: float) -> str:
    """The hand-written bar both commands drew before tqdm (kept here as the reference)."""
    k = int(30 * frac)
    return "[" + "#" * k + "." * (30 - k) + f"] {100 * frac:3.0f}% "


@pytest.mark.parametrize("frac", [0.0, 1 / 30, 0.123, 0.5, 29.9 / 30, 1.0])
def test_the_bar_is_the_one_the_commands_drew(frac: float) -> None:
    out = io.StringIO()
    ProgressLine(file=out).update(frac, "12 frames  3.00 fps")
    assert out.getvalue() == old_bar(frac) + "12 frames  3.00 fps\n"


def test_off_a_terminal_one_line_per_update_at_most_every_s() -> None:
    out, now = io.StringIO(), [100.0]
    line = ProgressLine(file=out, every_s=10.0, width=12, clock=lambda: now[0])
    for t, text in ((100.0, "first"), (105.0, "skipped"), (110.0, "x" * 40), (111.0, "no")):
        now[0] = t
        line.update(None, text)  # no fraction known: the text alone
    line.close()  # nothing to end off a terminal
    assert out.getvalue() == "first\n" + "x" * 12 + "\n"


def test_on_a_terminal_the_line_is_redrawn_in_place_and_ended_once() -> None:
    term = Terminal()
    line = ProgressLine(file=term, every_s=10.0)  # every_s is for logs, not a terminal
    assert term.getvalue() == ""  # nothing before the first update
    line.update(0.5, "a long first text")
    line.update(1.0, "done")
    line.close()
    draws = term.getvalue().split("\r")
    assert draws[1].rstrip() == old_bar(0.5) + "a long first text"
    assert draws[2].startswith(old_bar(1.0) + "done")
    assert len(draws[2]) >= len(draws[1])  # the rest of the longer line blanked
    assert term.getvalue().endswith("\n") and term.getvalue().count("\n") == 1
    assert not [t for t in threading.enumerate() if type(t).__name__ == "TMonitor"]


def test_quiet_and_unused_lines_write_nothing() -> None:
    term = Terminal()
    q = ProgressLine(file=term, quiet=True)
    q.update(0.5, "x")
    q.close()
    ProgressLine(file=term).close()
    assert term.getvalue() == ""


def test_run_and_batch_lines_are_unchanged(capsys: pytest.CaptureFixture[str]) -> None:
    from edge.commands.batch import _Progress as BatchProgress
    from edge.commands.runtime import _Progress as RunProgress

    run = RunProgress(10, None, quiet=False)
    health = {"fps": 2.5, "latency_ms": {"total": 120.4}, "rss_mb": 300.2, "faults": {}}
    run(SimpleNamespace(frames_processed=3), health)
    run(SimpleNamespace(frames_processed=4), health)  # within 10 s: not logged
    run.done()
    faulty = RunProgress(None, None, quiet=False)
    faulty(SimpleNamespace(frames_processed=7), {"faults": {"camera": "no frame"}})
    batch = BatchProgress(quiet=False)
    batch(1, 4, 3, 12)
    batch(4, 4, 12, 12)
    batch.line.close()
    lines = capsys.readouterr().err.splitlines()
    assert lines[:3] == [
        "[#########.....................]  30% 3 frames  2.50 fps  120 ms  rss 300 MB",
        "7 frames  0.00 fps  -  rss 0 MB  FAULT camera: no frame",
        "[#######.......................]  25%  ranges 1/4  frames 3/12  0.00 frames/s",
    ]
    assert re.fullmatch(r"\[#{30}\] 100%  ranges 4/4  frames 12/12  \d+\.\d\d frames/s", lines[3])
    assert len(lines) == 4
