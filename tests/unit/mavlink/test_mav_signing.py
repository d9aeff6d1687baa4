"""Signing: key file checks, persisted timestamps, and refusal on a real loopback link."""

from __future__ import annotations

import os
import time
from pathlib import Path

import pytest
from mavlink_kit import DirBackend, LoopThread, command_long, connect, free_udp_port, wait_for

from edge.control.vehicle_link import VehicleLinkLoop
from edge.core.config import MavlinkConfig
from edge.core.errors import ConfigError
from firmware_interface.mavlink.errors import SigningKeyError
from firmware_interface.mavlink.signing import (
    RESTART_MARGIN,
    SigningSetup,
    TimestampStore,
    load_key,
    wall_timestamp,
)

KEY = bytes(range(32))


def write_key(path: Path, data: bytes = KEY, mode: int = 0o600) -> Path:
    path.write_bytes(data)
    os.chmod(path, mode)
    return path


def test_key_file_mode_and_format(tmp_path: Path) -> None:
    assert load_key(write_key(tmp_path / "k")) == KEY
    assert load_key(write_key(tmp_path / "hex", KEY.hex().encode() + b"\n")) == KEY
    with pytest.raises(SigningKeyError, match="0644"):
        load_key(write_key(tmp_path / "open", mode=0o644))
    with pytest.raises(SigningKeyError, match="32 bytes"):
        load_key(write_key(tmp_path / "short", b"abc"))
    with pytest.raises(SigningKeyError, match="cannot be read"):
        load_key(tmp_path / "missing")


def test_loop_refuses_to_start_with_an_open_key(tmp_path: Path) -> None:
    key = write_key(tmp_path / "k", mode=0o640)
    cfg = MavlinkConfig(url=f"udpin:127.0.0.1:{free_udp_port()}", signing_key_file=str(key),
                        index_file="")  # fmt: skip
    with pytest.raises(ConfigError, match=r"^mavlink\.signing_key_file: .*must be 0600"):
        VehicleLinkLoop(cfg, DirBackend(tmp_path / "rec"))


def test_timestamps_never_go_back(tmp_path: Path) -> None:
    store = TimestampStore(tmp_path / "ts")
    now = 1_800_000_000.0
    assert store.initial(lambda: now) == wall_timestamp(now)
    future = wall_timestamp(now) + 10**9  # sent with a clock that was ahead
    store.save(future)
    assert store.initial(lambda: now) == future + RESTART_MARGIN  # no RTC: saved value wins
    s = SigningSetup.from_files(write_key(tmp_path / "k2"))
    assert s.timestamp_store.path == tmp_path / "k2.timestamp"


def _signed_loop(tmp_path: Path) -> tuple[VehicleLinkLoop, int, DirBackend]:
    port = free_udp_port()
    key = write_key(tmp_path / "key")
    be = DirBackend(tmp_path / "rec")
    cfg = MavlinkConfig(url=f"udpin:127.0.0.1:{port}", signing_key_file=str(key), index_file="")
    return VehicleLinkLoop(cfg, be), port, be


def is_ack(m: object) -> bool:
    return m.get_type() == "COMMAND_ACK" and m.command == 2000  # type: ignore[attr-defined]


def test_unsigned_start_capture_refused_signed_works(tmp_path: Path) -> None:
    loop, port, be = _signed_loop(tmp_path)
    with LoopThread(loop):
        gcs = connect(f"udpout:127.0.0.1:{port}", 255, 190)
        try:
            command_long(gcs, 2000, 0, 0, 1, 1)  # unsigned
            assert wait_for(gcs, is_ack, 1.5) is None
            assert be.photos() == [] and loop.link.counters.signing_refused >= 1
            wrong = connect(f"udpout:127.0.0.1:{port}", 255, 191)
            wrong.setup_signing(bytes(32), sign_outgoing=True)
            command_long(wrong, 2000, 0, 0, 1, 2)  # signed with the wrong key
            assert wait_for(wrong, is_ack, 1.0) is None
            assert loop.link.counters.bad_signature >= 1
            wrong.close()
            gcs.setup_signing(KEY, sign_outgoing=True)
            command_long(gcs, 2000, 0, 0, 1, 3)
            ack = wait_for(gcs, is_ack, 5.0)
            assert ack is not None and ack.result == 0
            assert ack._signed  # our replies are signed too
            deadline = time.monotonic() + 5
            while not be.photos() and time.monotonic() < deadline:
                time.sleep(0.05)
            assert len(be.photos()) == 1
        finally:
            gcs.close()
    assert (tmp_path / "key.timestamp").read_text().strip().isdigit()
