"""The config tree: defaults, the reference file, errors naming the key, round trips."""

from __future__ import annotations

import ast
import dataclasses
import json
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


def test_reference_file_is_the_defaults_and_comments_every_key(
    capsys: pytest.CaptureFixture[str],
) -> None:
    assert load_config(REFERENCE) == Config()
    # `auv-edge config show` (built-ins, and the reference file) prints the same tree
    for argv in (["config", "show"], ["config", "show", str(REFERENCE)]):
        assert main(argv) == 0
        assert json.loads(capsys.readouterr().out) == to_dict(Config()), argv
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


# Issue 27: a setting's default lives in edge/core/config.py only. These are the names under
# which the settings that once had more than one definition were copied (the vehicle link's
# VehicleLinkConfig, firmware_interface's classes, the sources, the feature extractor, the
# points, the matcher): none of them may have a literal number as a parameter's or field's
# default anywhere else in edge/ or firmware_interface/ (a default that names the config's,
# ``_STEREO.paths``, or a protocol constant, ``codec.KEEPALIVE_BEFORE_HELLO_MS``, is fine).
COPIED_NAMES = frozenset({
    "component_id", "source_component", "heartbeat_timeout_s", "water_density_kg_m3",
    "allowed_sysids", "allowed_system_ids", "command_rate_hz", "rate_hz", "keepalive_s",
    "keepalive_ms", "stall_s", "pair_tolerance_ms", "tile_rows", "paths", "workspace_mb",
    "stride", "max_depth_m", "min_neighbours", "neighbour_tol_px", "fps", "clip", "realtime",
    "baseline_m", "mount_xyz_m", "mount_rpy_deg",
})  # fmt: skip
NOT_A_SETTING = {
    ("edge/runtime/summary.py", "fps"): "RunSummary.fps, the measured rate of a run",
    ("edge/geometry/refraction.py", "baseline_m"): "FlatPortRig.parallel, the calibration "
    "tools' synthetic rig",
    ("edge/sim/frames.py", "baseline_m"): "the training scenes' rig (0.6-6 m), not the runtime's",
}
# `auv-edge` options that set a config value: their default must come from the config
CLI_SETTINGS = frozenset({
    "paths", "threads", "min_disp", "workspace_mb", "levels", "cost", "penalties",
    "keepalive", "size", "baseline_m",
})  # fmt: skip


def _defaults(node: ast.AST) -> list[tuple[str, ast.expr]]:
    """(name, default) of a function's parameters, an annotated field, or an
    ``add_argument("--option", default=...)`` of a setting (named ``--option``)."""
    if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
        a = node.args
        pos = a.posonlyargs + a.args
        named = zip(pos[len(pos) - len(a.defaults) :], a.defaults, strict=True)
        kw = zip(a.kwonlyargs, a.kw_defaults, strict=True)
        return [(x.arg, d) for x, d in [*named, *kw] if d is not None]
    if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name) and node.value:
        return [(node.target.id, node.value)]
    if isinstance(node, ast.Call) and getattr(node.func, "attr", "") == "add_argument":
        flag = node.args[0].value if node.args and isinstance(node.args[0], ast.Constant) else ""
        dest = str(flag).removeprefix("--").replace("-", "_")
        if str(flag).startswith("--") and dest in CLI_SETTINGS:
            return [(f"--{dest}", k.value) for k in node.keywords if k.arg == "default"]
    return []


def _literal_defaults(tree: ast.AST) -> list[tuple[str, int]]:
    """Where a watched name has a literal number (an option: any literal) as its default."""
    out = []
    for node in ast.walk(tree):
        for name, d in _defaults(node):
            if not name.startswith("--") and name not in COPIED_NAMES:
                continue
            try:
                value = ast.literal_eval(d)
            except ValueError:  # a name or an expression (the config's own): not a copy
                continue
            number = isinstance(value, int | float | tuple) and not isinstance(value, bool)
            if number or (name.startswith("--") and value is not None):
                out.append((name, d.lineno))
    return out


def test_no_module_holds_a_literal_copy_of_a_setting() -> None:
    found = []
    for path in sorted(
        [*(REPO / "edge").rglob("*.py"), *(REPO / "firmware_interface").rglob("*.py")]
    ):
        rel = path.relative_to(REPO).as_posix()
        if rel == "edge/core/config.py":
            continue
        for name, line in _literal_defaults(ast.parse(path.read_text(), rel)):
            if (rel, name) not in NOT_A_SETTING:
                found.append(f"{rel}:{line}: {name}")
    assert not found, "defaults copied beside edge/core/config.py:\n" + "\n".join(found)


