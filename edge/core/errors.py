"""The one error hierarchy of auv-edge.

::

    EdgeError                      base: everything auv-edge raises on purpose
    ├── InputError                 bad input from a user or a file
    │   ├── ImageReadError         an image file is missing or cannot be decoded
    │   ├── ShapeMismatchError     two images (or an image and a map) differ in size
    │   ├── FormatError            a file is in a wrong or corrupt format (PFM, meta.json, ...)
    │   └── ModelError             a model file is missing, corrupt or not what its card says
    └── ConfigError                an option or config value is out of range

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
