"""``auv-edge live IN.mcap``: a recording served to Foxglove at its own pace, as a run is.

    auv-edge live IN.mcap [--speed X] [--loop] [--set live.port=8765 ...]

The same server as ``auv-edge run`` with ``[live] enabled`` (edge.live): the same topics,
schemas, rates and ``max_kbps`` budget, from the recording's frames (left image, disparity,
points) and its JSON topics (/health, /vehicle/state, /stereo/band), released when their
log time comes (``--speed`` 2 = twice as fast). ``[live]`` comes from ``--config`` and
``--set``; ``enabled`` is implied. Ends at the file's end (or never with ``--loop``), or on
SIGINT / SIGTERM (exit 0).

``auv-edge run`` feeds a runtime to the same server through edge.runtime.compose
(``attach_live``: the record thread's tap copies each frame into the server's mailbox; the
server sees nothing else of the runtime).
"""

from __future__ import annotations

import argparse
import json
import signal
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from edge.core.config import load_config, with_overrides
from edge.core.errors import FormatError
from edge.core.overrides import parse_overrides

_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("live", help="serve a recording to Foxglove (WebSocket) at its own pace")
    p.add_argument("input", type=Path, help="recording (.mcap, or a folder of rotated files)")
    p.add_argument("--config", type=Path, help="TOML config (its [live] section)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override")
    p.add_argument("--speed", type=float, default=1.0, help="playback speed (1 = as recorded)")
    p.add_argument("--loop", action="store_true", help="start again at the end")
    p.set_defaults(handler=cmd_live)


def _colour(img: np.ndarray) -> np.ndarray:
    return img if img.ndim == 3 else np.repeat(img[:, :, None], 3, axis=2)


def cmd_live(args: argparse.Namespace) -> int:
    from edge.live.encode import JSON_TOPICS, MESSAGE_TOPICS
    from edge.log import codec, schemas
    from edge.log.reader import open_recording
    from edge.runtime.compose import live_server

    if not args.speed > 0:
        raise FormatError("--speed", f"must be > 0, got {args.speed}")
    cfg = load_config(args.config)
    cfg = with_overrides(cfg, {"live.enabled": True, **parse_overrides(args.set)})
    rec = open_recording(args.input)
    first = next(rec.frames((schemas.LEFT_IMAGE, schemas.DISPARITY)), None)
    if first is None or first.left is None:
        raise FormatError(str(args.input), "no frames to serve")
    shape = first.left.shape[:2]
    max_disp = float((rec.config or {}).get("stereo", {}).get("max_disp", cfg.stereo.max_disp))
    stop = threading.Event()
    old = {s: signal.signal(s, lambda *_: stop.set()) for s in _SIGNALS}
    topics = (schemas.LEFT_IMAGE, schemas.DISPARITY, schemas.POINTS, *JSON_TOPICS,
              *MESSAGE_TOPICS)  # fmt: skip
    sent = 0
    try:
        with live_server(cfg, shape, max_disp) as live:
            print(f"auv-edge live: ws://{cfg.live.host}:{live.port} ({args.input})", flush=True)
            while not stop.is_set():
                sent += _play(rec, topics, live, args.speed, stop, codec, schemas)
                if not args.loop:
                    break
            stats = live.stats()["live"]
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    print(f"served    {sent} frames, {stats['bytes']} bytes "
          f"({stats['dropped_budget']} dropped for the budget, "
          f"{stats['dropped_client']} for slow clients)")  # fmt: skip
    return 0


def _play(rec: Any, topics: tuple[str, ...], live: Any, speed: float, stop: threading.Event,
          codec: Any, schemas: Any) -> int:  # fmt: skip
    """One pass over the recording, released at log time / ``speed``; frames handed over."""
    box = live.mailbox
    t0_wall = time.monotonic()
    t0_log: int | None = None
    key: tuple[int, int] | None = None
    parts: dict[str, Any] = {}
    frames = 0

    def flush() -> None:
        nonlocal frames
        if schemas.LEFT_IMAGE not in parts or key is None:
            return
        img = _colour(parts[schemas.LEFT_IMAGE])
        if img.shape[:2] != box.shape:
            return  # a rotated file of another size: not this server's frames
        disp = parts.get(schemas.DISPARITY)
        if disp is None:
            disp = np.full(box.shape, np.nan, np.float32)
        pts, cols = parts.get(schemas.POINTS, (np.zeros((0, 3), np.float32), None))
        if cols is None:
            cols = np.full(pts.shape, 255, np.uint8)
        box.put_frame(img, disp, pts, cols, key[0], key[1])
        live.notify()
        frames += 1

    for topic, schema, msg in rec.messages(topics):
        if stop.is_set():
            break
        if t0_log is None:
            t0_log = msg.log_time
        wait = t0_wall + (msg.log_time - t0_log) / 1e9 / speed - time.monotonic()
        if wait > 0 and stop.wait(wait):
            break
        if topic == schemas.MEASUREMENT:  # encoded already: sent as recorded
            box.put_message(topic, msg.log_time, bytes(msg.data))
            live.notify()
        elif topic.startswith("/stereo/") and topic != schemas.STEREO_BAND:
            k = (msg.sequence, msg.log_time)
            if k != key:
                flush()
                key, parts = k, {}
            if topic == schemas.POINTS:
                pts, cols, _ = codec.decode_points(msg.data)
                parts[topic] = (pts, cols)
            else:
                parts[topic] = codec.decode_image(schema, msg.data)[0]
        else:
            box.put_json(topic, msg.log_time, json.loads(msg.data))
            live.notify()
    flush()
    return frames


__all__ = ["cmd_live", "register"]
