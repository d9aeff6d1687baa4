"""MAVLink 2 signing set-up: the key file and the persisted outgoing timestamp.

The key is 32 bytes, stored raw or as 64 hex digits, in a file only its owner may read
(mode 0600 or 0400): anything else is refused, so a key that leaked into a world-readable
file stops the vehicle link from starting rather than going on quietly.

Timestamps are MAVLink's: 10 µs units since 2015-01-01 UTC. The outgoing timestamp must
never go back, also across restarts on a companion computer without a real-time clock,
so it is written to a small file and restarted at ``max(saved + margin, wall clock)``.
"""

from __future__ import annotations

import os
import stat
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from firmware_interface.common.files import write_text_atomic
from firmware_interface.mavlink.errors import SigningKeyError

KEY_BYTES = 32
EPOCH_2015_S = 1_420_070_400
UNITS_PER_S = 100_000
# messages sent between two saves advance the stamp by one each; a minute of margin
# covers far more than that and is still accepted by peers (they allow 1 min skew back)
RESTART_MARGIN = 60 * UNITS_PER_S


def load_key(path: str | os.PathLike[str]) -> bytes:
    """The 32-byte key from ``path``; SigningKeyError when missing, too open or malformed."""
    p = Path(path)
    try:
        st = p.stat()
        data = p.read_bytes()
    except OSError as exc:
        raise SigningKeyError(str(p), f"cannot be read ({exc.strerror or exc})") from exc
    if not stat.S_ISREG(st.st_mode):
        raise SigningKeyError(str(p), "is not a regular file")
    mode = stat.S_IMODE(st.st_mode)
    if mode & 0o077:
        raise SigningKeyError(str(p), f"mode is {mode:04o}; it must be 0600 (chmod 600 {p})")
    if len(data) == KEY_BYTES:
        return data
    text = data.strip()
    if len(text) == 2 * KEY_BYTES:
        try:
            return bytes.fromhex(text.decode("ascii"))
        except (UnicodeDecodeError, ValueError):
            pass
    raise SigningKeyError(str(p), f"must hold {KEY_BYTES} bytes (raw or 64 hex digits)")


def wall_timestamp(now_s: float) -> int:
    """MAVLink signing timestamp for a Unix time (10 µs units since 2015)."""
    return max(0, int((now_s - EPOCH_2015_S) * UNITS_PER_S))


class TimestampStore:
    """The last outgoing signing timestamp, in a small text file written atomically."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)

    def load(self) -> int | None:
        try:
            return int(self.path.read_text().strip())
        except (OSError, ValueError):
            return None

    def save(self, timestamp: int) -> None:
        write_text_atomic(self.path, f"{int(timestamp)}\n")

    def initial(self, wall_clock: Callable[[], float] = time.time) -> int:
        """Where to start after a restart: never behind what was sent before."""
        saved = self.load()
        now = wall_timestamp(wall_clock())
        return now if saved is None else max(now, saved + RESTART_MARGIN)


@dataclass(frozen=True, slots=True)
class SigningSetup:
    """Signing for one link. ``allow_unsigned_telemetry``: accept unsigned non-command
    messages (an autopilot that does not sign); unsigned or wrongly signed COMMAND_LONG /
    COMMAND_INT are always refused and counted."""

    key: bytes
    timestamp_store: TimestampStore
    allow_unsigned_telemetry: bool = True
    link_id: int = 0
    save_period_s: float = 10.0

    def __post_init__(self) -> None:
        if len(self.key) != KEY_BYTES:
            raise ValueError(f"signing key must be {KEY_BYTES} bytes, got {len(self.key)}")
        if not 0 <= self.link_id <= 255:
            raise ValueError(f"link_id must be 0..255, got {self.link_id}")

    @classmethod
    def from_files(
        cls,
        key_path: str | os.PathLike[str],
        timestamp_path: str | os.PathLike[str] | None = None,
        **kw: object,
    ) -> SigningSetup:
        """Key from ``key_path`` (0600); timestamps beside it unless told otherwise."""
        key = load_key(key_path)
        ts_path = Path(timestamp_path) if timestamp_path else Path(f"{key_path}.timestamp")
        return cls(key, TimestampStore(ts_path), **kw)  # type: ignore[arg-type]
