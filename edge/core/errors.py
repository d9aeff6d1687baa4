"""The one error hierarchy of auv-edge.

::

    EdgeError                      base: everything auv-edge raises on purpose
    ├── InputError                 bad input from a user or a file
    │   ├── ImageReadError         an image file is missing or cannot be decoded
    │   ├── ShapeMismatchError     two images (or an image and a map) differ in size
    │   ├── FormatError            a file is in a wrong or corrupt format (PFM, meta.json, ...)
    │   │   └── TruncatedRecordingError  an MCAP recording cut short (no footer/index)
    │   ├── CalibrationError       calibration input cannot give a calibration (few detections, ...)
    │   └── ModelError             a model file is missing, corrupt or not what its card says
    ├── ConfigError                an option or config value is out of range
    ├── LinkError                  a device link (MAVLink, serial) cannot be opened or broke
    ├── FleetError                 a batch job's range failed for good (edge.fleet)
    └── DeviceError                a device answered but refused, timed out or mismatched
        └── ProjectorFault         the pattern projector: NACK, no answer, protocol version

Each subclass composes its own message from its fields, so callers raise with facts,
not prose. Kernels (edge.stereo) raise only ValueError; adapters translate vendor errors
with ``raise XError(...) from exc``. The CLI prints ``str(err)`` on one line and exits 2.
"""

from __future__ import annotations


class EdgeError(Exception):
    """Base class of every error auv-edge raises on purpose."""


class InputError(EdgeError):
    """Bad input from a user or a file."""


class ImageReadError(InputError):
    def __init__(self, path: str, reason: str = "cannot be read or decoded") -> None:
        self.path = path
        self.reason = reason
        super().__init__(f"{path}: {reason}")


class ShapeMismatchError(InputError):
    def __init__(self, what: str, shape_a: tuple[int, ...], shape_b: tuple[int, ...]) -> None:
        self.shape_a = shape_a
        self.shape_b = shape_b
        super().__init__(
            f"{what}: sizes differ ({shape_a[1]}x{shape_a[0]} vs {shape_b[1]}x{shape_b[0]})"
            if len(shape_a) >= 2 and len(shape_b) >= 2
            else f"{what}: shapes differ ({shape_a} vs {shape_b})"
        )


class FormatError(InputError):
    def __init__(self, path: str, reason: str) -> None:
        self.path = path
        self.reason = reason
        super().__init__(f"{path}: {reason}")


class CalibrationError(InputError):
    """Calibration images that cannot give a calibration: ``where`` names the band or file."""

    def __init__(self, where: str, reason: str) -> None:
        self.where = where
        self.reason = reason
        super().__init__(f"{where}: {reason}")


class TruncatedRecordingError(FormatError):
    """An MCAP recording that ends without its footer and index (kill -9, power loss)."""

    def __init__(self, path: str, detail: str = "no footer or index") -> None:
        self.detail = detail
        super().__init__(
            path,
            f"truncated MCAP recording ({detail}); index it with "
            f"`auv-edge recover {path} -o OUT.mcap`",
        )


class ModelError(InputError):
    """A model file is missing, unreadable, or its sha256 differs from the expected one."""

    def __init__(self, path: str, reason: str, expected_sha256: str | None = None) -> None:
        self.path = path
        self.reason = reason
        self.expected_sha256 = expected_sha256
        tail = f" (expected sha256 {expected_sha256})" if expected_sha256 else ""
        super().__init__(f"{path}: {reason}{tail}")


class ConfigError(EdgeError):
    def __init__(self, key: str, reason: str) -> None:
        self.key = key
        self.reason = reason
        super().__init__(f"{key}: {reason}")


class LinkError(EdgeError):
    """A device link (MAVLink URL, serial port) cannot be opened or failed."""

    def __init__(self, url: str, reason: str) -> None:
        self.url = url
        self.reason = reason
        super().__init__(f"{url}: {reason}")


class FleetError(EdgeError):
    """A range of a batch job (``where``: recording/range, or the cluster) failed for good:
    its retries are spent, or its output is not what it should hold."""

    def __init__(self, where: str, reason: str) -> None:
        self.where = where
        self.reason = reason
        super().__init__(f"batch {where}: {reason}")


class DeviceError(EdgeError):
    """A device on a working link refused a command, stopped answering, or is incompatible."""

    def __init__(self, device: str, reason: str) -> None:
        self.device = device
        self.reason = reason
        super().__init__(f"{device}: {reason}")


class ProjectorFault(DeviceError):
    """The pattern projector at ``url`` refused a command (NACK), did not answer, or speaks
    another protocol version."""

    def __init__(self, url: str, reason: str) -> None:
        super().__init__(f"projector {url}", reason)
