"""The projector's error family (firmware_interface never imports edge, so it has its own).

::

    ProjectorError                 base: everything the projector package raises on purpose
    ├── ProjectorProtocolError     (codec.py) bytes or a field that break SPEC.md
    ├── ProjectorTimeout           no valid reply after every retry
    ├── ProjectorNack              the firmware refused a command (carries the NACK code)
    ├── ProjectorLinkDown          the serial device is absent, unplugged or failing
    └── ProjectorVersionError      host and firmware share no protocol version

Each class composes its message from its fields. ``edge`` translates the family into its
own ``EdgeError`` tree (``edge.commands.projector``).
"""

from __future__ import annotations


class ProjectorError(Exception):
    """Base class of every error the projector package raises on purpose."""


class ProjectorTimeout(ProjectorError):
    """A request got no valid reply after ``attempts`` sends (``waited_s`` in total)."""

    def __init__(self, request: str, attempts: int, waited_s: float) -> None:
        self.request = request
        self.attempts = attempts
        self.waited_s = waited_s
        super().__init__(
            f"projector did not answer {request} after {attempts} attempts ({waited_s:.2f} s)"
        )


class ProjectorNack(ProjectorError):
    """The firmware answered NACK: ``code`` is a ``codec.NackCode`` value, ``name`` its name."""

    def __init__(self, request: str, code: int, name: str, detail: int = 0) -> None:
        self.request = request
        self.code = code
        self.name = name
        self.detail = detail
        super().__init__(f"projector refused {request}: {name} (code {code}, detail {detail})")


class ProjectorLinkDown(ProjectorError):
    """The serial device at ``url`` cannot be opened, or failed while in use."""

    def __init__(self, url: str, reason: str) -> None:
        self.url = url
        self.reason = reason
        super().__init__(f"projector link {url} is down: {reason}")


class ProjectorVersionError(ProjectorError):
    """No protocol version in both ``host`` and ``firmware`` (inclusive (min, max) ranges)."""

    def __init__(self, host: tuple[int, int], firmware: tuple[int, int]) -> None:
        self.host = host
        self.firmware = firmware
        super().__init__(
            f"projector protocol mismatch: host speaks {host[0]}..{host[1]}, "
            f"firmware speaks {firmware[0]}..{firmware[1]}"
        )
