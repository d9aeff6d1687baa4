"""Issue 25 item 6, "say why", through the whole runtime with a vehicle link: a pymavlink
autopilot on loopback UDP, a pymavlink ground station listening, the recording read back.

- the vehicle rises out of the auto-capture depth window: the log, ``/health``, the ground
  station's STATUSTEXT and the run summary say which edge and the depth, not "idle";
- the autopilot's heartbeats stop: ``/health.faults`` says whose, since when and where,
  and clears when they come back;
- ``/vehicle/state.clock_offset_ns`` maps the autopilot's boot time onto the recording's
  stamps (Unix ns), checked against the autopilot's own clock (its monotonic time since
  boot). The same with every clock injected: tests/unit/mavlink/test_vehicle_link_loop.py.

The runtime runs on its default clock here: the sources stamp frames with the wall clock
too, so an injected runtime clock would record no frame.
"""

from __future__ import annotations

import datetime as dt
import json
import logging
import sys
import threading
import time
from pathlib import Path
from typing import Any

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "unit" / "mavlink"))
from mavlink_kit import FakeAutopilot, connect, free_udp_port, poll

from edge.core.config import Config, with_overrides
from edge.log.reader import open_recording
from edge.log.schemas import HEALTH, TOPICS, VEHICLE_STATE
from edge.runtime.compose import build_runtime
from edge.runtime.sink import open_sink

S = 1_000_000_000


class Listener:
    """A pymavlink ground station on the camera's port: keeps every STATUSTEXT from it.

    ``heard`` is set by the camera's first message: a ``udpin`` camera sends to the peers
    it has heard from, so a STATUSTEXT sent before that reaches only the others (as a real
    ground station that connects late misses it)."""

    def __init__(self, port: int) -> None:
        self.conn = connect(f"udpout:127.0.0.1:{port}", 255, 190)
        self.texts: list[str] = []
        self.heard = threading.Event()
        # the Unix clock minus the monotonic one, through the run (a stepped wall clock)
        self.shifts = [time.time_ns() - time.monotonic_ns()]
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        next_hb = 0.0
        while not self._stop.is_set():
            if time.monotonic() >= next_hb:  # so the camera knows where we are
                next_hb = time.monotonic() + 1.0
                self.conn.mav.heartbeat_send(6, 8, 0, 0, 4)
            m = self.conn.recv_match(blocking=True, timeout=0.05)
            self.shifts.append(time.time_ns() - time.monotonic_ns())
            if m is None or m.get_srcComponent() != 100:
                continue
            self.heard.set()
            if m.get_type() == "STATUSTEXT":
                self.texts.append(m.text)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        self.conn.close()


