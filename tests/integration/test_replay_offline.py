"""`auv-edge replay` of a vehicle's recording runs offline: the recorded `/run/config` names a
MAVLink port held busy here, a projector port that does not exist and folders of the vehicle,
and every frame still replays bit for bit into OUT; an explicit `--set` turns the link on."""

from __future__ import annotations

import json
import socket
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from edge.cli import main
from edge.core.config import Config, to_dict, with_overrides
from edge.log.reader import open_recording
from edge.log.schemas import HEALTH, LEFT_IMAGE, RUN_CONFIG

FRAMES = 3
SMALL = {
    "camera.width": 160, "camera.height": 120, "camera.sim.realtime": False,
    "stereo.cost": "census", "stereo.segment": False, "stereo.max_disp": 32,
    "projector.port": "",
}  # fmt: skip


class VehicleConfigSink:
    """The real MCAP sink, with the `/run/config` a vehicle would have recorded: the frames
    are computed offline here, the file reads as if made on the vehicle."""

    def __init__(self, inner: Any, vehicle_config: dict[str, Any]) -> None:
        self.inner, self.vehicle_config = inner, vehicle_config

    def write_json(self, topic: str, stamp_ns: int, obj: dict[str, Any]) -> None:
        self.inner.write_json(topic, stamp_ns, self.vehicle_config if topic == RUN_CONFIG else obj)

    def __getattr__(self, name: str) -> Any:  # write_frame, poll, status, close
        return getattr(self.inner, name)


