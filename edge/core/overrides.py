"""``--set KEY=VALUE`` on every command line: dotted config keys and their TOML values.

    parse_overrides(["stereo.cost=census", "stereo.max_disp=64"])
    # {"stereo.cost": "census", "stereo.max_disp": 64}  -> edge.core.config.with_overrides

A value is read as TOML (``true``, ``2.5``, ``"text"``, ``[1, 2]``); one that is not TOML
(a bare word) is taken as the string it is. The keys are checked where they are applied
(:func:`edge.core.config.with_overrides` names an unknown one).
"""

from __future__ import annotations

import sys
from collections.abc import Iterable
from typing import Any

from edge.core.errors import ConfigError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib


def _value(text: str) -> Any:
    """``text`` as a TOML value, or ``text`` itself when it is not one (a bare word)."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def parse_overrides(items: Iterable[str]) -> dict[str, Any]:
    """``KEY=VALUE`` strings as ``{dotted key: value}`` (a later key wins); ConfigError
    naming the item when it has no ``=`` or no key."""
    out = {}
    for item in items:
        key, sep, val = item.partition("=")
        if not sep or not key:
            raise ConfigError(item, "--set takes KEY=VALUE (e.g. stereo.cost=census)")
        out[key.strip()] = _value(val.strip())
    return out


__all__ = ["parse_overrides"]
