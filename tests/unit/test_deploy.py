"""deploy/: the vehicle reference loads and is a vehicle's, and install.sh installs it
(never over an existing config); the simulated reference stays the defaults."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

from edge.core.checks import check_config, is_vehicle
from edge.core.config import Config, load_config

REPO = Path(__file__).resolve().parents[2]
DEPLOY = REPO / "deploy"


def test_vehicle_reference_is_a_vehicle_config() -> None:
    cfg = load_config(DEPLOY / "vehicle.toml")
    assert cfg != Config()
    assert is_vehicle(cfg)
    assert cfg.camera.source == "opencv"
    assert cfg.camera.opencv.left.startswith("/dev/v4l/by-id/")
    assert cfg.camera.opencv.right.startswith("/dev/v4l/by-id/")
    assert cfg.projector.port.startswith("/dev/serial/by-id/")
    assert cfg.mavlink.url.startswith("udpout:")
    assert cfg.calibration.file == "/etc/auv-edge/calibration.toml"
    assert cfg.recorder.directory.startswith("/var/lib/auv-edge/")
    assert cfg.mavlink.index_file.startswith("/var/lib/auv-edge/")
    # on a machine without the calibration set, that is the only thing to fix
    warnings = check_config(cfg, vehicle=True)
    if Path(cfg.calibration.file).is_file():
        assert warnings == []
    else:
        assert [w.key for w in warnings] == ["calibration.file"]
    # the fsync line is there for the vehicle (commented until the key exists in this tree)
    assert 'fsync = "chunk"' in (DEPLOY / "vehicle.toml").read_text()


@pytest.mark.skipif(shutil.which("bash") is None, reason="install.sh needs bash")
def test_install_prefix_installs_the_vehicle_reference_and_keeps_an_existing_one(
    tmp_path: Path,
) -> None:
    def install() -> subprocess.CompletedProcess[str]:
        return subprocess.run(["bash", str(DEPLOY / "install.sh"), "--prefix", str(tmp_path)],
                              capture_output=True, text=True, timeout=60)  # fmt: skip

    res = install()
    assert res.returncode == 0, res.stderr
    config = tmp_path / "etc" / "auv-edge" / "auv-edge.toml"
    assert config.read_bytes() == (DEPLOY / "vehicle.toml").read_bytes()
    assert (tmp_path / "etc" / "systemd" / "system" / "auv-edge.service").is_file()
    assert (tmp_path / "etc" / "udev" / "rules.d" / "99-auv-edge.rules").is_file()
    assert (tmp_path / "var" / "lib" / "auv-edge" / "recordings").is_dir()
    # an operator's config is never overwritten
    config.write_text("# mine\n")
    res = install()
    assert res.returncode == 0, res.stderr
    assert config.read_text() == "# mine\n" and "keeping" in res.stdout
    assert subprocess.run(["bash", str(DEPLOY / "install.sh"), "--bogus"],
                          capture_output=True, timeout=60).returncode == 2  # fmt: skip


def test_unit_states_how_it_stops() -> None:
    unit = (DEPLOY / "auv-edge.service").read_text()
    lines = {ln.split("=", 1)[0]: ln.split("=", 1)[1] for ln in unit.splitlines() if "=" in ln
             and not ln.startswith("#")}  # fmt: skip
    assert lines["KillMode"] == "mixed"
    assert int(lines["TimeoutStopSec"]) >= 10
    assert "config check --vehicle" in lines["ExecStartPre"]
