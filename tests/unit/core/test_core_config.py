"""The config tree: defaults, the reference file, errors naming the key, round trips."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import pytest

from edge.cli import main
from edge.core.config import (
    Config,
    from_dict,
    load_config,
    to_dict,
    with_overrides,
)
from edge.core.errors import ConfigError

REPO = Path(__file__).resolve().parents[3]
REFERENCE = REPO / "deploy" / "auv-edge.toml"


def _leaf_keys(cfg: object, prefix: str = "") -> list[str]:
    out = []
    for f in dataclasses.fields(cfg):  # type: ignore[arg-type]
        v = getattr(cfg, f.name)
        key = f"{prefix}{f.name}"
        out += _leaf_keys(v, key + ".") if dataclasses.is_dataclass(v) else [key]
    return out


def test_reference_file_is_the_defaults_and_comments_every_key() -> None:
    assert load_config(REFERENCE) == Config()
    text = REFERENCE.read_text()
    section = ""
    seen = set()
    for line in text.splitlines():
        m = re.match(r"^\[([\w.]+)\]", line)
        if m:
            section = m.group(1) + "."
            continue
        m = re.match(r"^(\w+)\s*=.*#\s*\S", line)
        if m:
            seen.add(section + m.group(1))
    missing = set(_leaf_keys(Config())) - seen
    assert not missing, f"keys without a commented line in {REFERENCE.name}: {sorted(missing)}"


def test_round_trip_through_dict() -> None:
    cfg = with_overrides(Config(), {"stereo.cost": "census", "mavlink.allowed_system_ids": [1, 2]})
    assert from_dict(to_dict(cfg)) == cfg
    assert cfg.mavlink.allowed_system_ids == (1, 2)


@pytest.mark.parametrize(
    ("data", "key", "words"),
    [
        ({"stereo": {"max_dsp": 64}}, "stereo.max_dsp", "did you mean 'max_disp'"),
        ({"stereo": {"max_disp": "64"}}, "stereo.max_disp", "must be an integer"),
        ({"stereo": {"max_disp": True}}, "stereo.max_disp", "must be an integer"),
        ({"stereo": {"paths": 6}}, "stereo.paths", "4 or 8"),
        ({"camera": {"source": "usb"}}, "camera.source", "one of sim"),
        ({"camera": {"fps": 0}}, "camera.fps", ">= 0.1"),
        (
            {"camera": {"sim": {"depth_min_m": 2.0, "depth_max_m": 1.0}}},
            "camera.sim.depth_max_m",
            ">=",
        ),
        ({"camera": "sim"}, "camera", "must be a table"),
        ({"colour": 1}, "colour", "unknown key in the top level"),
        ({"schema_version": 2}, "schema_version", "reads schema_version 1"),
        ({"mavlink": {"allowed_system_ids": [0]}}, "mavlink.allowed_system_ids", ">= 1"),
        ({"recorder": {"fsync": "always"}}, "recorder.fsync", "one of chunk, off"),
        ({"recorder": {"fsync": True}}, "recorder.fsync", "must be a string"),
        ({"recorder": {"compression": "bz2"}}, "recorder.compression", "one of zstd, lz4"),
        ({"recorder": {"chunk_mb": 0}}, "recorder.chunk_mb", ">= 0.001"),
        ({"recorder": {"chunk_mb": 9.0, "max_file_mb": 8.0}}, "recorder.chunk_mb", "<= 8.0"),
        ({"recorder": {"chunk_mb": float("nan")}}, "recorder.chunk_mb", "got nan"),
        ({"recorder": {"chunk_size": 4}}, "recorder.chunk_size", "did you mean 'chunk_mb'"),
        ({"camera": {"mount_xyz_m": [0.1, 0.2]}}, "camera.mount_xyz_m", "3 finite numbers"),
        ({"camera": {"mount_rpy_deg": [0, 90, float("inf")]}}, "camera.mount_rpy_deg", "finite"),
        ({"camera": {"mount_rpy_deg": [0, "90", 0]}}, "camera.mount_rpy_deg", "a number"),
        ({"camera": {"mount_xyz_m": 0.1}}, "camera.mount_xyz_m", "a list of a number"),
    ],
)
def test_errors_name_the_key(data: dict, key: str, words: str) -> None:
    with pytest.raises(ConfigError) as err:
        from_dict(data)
    assert err.value.key == key
    assert words in str(err.value)


def test_recorder_and_mount_keys_load_from_a_file(tmp_path: Path) -> None:
    f = tmp_path / "vehicle.toml"
    f.write_text(
        "[camera]\nmount_xyz_m = [0.3, 0, -0.1]\nmount_rpy_deg = [0, 90, 0]\n"
        '[recorder]\nfsync = "off"\nchunk_mb = 2\ncompression = "lz4"\n'
    )
    cfg = load_config(f)
    assert cfg.camera.mount_xyz_m == (0.3, 0.0, -0.1)
    assert all(type(v) is float for v in cfg.camera.mount_xyz_m)
    assert cfg.camera.mount_rpy_deg == (0.0, 90.0, 0.0)
    assert (cfg.recorder.fsync, cfg.recorder.chunk_mb, cfg.recorder.compression) == (
        "off", 2.0, "lz4")  # fmt: skip
    assert from_dict(to_dict(cfg)) == cfg
    d = Config().recorder  # the one definition of every recorder default
    assert (d.max_file_mb, d.chunk_mb, d.compression, d.fsync) == (2048.0, 4.0, "zstd", "chunk")


def test_file_errors(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="not found"):
        load_config(tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[stereo\nmax_disp = 3\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(bad)


def test_config_check_command(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["config", "check", str(REFERENCE)]) == 0
    typo = tmp_path / "typo.toml"
    typo.write_text("[stereo]\nmax_dips = 64\n")
    assert main(["config", "check", str(typo)]) == 2
    err = capsys.readouterr().err
    assert "stereo.max_dips" in err and "max_disp" in err
    assert err.count("\n") == 1


def test_texture_section_off_by_default_and_checked() -> None:
    from edge.core.config import TextureConfig

    cfg = Config()
    assert cfg.texture == TextureConfig() and cfg.texture.enabled is False
    on = from_dict({"texture": {"enabled": True, "threads": 2}})
    assert on.texture.enabled and on.texture.threads == 2 and on.texture.model == "texture"
    with pytest.raises(ConfigError, match=r"texture\.threads"):
        from_dict({"texture": {"threads": 0}})
    with pytest.raises(ConfigError, match=r"texture\.model"):
        from_dict({"texture": {"model": ""}})
