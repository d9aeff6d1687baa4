"""The job's manifest: ``OUTDIR/manifest.json``, the one record of what is done.

    {"version": 1,
     "ranges": {"<recording>/<range>": {"input_digest", "config_digest", "output", "frames",
                                        "first", "identical", "different", "no_recorded",
                                        "valid_ratio_sum", "target_range_m": [...]}},
     "recordings": {"<recording>": {"output", "frames", "ranges": [...keys],
                                    "config_digest"}}}

A range is done when its entry has the range's input and config digests and its output
folder exists; anything else is redone. Only the job's driver writes it, after each range:
to a temporary file, fsynced, renamed over the old one, the folder fsynced
(``firmware_interface.common.files``), so a crash leaves the old manifest or the new one, never
half of one.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from edge.core.errors import FormatError
from firmware_interface.common.files import atomic_text

VERSION = 1


class Manifest:
    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self.data: dict[str, Any] = {"version": VERSION, "ranges": {}, "recordings": {}}
        if self.path.exists():
            try:
                data = json.loads(self.path.read_text(encoding="utf-8"))
            except ValueError as exc:
                raise FormatError(str(self.path), f"not a manifest: {exc}") from exc
            if not isinstance(data, dict) or data.get("version") != VERSION:
                raise FormatError(str(self.path), f"manifest version is not {VERSION}")
            self.data.update(data)

    @property
    def ranges(self) -> dict[str, dict[str, Any]]:
        return self.data["ranges"]

    @property
    def recordings(self) -> dict[str, dict[str, Any]]:
        return self.data["recordings"]

    def done(self, key: str, input_digest: str, config_digest: str) -> dict[str, Any] | None:
        """The range's entry when it is done with these digests (and its output is there)."""
        e = self.ranges.get(key)
        if e is None or e.get("input_digest") != input_digest:
            return None
        if e.get("config_digest") != config_digest:
            return None
        out = self.path.parent / str(e.get("output", ""))
        return e if e.get("output") and out.exists() else None

    def save(self) -> None:
        with atomic_text(self.path) as f:
            json.dump(self.data, f, indent=1, sort_keys=True)


__all__ = ["VERSION", "Manifest"]
