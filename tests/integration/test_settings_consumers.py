"""Issue 27: each setting is defined once (edge.core.config) and every consumer takes it from
there. A runtime built from a Config whose values all differ from the defaults runs a frame
with real parts (ONNX Runtime, the projector's reference firmware on a pty, a MAVLink link on
loopback UDP) and each part holds the changed value, not a default of its own."""

from __future__ import annotations

import socket
import threading

from edge.core.config import Config, with_overrides
from edge.runtime.compose import build_runtime, open_source

# a small, fast run with the learned features (the tile_rows consumer)
SETUP = {
    "camera.sim.realtime": False,
    "mavlink.index_file": "",
    "stereo.cost": "fused",
    "stereo.levels": 1,
    "stereo.segment": False,
    "stereo.max_disp": 32,
    "projector.port": "emulator",  # the default: the reference firmware on a pty
}
# the values checked at their consumers, each unlike its default
CHANGED = {
    "camera.width": 160,
    "camera.height": 120,
    "stereo.tile_rows": 32,  # FeatureExtractor once had 192 of its own
    "stereo.paths": 4,
    "stereo.threads": 1,
    "stereo.workspace_mb": 96.0,
    "points.stride": 3,
    "points.max_depth_m": 2.5,
    "points.min_neighbours": 2,
    "points.neighbour_tol_px": 0.5,
    "projector.keepalive_s": 3.0,
    "mavlink.component_id": 123,
    "mavlink.system_id": 9,
    "mavlink.heartbeat_timeout_s": 4.0,
    "mavlink.water": "fresh",
    "mavlink.allowed_system_ids": [7],
    "mavlink.command_rate_hz": 5.0,
    "mavlink.capture.low_disk_mib": 2048.0,
}


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_every_changed_value_reaches_its_consumer(tmp_path) -> None:
    over = {**SETUP, **CHANGED, "recorder.directory": str(tmp_path),
            "mavlink.url": f"udpin:127.0.0.1:{_free_udp_port()}"}  # fmt: skip
    cfg = with_overrides(Config(), over)
    for key, value in CHANGED.items():  # each one really is a change
        section, _, name = key.rpartition(".")
        default: object = Config()
        for part in section.split("."):
            default = getattr(default, part)
        assert getattr(default, name) != (tuple(value) if isinstance(value, list) else value), key
    rt = build_runtime(cfg, sink=None, frames=1)
    rt.run(threading.Event())
    assert rt.summary.frames_processed == 1, rt.summary.faults

    pipe = rt.pipeline
    assert pipe.tile_rows == 32 and pipe.extractor is not None
    assert len(pipe.extractor.windows) > 1  # 120 rows in 32-row windows (480: one window)
    assert pipe.paths == 4 and pipe.matcher.paths == 4 and pipe.workspace_mb == 96.0
    pts = rt.frame.points
    assert (pts.stride, pts.max_depth_m, pts.min_neighbours, pts.tol) == (3, 2.5, 2, 0.5)

    assert rt.projector is not None and rt.projector.driver.keepalive_s == 3.0

    assert rt.vehicle is not None
    loop = rt.vehicle.loop
    assert loop.mavlink == cfg.mavlink  # the section as it is, no renamed copy
    assert loop.link.component_id == 123 and loop.camera.config.component_id == 123
    assert (loop.camera.config.resolution_h_px, loop.camera.config.resolution_v_px) == (160, 120)
    assert loop.tracker.heartbeat_timeout_s == 4.0
    assert loop.tracker.water_density_kg_m3 == 997.0 and loop.tracker.autopilot_sysid == 9
    assert loop.guard.allowed == {7} and loop.guard.rate_hz == 5.0
    assert loop.policy.config.low_disk_mib == 2048.0


def test_the_opencv_source_takes_the_camera_section() -> None:
    cfg = with_overrides(
        Config(),
        {"camera.source": "opencv", "camera.fps": 7.0, "camera.opencv.timeout_s": 3.5,
         "camera.opencv.pair_tolerance_ms": 4.0},
    )  # fmt: skip
    src = open_source(cfg)  # nothing is opened until open()
    assert src.fps == 7.0 and src.stall_s == 3.5 and src.tol_ns == 4_000_000  # type: ignore[attr-defined]
