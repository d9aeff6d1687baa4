"""``auv-edge run``, ``auv-edge replay`` and ``auv-edge config``: the vehicle's main job.

    auv-edge run [--config FILE] [--source sim|opencv|files|mcap] [--frames N | --duration S]
                 [-o FILE] [--set KEY=VALUE ...]
    auv-edge replay IN.mcap -o OUT.mcap [--set KEY=VALUE ...]
    auv-edge config check FILE | show [FILE]

``--set stereo.cost=census`` overrides one config key (the value is TOML: ``true``, ``2.5``,
``"text"`` or a bare word taken as a string). SIGINT and SIGTERM end a run cleanly: the
recording is closed with its index. The summary goes to stdout as text (``--json`` for JSON).
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
import time
from pathlib import Path
from types import FrameType
from typing import Any

from edge.core.config import Config, load_config, to_dict, with_overrides
from edge.core.errors import ConfigError


def _value(text: str) -> Any:
    import tomllib

    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def _overrides(items: list[str]) -> dict[str, Any]:
    out = {}
    for item in items:
        key, sep, val = item.partition("=")
        if not sep or not key:
            raise ConfigError(item, "--set takes KEY=VALUE (e.g. stereo.cost=census)")
        out[key.strip()] = _value(val.strip())
    return out


def _add_common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def register(sub: argparse._SubParsersAction) -> None:
    r = sub.add_parser("run", help="the vehicle's main job: capture, match, record")
    r.add_argument("--config", type=Path, help="TOML config (default: built-in defaults)")
    r.add_argument("--source", choices=("sim", "opencv", "files", "mcap"), help="frame source")
    r.add_argument("--path", help="files: folder of pairs; mcap: a recording")
    g = r.add_mutually_exclusive_group()
    g.add_argument("--frames", type=int, help="stop after N frames")
    g.add_argument("--duration", type=float, help="stop after S seconds")
    r.add_argument("-o", "--output", type=Path, help="recording file (default recordings/<UTC>)")
    r.add_argument("--no-record", action="store_true", help="do not record")
    r.add_argument("--mavlink", help="vehicle link URL (e.g. udpout:127.0.0.1:14550)")
    _add_common(r)
    r.set_defaults(handler=cmd_run)

    p = sub.add_parser("replay", help="re-run the pipeline on a recording's raw frames")
    p.add_argument("input", type=Path, help="recording (.mcap, or a folder of rotated files)")
    p.add_argument("-o", "--output", type=Path, required=True, help="new recording")
    _add_common(p)
    p.set_defaults(handler=cmd_replay)

    c = sub.add_parser("config", help="check or show a config file")
    c.add_argument("action", choices=("check", "show"))
    c.add_argument("file", type=Path, nargs="?", help="TOML config (show: default built-ins)")
    c.set_defaults(handler=cmd_config)


def cmd_config(args: argparse.Namespace) -> int:
    if args.action == "check":
        if args.file is None:
            raise ConfigError("config check", "needs a FILE")
        load_config(args.file)
        print(f"{args.file}: ok")
        return 0
    print(json.dumps(to_dict(load_config(args.file)), indent=1))
    return 0


class _Progress:
    """A one-line progress bar on stderr (a line every 10 s when stderr is not a terminal)."""

    def __init__(self, total: int | None, duration: float | None, quiet: bool) -> None:
        self.total, self.duration, self.quiet = total, duration, quiet
        self.tty = sys.stderr.isatty()
        self.t0 = time.monotonic()
        self.last = 0.0

    def __call__(self, summary: Any, health: dict[str, Any]) -> None:
        if self.quiet:
            return
        now = time.monotonic()
        if not self.tty and now - self.last < 10.0:
            return
        self.last = now
        n = summary.frames_processed
        frac = None
        if self.total:
            frac = min(1.0, n / self.total)
        elif self.duration:
            frac = min(1.0, (now - self.t0) / self.duration)
        bar = ""
        if frac is not None:
            k = int(30 * frac)
            bar = "[" + "#" * k + "." * (30 - k) + f"] {100 * frac:3.0f}% "
        lat = (health.get("latency_ms") or {}).get("total")
        faults = health.get("faults") or {}
        line = (
            f"{bar}{n} frames  {health.get('fps', 0):.2f} fps  "
            f"{'-' if lat is None else f'{lat:.0f} ms'}  "
            f"rss {health.get('rss_mb') or 0:.0f} MB"
            + (f"  FAULT {'; '.join(f'{k}: {v}' for k, v in faults.items())}" if faults else "")
        )
        end = "\r" if self.tty else "\n"
        sys.stderr.write(line.ljust(100)[:160] + end)
        sys.stderr.flush()

    def done(self) -> None:
        if not self.quiet and self.tty:
            sys.stderr.write("\n")


def _print_summary(summary: Any, as_json: bool, extra: dict[str, Any] | None = None) -> None:
    d = summary.as_dict()
    if extra:
        d.update(extra)
    if as_json:
        print(json.dumps(d, indent=1, default=str))
        return
    lat = d["latency_ms"]
    stages = "  ".join(f"{k} {v:.0f}" for k, v in lat.items() if k != "total" and v >= 0.05)
    print(
        f"frames     {d['frames_processed']} processed, {d['frames_recorded']} recorded "
        f"({d['frames_captured']} captured, {d['dropped_capture']} dropped before compute, "
        f"{d['dropped_record']} before recording)"
    )
    print(f"rate       {d['fps']:.2f} frames/s over {d['wall_s']:.1f} s")
    if lat:
        print(f"latency    {lat.get('total', 0):.0f} ms per frame (median): {stages} ms")
    print(f"peak RSS   {d['peak_rss_mb']:.0f} MB" if d["peak_rss_mb"] else "peak RSS   n/a")
    for f in d["files"]:
        print(f"file       {f}")
    rec = d.get("recorder") or {}
    if rec.get("reason"):
        print(f"recorder   {rec.get('state')}: {rec['reason']}")
    for k in ("replay",):
        if k in d:
            print(f"{k:<10} {d[k]}")
    for f in d["faults"]:
        print(f"fault      {f}")


def _stop_on_signals(stop: threading.Event) -> None:
    def handler(signum: int, frame: FrameType | None) -> None:
        stop.set()

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, handler)
        signal.signal(signal.SIGTERM, handler)


def _build_and_run(
    cfg: Config,
    args: argparse.Namespace,
    *,
    frames: int | None,
    duration: float | None,
    output: Path | None,
    record: bool,
    source: Any = None,
    on_frame: Any = None,
) -> tuple[Any, Any]:
    from edge.runtime.app import Runtime

    sink = None
    if record:
        from edge.runtime.sink import open_sink

        sink = open_sink(cfg, output)
    try:
        rt = Runtime(cfg, source=source, sink=sink, frames=frames)
    except BaseException:
        if sink is not None:
            sink.close()
        raise
    if on_frame is not None:
        rt.on_frame.append(on_frame)
    stop = threading.Event()
    _stop_on_signals(stop)
    progress = _Progress(frames, duration, args.quiet)
    try:
        summary = rt.run(stop, duration_s=duration, progress=progress)
    finally:
        progress.done()
    return rt, summary


def cmd_run(args: argparse.Namespace) -> int:
    cfg = load_config(args.config)
    over = _overrides(args.set)
    if args.source:
        over["camera.source"] = args.source
    if args.path:
        over["camera.path"] = args.path
    if args.mavlink:
        over["mavlink.url"] = args.mavlink
    if over:
        cfg = with_overrides(cfg, over)
    if args.frames is not None and args.frames < 1:
        raise ConfigError("--frames", f"must be >= 1, got {args.frames}")
    if args.duration is not None and not args.duration > 0:
        raise ConfigError("--duration", f"must be > 0, got {args.duration}")
    record = cfg.recorder.enabled and not args.no_record
    _, summary = _build_and_run(
        cfg, args, frames=args.frames, duration=args.duration, output=args.output, record=record
    )
    _print_summary(summary, args.json)
    return 0


def cmd_replay(args: argparse.Namespace) -> int:
    import numpy as np

    from edge.camera.mcap_source import McapSource
    from edge.core.config import from_dict
    from edge.core.errors import FormatError

    src = McapSource(args.input)
    recorded = src.recording.config
    if recorded is None:
        raise FormatError(str(args.input), "no /run/config in the recording: cannot replay it")
    cfg = from_dict(recorded)
    over = _overrides(args.set)
    over["camera.source"] = "mcap"
    over["camera.path"] = str(args.input)
    over["camera.width"], over["camera.height"] = src.size[1], src.size[0]
    cfg = with_overrides(cfg, over)
    # compare each frame's new disparity with the recorded one (bit for bit)
    counts = {"identical": 0, "different": 0, "no_recorded": 0}

    def check(slot: Any) -> None:
        ref = src.recorded_disparity(slot.info.index)
        if ref is None:
            counts["no_recorded"] += 1
        elif ref.shape == slot.disparity.shape and np.array_equal(
            ref.view(np.uint32), slot.disparity.view(np.uint32)
        ):
            counts["identical"] += 1
        else:
            counts["different"] += 1

    _, summary = _build_and_run(
        cfg,
        args,
        frames=None,
        duration=None,
        output=args.output,
        record=True,
        source=src,
        on_frame=check,
    )
    changed = sorted(set(_overrides(args.set)))
    note = (
        f"{counts['identical']} of {sum(counts.values())} frames reproduce the recorded "
        "disparity bit for bit" + (f" (config changed: {', '.join(changed)})" if changed else "")
    )
    _print_summary(summary, args.json, {"replay": note, "replay_counts": counts})
    return 0


__all__ = ["cmd_config", "cmd_replay", "cmd_run", "register"]
