"""`auv-edge config check`: a valid config that is wrong where it runs gets one warning line
per problem, naming the key and the fix; exit 0, or 1 with --strict; 2 when invalid."""

from __future__ import annotations

from pathlib import Path

import pytest

from edge.cli import main
from edge.core.checks import check_config, is_vehicle
from edge.core.config import load_config

REPO = Path(__file__).resolve().parents[3]
VEHICLE = REPO / "deploy" / "vehicle.toml"


def _write(tmp_path: Path, text: str, calibration: bool = True) -> Path:
    if calibration:
        (tmp_path / "calib.toml").write_text("# a calibration set\n")
    p = tmp_path / "c.toml"
    p.write_text(text)
    return p


# a vehicle config as it should be: opencv cameras, calibrated, a serial projector, a link
CLEAN = """
[camera]
source = "opencv"
[calibration]
file = "{cal}"
[mavlink]
url = "udpout:127.0.0.1:14550"
[projector]
port = "/dev/serial/by-id/usb-projector-if00"
"""


def _check(path: Path, capsys: pytest.CaptureFixture[str], *extra: str) -> tuple[int, list[str]]:
    code = main(["config", "check", str(path), *extra])
    lines = capsys.readouterr().out.splitlines()
    return code, [ln for ln in lines if ": warning: " in ln]


def test_clean_vehicle_config_has_no_warnings(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    p = _write(tmp_path, CLEAN.format(cal=tmp_path / "calib.toml"))
    code, warnings = _check(p, capsys, "--strict")
    assert code == 0 and warnings == []
    assert is_vehicle(load_config(p))


@pytest.mark.parametrize(
    ("change", "key", "words"),
    [
        ({"camera": 'source = "sim"'}, "camera.source", 'camera.source = "opencv"'),
        ({"projector": 'port = "emulator"'}, "projector.port", "/dev/serial/by-id/"),
        ({"calibration": 'file = ""'}, "calibration.file", "uncalibrated"),
        ({"calibration": 'file = "/nowhere/calib.toml"'}, "calibration.file", "does not exist"),
    ],
    ids=["sim-source", "emulator-projector", "uncalibrated", "missing-calibration"],
)
def test_each_problem_is_one_warning_naming_key_and_fix(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], change: dict, key: str, words: str
) -> None:
    text = CLEAN.format(cal=tmp_path / "calib.toml")
    for section, line in change.items():
        start = text.index(f"[{section}]\n") + len(f"[{section}]\n")
        end = text.index("\n", start)
        text = text[:start] + line + text[end:]
    p = _write(tmp_path, text)
    code, warnings = _check(p, capsys)
    assert code == 0  # warnings do not fail ...
    assert len(warnings) == 1, warnings
    assert f": warning: {key}: " in warnings[0] and words in warnings[0]
    code, _ = _check(p, capsys, "--strict")
    assert code == 1  # ... unless asked to


def test_vehicle_is_the_link_or_the_flag(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # the simulated defaults are fine for the simulator ...
    sim = _write(tmp_path, "[camera]\nsource = 'sim'\n", calibration=False)
    assert _check(sim, capsys, "--strict") == (0, [])
    # ... and two warnings when judged as a vehicle's
    code, warnings = _check(sim, capsys, "--vehicle")
    assert code == 0
    assert [w.split(": warning: ")[1].split(":")[0] for w in warnings] == [
        "camera.source",
        "projector.port",
    ]
    # a live camera without calibration is wrong anywhere
    bench = _write(tmp_path, "[camera]\nsource = 'opencv'\n", calibration=False)
    code, warnings = _check(bench, capsys)
    assert len(warnings) == 1 and "uncalibrated" in warnings[0]


def test_fsync_off_on_a_vehicle_is_a_warning(tmp_path: Path) -> None:
    (tmp_path / "calib.toml").write_text("#\n")
    p = _write(tmp_path, CLEAN.format(cal=tmp_path / "calib.toml") + '[recorder]\nfsync = "off"\n')
    cfg = load_config(p)
    assert [w.key for w in check_config(cfg, vehicle=True)] == ["recorder.fsync"]
    assert check_config(cfg, vehicle=False) == []


def test_invalid_file_is_still_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    p = _write(tmp_path, "[projector]\nprot = 'emulator'\n")
    assert main(["config", "check", str(p), "--strict"]) == 2
    assert "projector.prot" in capsys.readouterr().err
