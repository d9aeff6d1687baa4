"""The ``auv-edge`` command: the parser and the error policy; every sub-command lives in a
module of ``edge/commands/`` (``COMMAND_MODULES``; ``stereo``, ``eval`` and ``demo`` in
``edge.commands.matching``).

Every expected failure (bad input, bad option) is one line on stderr and exit status 2.
A SIGINT or SIGTERM that interrupts a command (``run`` only during its set-up: once running,
it ends cleanly and exits 0) is one line too, and exit status 128 + the signal's number.
"""

from __future__ import annotations

import argparse
import importlib
import signal
import sys
from collections.abc import Sequence

from edge import __version__
from edge.core.errors import EdgeError

EXIT_USAGE = 2
# sub-commands that live beside their subsystem (see edge/commands/__init__.py)
COMMAND_MODULES: tuple[str, ...] = (
    "edge.commands.matching",
    "edge.commands.runtime",
    "edge.commands.calibration",
    "edge.commands.log",
    "edge.commands.projector",
    "edge.commands.live",
    "edge.commands.doctor",
    "edge.commands.batch",
    "edge.commands.measure",
)


class _Parser(argparse.ArgumentParser):
    """argparse that reports a usage error as one line (and exit status 2)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n")


def _register_modules(sub: argparse._SubParsersAction) -> None:
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="auv-edge", description="On-board dense 3-D vision for AUVs.")
    p.add_argument("--version", action="version", version=f"auv-edge {__version__}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    _register_modules(sub)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    handler = args.handler
    try:
        return handler(args)
    except EdgeError as exc:
        print(f"auv-edge {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except OSError as exc:  # e.g. an output folder that does not exist, a full disk
        print(f"auv-edge {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt as exc:  # Ctrl-C, or edge.commands.runtime.Interrupted
        signum = int(getattr(exc, "signum", signal.SIGINT))
        print(f"auv-edge {args.command}: interrupted ({signal.Signals(signum).name})",
              file=sys.stderr)  # fmt: skip
        return 128 + signum


if __name__ == "__main__":
    sys.exit(main())
