"""edge.core.overrides.parse_overrides: ``--set KEY=VALUE`` as every command reads it."""

from __future__ import annotations

import pytest

from edge.core.config import Config, with_overrides
from edge.core.errors import ConfigError
from edge.core.overrides import parse_overrides


def test_values_are_toml_and_a_bare_word_is_a_string() -> None:
    got = parse_overrides([
        "stereo.cost=census", "stereo.max_disp=64", "camera.fps = 2.5",
        "live.enabled=true", 'camera.path="a b"', "mavlink.allowed_system_ids=[1, 2]",
        "mavlink.url=udpin:0.0.0.0:14550",
    ])  # fmt: skip
    assert got == {
        "stereo.cost": "census", "stereo.max_disp": 64, "camera.fps": 2.5,
        "live.enabled": True, "camera.path": "a b", "mavlink.allowed_system_ids": [1, 2],
        "mavlink.url": "udpin:0.0.0.0:14550",
    }  # fmt: skip
    assert type(got["stereo.max_disp"]) is int and type(got["live.enabled"]) is bool
    cfg = with_overrides(Config(), got)  # what the commands do next
    assert cfg.stereo.max_disp == 64 and cfg.mavlink.allowed_system_ids == (1, 2)


def test_a_later_key_wins_and_nothing_is_empty() -> None:
    assert parse_overrides(["a.b=1", "a.b=2"]) == {"a.b": 2}
    assert parse_overrides([]) == {}
    assert parse_overrides(["a.b="]) == {"a.b": ""}


@pytest.mark.parametrize("item", ["stereo.cost", "=census", ""])
def test_an_item_without_key_or_equals_is_named(item: str) -> None:
    with pytest.raises(ConfigError, match="KEY=VALUE") as e:
        parse_overrides([item])
    assert e.value.key == item