@pytest.mark.realtime
def test_the_runtime_says_why(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    port = free_udp_port()
    url = f"udpin:127.0.0.1:{port}"
    cfg = with_overrides(
        Config(),
        {"stereo.cost": "census", "stereo.segment": False, "stereo.max_disp": 16,
         "camera.width": 96, "camera.height": 64, "camera.fps": 8.0,
         "runtime.health_period_s": 0.25, "recorder.directory": str(tmp_path),
         "mavlink.url": url, "mavlink.index_file": str(tmp_path / "index.json"),
         "mavlink.capture.mode": "auto", "projector.port": ""},
    )  # fmt: skip
    # the defaults: window 1-300 m (0.3 m hysteresis), surfaced above 0.5 m
    rt = build_runtime(cfg, sink=open_sink(cfg, tmp_path / "why.mcap"))
    caplog.set_level(logging.INFO, logger="edge.runtime")
    stop = threading.Event()
    result: dict[str, Any] = {}
    th = threading.Thread(target=lambda: result.update(s=rt.run(stop)), daemon=True)
    th.start()
    gcs = Listener(port)
    try:  # the first frame may wait for Numba to compile (a fresh clone, a busy machine)
        poll(lambda: rt.summary.frames_processed >= 1, 300, "the first frame")
        poll(gcs.heard.is_set, 30, "the camera knows the ground station")
        with FakeAutopilot(f"udpout:127.0.0.1:{port}", depth_m=4.0, armed=True) as ap:
            poll(rt.recording.is_set, 60, "recording in the depth window")
            poll(lambda: rt.summary.frames_recorded >= 2, 60, "frames recorded")
            ap.depth_m = 0.6  # out of the window (past its hysteresis), not yet surfaced
            poll(lambda: not rt.recording.is_set(), 30, "recording to stop")
            why = "depth 0.60 m above window 1 m"
            poll(lambda: rt.last_health.get("recording_reason") == why, 10, "health's reason")
            assert rt.last_health["link"]["capture"] == why  # the policy's, as it is now
            start = "auv-edge recording: armed in depth window, 4.00 m"
            poll(lambda: start in gcs.texts, 10, "the first STATUSTEXT")
            poll(lambda: f"auv-edge stopped: {why}" in gcs.texts, 10, "the STATUSTEXT")
            ap.heartbeats = False
            lost = poll(lambda: rt.last_health["faults"].get("autopilot"), 20, "autopilot fault")
            assert ap.last_heartbeat_ns is not None
            last_sent = ap.last_heartbeat_ns[1]  # Unix ns, just before the last one went out
            ap.heartbeats = True
            poll(lambda: "autopilot" not in rt.last_health["faults"], 20, "the fault cleared")
            poll(lambda: rt.last_health["link"]["last_outage"], 10, "the outage in health")
            boot_s = ap.boot_s
    finally:
        gcs.close()
        stop.set()
        th.join(timeout=60)
    s = result["s"]

    # the log and the summary say it too
    assert f"recording off ({why})" in caplog.text
    assert [r.split(": ", 1)[1] for r in s.recording] == ["armed in depth window, 4.00 m", why]
    assert s.recording[1].startswith("off at ")
    assert f"autopilot: {lost}" in s.faults
    assert lost.startswith("no heartbeat from autopilot 1 since ") and lost.endswith(f" on {url}")
    text = lost.split(" since ", 1)[1].split(" on ", 1)[0]
    since = dt.datetime.strptime(text, "%Y-%m-%dT%H:%M:%S.%fZ").replace(tzinfo=dt.timezone.utc)
    # the last heartbeat's arrival, to the ms of the text: a few ms after it was sent, 1 s
    # allowed (the link thread runs niced)
    assert last_sent - 0.01 * S <= since.timestamp() * S <= last_sent + 1.0 * S

    rec = open_recording(s.files[0])
    healths = [h for _, h in rec.json(HEALTH)]
    states = [m for _, m in rec.json(VEHICLE_STATE)]
    jsonschema = pytest.importorskip("jsonschema")
    for topic, msgs in ((HEALTH, healths), (VEHICLE_STATE, states)):
        schema = json.loads(TOPICS[topic].schema_data)  # what the file carries
        jsonschema.Draft202012Validator.check_schema(schema)
        validator = jsonschema.Draft202012Validator(schema)
        for m in msgs:
            validator.validate(m)
    assert any(h["faults"].get("autopilot") == lost for h in healths)
    assert any(h.get("recording_reason") == why for h in healths)
    # /vehicle/state: time_boot_ms * 1e6 - clock_offset_ns is the recording's stamp. The
    # autopilot's clock is monotonic - boot_s, the recording's is Unix (monotonic + shift),
    # so the true offset is -(boot_s + shift); TIMESYNC measures it within half a round trip
    # (the autopilot answers every 50 ms), so 0.25 s is 10x slack. The shift is the one
    # the run saw: a wall clock stepped meanwhile (NTP, a virtual machine resumed) moves the
    # recording's clock and the offset with it
    offsets = [m["clock_offset_ns"] for m in states if m["clock_offset_ns"] is not None]
    assert offsets, "no clock offset recorded"
    lo = -(int(boot_s * 1e9) + max(gcs.shifts))
    hi = -(int(boot_s * 1e9) + min(gcs.shifts))
    worst = max(max(lo - o, o - hi, 0) for o in offsets)
    print(f"\n/vehicle/state clock_offset_ns: {len(offsets)} offsets, worst {worst / 1e6:.1f} ms"
          f" (the wall clock moved {(hi - lo) / 1e6:.1f} ms during the run)")  # fmt: skip
    assert worst < 0.25 * S