def test_the_check_finds_a_copy() -> None:
    """The scan above would see each form a copy took before issue 27."""
    src = (
        "class VehicleLinkConfig:\n    heartbeat_timeout_s: float = 2.5\n"
        "def f(model, shape, tile_rows=192): ...\n"
        "def g(*, keepalive_s: float = 2.0, source_component: int = 100): ...\n"
        "s.add_argument('--paths', type=int, choices=(4, 8), default=8)\n"
        "s.add_argument('--paths', default=_STEREO.paths)\n"
    )
    assert sorted(n for n, _ in _literal_defaults(ast.parse(src))) == [
        "--paths", "heartbeat_timeout_s", "keepalive_s", "source_component", "tile_rows"
    ]  # fmt: skip


def test_command_defaults_are_the_configs() -> None:
    from edge.cli import build_parser
    from edge.core.config import ProjectorConfig, StereoConfig

    st = StereoConfig()
    a = build_parser().parse_args(["stereo", "l.png", "r.png", "-o", "d.pfm", "--max-disp", "8"])
    assert (a.paths, a.threads, a.min_disp, a.workspace_mb) == (
        st.paths, st.threads, st.min_disp, st.workspace_mb
    )  # fmt: skip
    assert (a.cost, a.penalties, a.levels) == (st.cost, st.penalties, st.levels)
    p = build_parser().parse_args(["projector", "status", "--port", "loop://"])
    assert p.keepalive == ProjectorConfig().keepalive_s


def test_the_keepalive_range_is_one_the_protocol_can_carry() -> None:
    """``projector.keepalive_s`` (0.2..60 s) once had its own range in the driver (0.1..65 s)
    and the codec (>= 100 ms, u16): the driver now checks the protocol's limits (SPEC.md) and
    every value the config accepts goes on the wire."""
    from edge.core.config import ProjectorConfig
    from firmware_interface.projector import codec
    from firmware_interface.projector.driver import ProjectorDriver

    for ok in (0.2, 2.0, 60.0):
        s = ProjectorConfig(keepalive_s=ok).keepalive_s
        assert ProjectorDriver("loop://", keepalive_s=s).keepalive_s == s
        assert codec.Hello(keepalive_ms=round(s * 1000)).keepalive_ms == round(s * 1000)
    for bad in (0.19, 60.5):
        with pytest.raises(ConfigError, match=r"projector\.keepalive_s"):
            ProjectorConfig(keepalive_s=bad)
    for wire in (0.09, 65.6):
        with pytest.raises(ValueError, match="keepalive_s"):
            ProjectorDriver("loop://", keepalive_s=wire)


def _is_key(key: str) -> bool:
    node: object = Config()
    for part in key.split("."):
        if not dataclasses.is_dataclass(node) or part not in {
            f.name for f in dataclasses.fields(node)
        }:
            return False
        node = getattr(node, part)
    return True


def test_config_errors_name_keys_a_toml_file_can_hold() -> None:
    """A ConfigError raised for a config section names one of its keys (VehicleLinkConfig
    once raised ``mavlink.allowed_sysids``, ``mavlink.command_burst``,
    ``mavlink.signing_key_path``, ... that no TOML file can hold)."""
    sections = {f.name for f in dataclasses.fields(Config)}
    assert _is_key("mavlink.signing_key_file") and not _is_key("mavlink.signing_key_path")
    bad, seen = [], 0
    for path in sorted((REPO / "edge").rglob("*.py")):
        rel = path.relative_to(REPO).as_posix()
        for node in ast.walk(ast.parse(path.read_text(), rel)):
            name = getattr(node, "func", None)
            name = getattr(name, "id", getattr(name, "attr", ""))
            if not (isinstance(node, ast.Call) and node.args and name == "ConfigError"):
                continue
            key = node.args[0]
            if isinstance(key, ast.Constant) and str(key.value).split(".")[0] in sections:
                seen += 1
                if not _is_key(str(key.value)):
                    bad.append(f"{rel}:{node.lineno}: {key.value}")
    assert seen >= 5 and not bad, bad  # (the scan sees them: 7 at issue 27)
