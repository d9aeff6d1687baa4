"""`auv-edge run` under a MAVLink flood: frame rate with and without 5,000 messages/s + garbage.

    .venv/bin/python -m bench.runtime_flood [--seconds 40] [--rounds 2] [--rate 5000]
                                            [--cost cnn|census] [--json OUT]

Each round runs the real runtime (sim source pulled as fast as the pipeline goes, the
configured pipeline at 640x480x128, the MCAP recorder, the vehicle link listening on a UDP
port) three times, interleaved: quiet, flooded, and a control with the same flood sent to
a port nobody reads (what the traffic source and the kernel cost this 2-core machine);
the flood (bench/mavlink_flood.py: valid messages from a foreign system plus a datagram of
random bytes every 10) runs in its own
process, so it takes CPU as any other traffic source on the vehicle would. Reports the
steady frame rate of each run (frames after the first 5), the flooded/quiet ratio (median
over rounds), and the link's drop counters.
"""

from __future__ import annotations

import argparse
import json
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from bench._common import RESULTS, load_average, machine
from edge.core.config import Config, with_overrides
from edge.runtime.compose import open_run

REPO = Path(__file__).resolve().parents[1]


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def one_run(
    cost: str, seconds: float, rate: float | None, tmp: Path, elsewhere: bool = False
) -> dict[str, Any]:
    """``elsewhere``: the flood goes to a port nobody listens on (the control: what the
    traffic source itself costs the machine, without our link receiving anything)."""
    port = _free_port()
    cfg = with_overrides(
        Config(),
        {
            "stereo.cost": cost,
            "camera.sim.realtime": False,
            "recorder.directory": str(tmp),
            "recorder.fsync": "off",  # the link under load, not the disk
            "mavlink.url": f"udpin:127.0.0.1:{port}",
            "mavlink.index_file": str(tmp / "index.json"),
        },
    )
    rt = open_run(cfg, output=tmp / f"flood{port}.mcap", live=False).runtime
    rt.set_recording(True, "bench")
    times: list[float] = []
    rt.on_frame.append(lambda _slot: times.append(time.monotonic()))
    stop = threading.Event()
    proc = None
    # the control's port: bound (the kernel queues, then drops) but never read
    sink_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM) if elsewhere else None
    if sink_sock is not None:
        sink_sock.bind(("127.0.0.1", 0))
    if rate:
        proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "bench.mavlink_flood",
                "--port",
                str(sink_sock.getsockname()[1] if sink_sock is not None else port),
                "--rate",
                str(rate),
                "--seconds",
                str(seconds + 30),
            ],
            stdout=subprocess.DEVNULL,
            cwd=REPO,
        )
    timer = threading.Timer(seconds, stop.set)
    timer.start()
    try:
        s = rt.run(stop)
    finally:
        timer.cancel()
        if proc is not None:
            proc.terminate()
            proc.wait(timeout=10)
        if sink_sock is not None:
            sink_sock.close()
    steady = times[5:]
    fps = (len(steady) - 1) / (steady[-1] - steady[0]) if len(steady) > 2 else 0.0
    dropped = rt.vehicle.loop.dropped() if rt.vehicle is not None else {}
    return {"fps": round(fps, 3), "frames": s.frames_processed, "faults": s.faults,
            "link_dropped": dropped}  # fmt: skip


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=40.0)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--rate", type=float, default=5000.0)
    ap.add_argument("--cost", choices=("cnn", "census"), default="cnn")
    ap.add_argument("--json", type=Path, default=RESULTS / "runtime_flood.json")
    args = ap.parse_args(argv)
    load = load_average()
    runs: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory(prefix="auv-edge-flood-") as d:
        one_run(args.cost, 8.0, None, Path(d))  # warm-up: JIT cache, ONNX sessions
        for r in range(args.rounds):
            for rate, elsewhere in ((None, False), (args.rate, False), (args.rate, True)):
                res = one_run(args.cost, args.seconds, rate, Path(d), elsewhere)
                res.update(round=r, flood_rate=rate or 0, flood_to="nobody" if elsewhere else "us")
                runs.append(res)
                print(json.dumps(res), flush=True)
    quiet = [x["fps"] for x in runs if not x["flood_rate"]]
    flooded = [x["fps"] for x in runs if x["flood_rate"] and x["flood_to"] == "us"]
    control = [x["fps"] for x in runs if x["flood_rate"] and x["flood_to"] == "nobody"]
    ratios = [f / q for q, f in zip(quiet, flooded, strict=True) if q > 0]
    c_ratios = [c / q for q, c in zip(quiet, control, strict=True) if q > 0]
    doc = {
        "runs": runs,
        "quiet_fps_median": statistics.median(quiet),
        "flood_fps_median": statistics.median(flooded),
        "ratio_median": round(statistics.median(ratios), 3) if ratios else None,
        "control_fps_median": statistics.median(control),
        "control_ratio_median": round(statistics.median(c_ratios), 3) if c_ratios else None,
        "machine": machine(),
        "load_before": load,
    }
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(doc, indent=1))
    print(f"quiet {doc['quiet_fps_median']:.2f} fps, flooded {doc['flood_fps_median']:.2f} fps, "
          f"ratio {doc['ratio_median']}; flood to a port nobody reads "
          f"{doc['control_fps_median']:.2f} fps, ratio {doc['control_ratio_median']} "
          f"(medians of {len(ratios)} rounds)")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
