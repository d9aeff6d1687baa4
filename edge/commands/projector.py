"""``auv-edge projector status|on|off|set --port URL``: bench work on the pattern projector.

    auv-edge projector status --port URL           one JSON object (ProjectorStatus.as_dict)
    auv-edge projector on  --port URL [--intensity N] [--pattern ID] [--duration S]
    auv-edge projector set --port URL --intensity N [--pattern ID] [--duration S]
    auv-edge projector off --port URL

The firmware turns the output off when the host is silent for the keepalive time
(``--keepalive``, by default ``projector.keepalive_s``), so
``on`` (and ``set`` while the output is on) keep this process alive, sending keepalives and
printing one JSON status line per second, until Ctrl-C or ``--duration`` seconds; then they
turn the output off. ``set`` keeps the present on/off state and changes intensity/pattern.
Driver errors become one line: LinkError (port absent, unplugged) or ProjectorFault (NACK,
no answer, protocol mismatch), exit status 2.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Iterator
from contextlib import contextmanager

from edge.core.config import ProjectorConfig
from edge.core.errors import LinkError, ProjectorFault
from firmware_interface.projector import (
    ProjectorDriver,
    ProjectorError,
    ProjectorLinkDown,
    ProjectorStatus,
)
from firmware_interface.projector.driver import REPLY_TIMEOUT_S

_PROJECTOR = ProjectorConfig()  # the runtime's defaults are the bench command's too


def _pct(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not 0.0 <= v <= 100.0:
        raise argparse.ArgumentTypeError(f"must be within 0..100 %, got {v:g}")
    return v


def _pattern(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if not 0 <= v <= 255:
        raise argparse.ArgumentTypeError(f"must be within 0..255, got {v}")
    return v


def _seconds(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected seconds, got {text!r}") from None
    if not v > 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {v:g}")
    return v


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("projector", help="drive the pattern projector over serial (bench)")
    act = p.add_subparsers(dest="projector_action", required=True, parser_class=type(p))
    for name, help_ in (
        ("status", "print the projector's status as JSON"),
        ("on", "output on (held until Ctrl-C or --duration, then off)"),
        ("off", "output off"),
        ("set", "change intensity/pattern, keep on/off"),
    ):
        a = act.add_parser(name, help=help_)
        a.add_argument("--port", required=True, help="device path or pyserial URL")
        a.add_argument("--keepalive", type=_seconds, default=_PROJECTOR.keepalive_s,
                       help="firmware timeout (s)")  # fmt: skip
        a.add_argument("--timeout", type=_seconds, default=REPLY_TIMEOUT_S,
                       help="reply timeout (s)")  # fmt: skip
        if name in ("on", "set"):
            a.add_argument("--intensity", type=_pct, default=None if name == "set" else 100.0,
                           required=name == "set", help="0..100 %%")  # fmt: skip
            a.add_argument("--pattern", type=_pattern, default=None, help="pattern id")
            a.add_argument("--duration", type=_seconds, default=None, help="hold for S seconds")
        a.set_defaults(handler=_handlers[name])


@contextmanager
def _driver(args: argparse.Namespace) -> Iterator[ProjectorDriver]:
    """An open driver; projector errors translated to EdgeError (one line on the CLI)."""
    drv = ProjectorDriver(args.port, keepalive_s=args.keepalive, timeout_s=args.timeout,
                          max_timeout_s=max(args.timeout, 0.5))  # fmt: skip
    try:
        try:
            drv.open()
            yield drv
        finally:
            drv.close(turn_off=False)
    except ProjectorLinkDown as exc:
        raise LinkError(args.port, exc.reason) from exc
    except ProjectorError as exc:
        raise ProjectorFault(args.port, str(exc)) from exc


def _print(status: ProjectorStatus) -> None:
    print(json.dumps(status.as_dict(), sort_keys=True), flush=True)


def _cmd_status(args: argparse.Namespace) -> int:
    with _driver(args) as drv:
        _print(drv.refresh_status())
    return 0


def _cmd_off(args: argparse.Namespace) -> int:
    with _driver(args) as drv:
        st = drv.refresh_status()
        drv.set_output(False, st.intensity_pct, st.pattern_id)
        _print(drv.refresh_status())
    return 0


def _hold(drv: ProjectorDriver, duration_s: float | None) -> None:
    """Keep the output on (the driver's thread sends keepalives) and print status each second;
    turn the output off when done or interrupted."""
    t_end = None if duration_s is None else time.monotonic() + duration_s
    try:
        _print(drv.refresh_status())
        while t_end is None or time.monotonic() < t_end:
            time.sleep(min(1.0, max(0.0, (t_end or 1e18) - time.monotonic())))
            _print(drv.status())
    finally:
        drv.set_output(False, drv.status().intensity_pct, drv.status().pattern_id)


def _cmd_on(args: argparse.Namespace) -> int:
    with _driver(args) as drv:
        pattern = args.pattern if args.pattern is not None else drv.status().pattern_id
        drv.set_output(True, args.intensity, pattern)
        _hold(drv, args.duration)
    return 0


def _cmd_set(args: argparse.Namespace) -> int:
    with _driver(args) as drv:
        st = drv.refresh_status()
        pattern = args.pattern if args.pattern is not None else st.pattern_id
        drv.set_output(st.output_on, args.intensity, pattern)
        if st.output_on:
            _hold(drv, args.duration)
        else:
            _print(drv.refresh_status())
    return 0


_handlers = {"status": _cmd_status, "on": _cmd_on, "off": _cmd_off, "set": _cmd_set}
