"""``auv-edge projector ...`` against the emulator on a pty; errors are one line, exit 2."""

from __future__ import annotations

import json
from collections.abc import Iterator

import pytest

from edge.cli import main
from firmware_interface.projector.emulator import serve_emulator


@pytest.fixture(autouse=True)
def _register(monkeypatch) -> None:
    monkeypatch.setattr("edge.cli.COMMAND_MODULES", ("edge.commands.projector",))


@pytest.fixture
def emu() -> Iterator:
    with serve_emulator() as e:
        yield e


def test_status_prints_json(emu, capsys) -> None:
    assert main(["projector", "status", "--port", emu.port_path]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["connected"] is True and d["fw_version"] == "1.0.0" and d["output_on"] is False
    assert d["battery_v"] == pytest.approx(14.8) and d["keepalive_s"] == 2.0


def test_on_holds_then_turns_off(emu, capsys) -> None:
    rc = main(["projector", "on", "--port", emu.port_path, "--intensity", "55", "--pattern",
               "2", "--duration", "1.2"])  # fmt: skip
    assert rc == 0
    lines = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    assert len(lines) >= 2 and all(x["output_on"] for x in lines)
    assert lines[0]["intensity_pct"] == 55.0 and lines[0]["pattern_id"] == 2
    fw = emu.state
    assert not fw.output_on and fw.watchdog_trips == 0  # turned off by the CLI, not the watchdog


def test_set_keeps_off_state_and_off(emu, capsys) -> None:
    assert main(["projector", "set", "--port", emu.port_path, "--intensity", "12.5"]) == 0
    assert json.loads(capsys.readouterr().out)["intensity_pct"] == 12.5
    assert not emu.state.output_on and emu.state.intensity_pct == 12.5
    assert main(["projector", "off", "--port", emu.port_path]) == 0
    assert json.loads(capsys.readouterr().out.splitlines()[-1])["output_on"] is False


@pytest.mark.parametrize(
    "argv,expect",
    [
        (
            ["status", "--port", "/nonexistent/projector"],
            "/nonexistent/projector: [Errno 2] could not open",
        ),
        (["on", "--port", "PORT", "--pattern", "9"], "OUT_OF_RANGE"),
        (["on", "--port", "PORT", "--intensity", "150"], "must be within 0..100"),
        (["set", "--port", "PORT"], "--intensity"),
    ],
)
def test_errors_are_one_line_exit_2(emu, capsys, argv, expect) -> None:
    argv = [emu.port_path if a == "PORT" else a for a in argv]
    try:
        rc = main(["projector", *argv])
    except SystemExit as exc:  # argparse usage errors
        rc = exc.code
    err = capsys.readouterr().err
    assert rc == 2 and expect in err and len(err.strip().splitlines()) == 1, err
    assert not emu.state.output_on
