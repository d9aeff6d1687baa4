"""Errors of the MAVLink adapter. firmware_interface never imports edge, so edge.control
translates these into the EdgeError hierarchy (``raise LinkError(...) from exc``)."""

from __future__ import annotations


class MavlinkError(Exception):
    """Base class of everything this package raises on purpose."""


class MavlinkUrlError(MavlinkError, ValueError):
    def __init__(self, url: str, reason: str) -> None:
        self.url = url
        self.reason = reason
        super().__init__(f"MAVLink URL {url!r}: {reason}")


class MavlinkUnavailableError(MavlinkError):
    """pymavlink (or pyserial for serial links) is not installed."""

    def __init__(self, package: str, exc: BaseException) -> None:
        self.package = package
        super().__init__(f"{package} is needed for the MAVLink link but cannot be imported: {exc}")


class MavlinkIOError(MavlinkError):
    def __init__(self, url: str, reason: str) -> None:
        self.url = url
        self.reason = reason
        super().__init__(f"MAVLink link {url}: {reason}")


class SigningKeyError(MavlinkError):
    def __init__(self, path: str, reason: str) -> None:
        self.path = path
        self.reason = reason
        super().__init__(f"signing key {path}: {reason}")