@pytest.fixture
def busy_udp_port() -> Iterator[int]:
    """A loopback UDP port bound here (no SO_REUSEADDR: nobody else can bind it)."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    try:
        yield s.getsockname()[1]
    finally:
        s.close()


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _vehicle_recording(path: Path, port: int) -> Path:
    from edge.runtime.compose import build_runtime
    from edge.runtime.sink import open_sink

    cfg = with_overrides(Config(), SMALL)
    vehicle = to_dict(cfg)
    vehicle["mavlink"]["url"] = f"udpin:127.0.0.1:{port}"
    vehicle["mavlink"]["index_file"] = "/var/lib/auv-edge-nowhere/recordings/.image_index.json"
    vehicle["projector"]["port"] = "/dev/ttyUSB-does-not-exist"
    vehicle["recorder"]["directory"] = "/var/lib/auv-edge-nowhere/recordings"
    sink = VehicleConfigSink(open_sink(cfg, path), vehicle)
    summary = build_runtime(cfg, sink=sink, frames=FRAMES).run(threading.Event())
    assert summary.frames_recorded == FRAMES
    (out,) = summary.files
    rec = open_recording(out)
    assert rec.config is not None and rec.config["mavlink"]["url"].endswith(f":{port}")
    return Path(out)


def _json_topics(path: Path) -> dict[str, list[dict[str, Any]]]:
    """JSON messages by topic, from the file's index (an OUT without frames is not a stereo
    recording for edge.log's reader, but it is a complete MCAP file)."""
    from mcap.reader import make_reader

    out: dict[str, list[dict[str, Any]]] = {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        assert reader.get_summary() is not None, f"{path} has no summary: not closed"
        for _, channel, message in reader.iter_messages():
            if channel.message_encoding == "json":
                out.setdefault(channel.topic, []).append(json.loads(message.data))
    return out


def _replay(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, dict, str]:
    code = main(["replay", *args, "--quiet", "--json"])
    out = capsys.readouterr()
    return code, (json.loads(out.out) if code == 0 else {}), out.err


def test_vehicle_recording_replays_offline(
    tmp_path: Path, busy_udp_port: int, capsys: pytest.CaptureFixture[str]
) -> None:
    src = _vehicle_recording(tmp_path / "vehicle.mcap", busy_udp_port)
    code, s, err = _replay([str(src), "-o", str(tmp_path / "out.mcap")], capsys)
    assert code == 0, err
    assert s["frames_processed"] == s["frames_recorded"] == FRAMES
    assert s["replay_counts"] == {"identical": FRAMES, "different": 0, "no_recorded": 0}
    assert s["replay"].startswith(f"{FRAMES} of {FRAMES} frames reproduce")
    assert not s["faults"], s["faults"]  # no projector, no link: nothing to fail
    rec = open_recording(s["files"][0])
    assert rec.message_counts()[LEFT_IMAGE] == FRAMES
    assert rec.config is not None
    assert rec.config["mavlink"]["url"] == "" and rec.config["projector"]["port"] == ""
    assert all("link" not in h and "projector" not in h for _, h in rec.json(HEALTH))
    assert not Path("/var/lib/auv-edge-nowhere").exists()


def test_explicit_set_turns_the_link_on(
    tmp_path: Path, busy_udp_port: int, capsys: pytest.CaptureFixture[str]
) -> None:
    src = _vehicle_recording(tmp_path / "vehicle.mcap", busy_udp_port)
    # the link binds: on the port held busy here it cannot, and says so
    busy = f"mavlink.url=udpin:127.0.0.1:{busy_udp_port}"
    code, _, err = _replay([str(src), "-o", str(tmp_path / "a.mcap"), "--set", busy], capsys)
    assert code == 2 and "in use" in err, err
    for p in tmp_path.glob("a*.mcap"):
        _json_topics(p)  # closed with its summary, not half-written
    # on a free port it runs, and the capture policy (command mode, no command) decides
    free = f"mavlink.url=udpin:127.0.0.1:{_free_udp_port()}"
    code, s, err = _replay([str(src), "-o", str(tmp_path / "b.mcap"), "--set", free], capsys)
    assert code == 0, err
    assert s["frames_processed"] == FRAMES and s["frames_recorded"] == 0
    assert "mavlink.url" in s["replay"]
    healths = _json_topics(Path(s["files"][0])).get(HEALTH, [])
    assert healths and all("link" in h for h in healths)


def test_missing_calibration_file_is_named(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from edge.runtime.compose import build_runtime
    from edge.runtime.sink import open_sink

    cfg = with_overrides(Config(), SMALL)
    vehicle = to_dict(cfg)
    vehicle["calibration"]["file"] = "/etc/auv-edge-nowhere/calibration.toml"
    sink = VehicleConfigSink(open_sink(cfg, tmp_path / "v.mcap"), vehicle)
    (src,) = build_runtime(cfg, sink=sink, frames=1).run(threading.Event()).files
    code, _, err = _replay([src, "-o", str(tmp_path / "o.mcap")], capsys)
    assert code == 2
    assert err.count("\n") == 1, err
    assert "calibration.file" in err and "--set calibration.file=" in err
    assert "/etc/auv-edge-nowhere/calibration.toml" in err
    assert not list(tmp_path.glob("o*.mcap"))


def test_a_recording_made_before_a_key_existed_replays_as_it_was_made(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A /run/config from before issue 26 has no stereo.levels: it ran one level, so its
    replay runs one level (edge.core.config.BEFORE_ADDED), not today's default (by the frame), and
    every frame reproduces bit for bit; the replay's own /run/config says levels 1."""
    from edge.runtime.compose import build_runtime
    from edge.runtime.sink import open_sink

    cfg = with_overrides(Config(), {**SMALL, "stereo.levels": 1})
    assert Config().stereo.levels != 1  # the default the old recording must not take
    old = to_dict(cfg)
    del old["stereo"]["levels"]  # as written before the key existed
    for key in ("fine_cost", "fine_radius", "edge_radius", "range_max_width", "range_mean_width"):
        del old["stereo"][key]
    path = tmp_path / "old.mcap"
    sink = VehicleConfigSink(open_sink(cfg, path), old)
    summary = build_runtime(cfg, sink=sink, frames=FRAMES).run(threading.Event())
    (src,) = summary.files
    rec = open_recording(src)
    assert rec.config is not None and "levels" not in rec.config["stereo"]
    code, s, err = _replay([str(src), "-o", str(tmp_path / "out.mcap")], capsys)
    assert code == 0, err
    assert s["replay_counts"] == {"identical": FRAMES, "different": 0, "no_recorded": 0}
    out = open_recording(s["files"][0])
    assert out.config is not None and out.config["stereo"]["levels"] == 1
