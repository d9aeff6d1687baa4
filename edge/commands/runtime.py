"""``auv-edge run``, ``auv-edge replay`` and ``auv-edge config``: the vehicle's main job.

    auv-edge run [--config FILE] [--source sim|opencv|files|mcap] [--frames N | --duration S]
                 [-o FILE] [--set KEY=VALUE ...]
    auv-edge replay IN.mcap -o OUT.mcap [--texture] [--set KEY=VALUE ...]
    auv-edge config check FILE [--vehicle] [--strict] | show [FILE]

``--set stereo.cost=census`` overrides one config key (the value is TOML: ``true``, ``2.5``,
``"text"`` or a bare word taken as a string). The summary goes to stdout as text (``--json``
for JSON).

Signals. SIGINT and SIGTERM once the run has started end it cleanly, whether sent to this
process or to its whole group (Ctrl-C, systemd's stop): the recording is closed with its
index, the summary is printed and the exit status is 0 (a stopped run is a normal end, and
systemd counts it as a success). During set-up (models, calibration, the sim's process)
either signal aborts it: exit 128 + the signal's number (130, 143), no summary.

Replay is offline whatever the recording's ``/run/config`` says (:data:`OFFLINE`): no
vehicle link, no projector, recording on and every frame processed (the mcap source is
not live); an explicit ``--set`` still wins (``--set mavlink.url=udpin:...``).

``config check`` exits 0 for a valid file, warnings included (one line each, from
edge.core.checks), 1 when ``--strict`` and there are warnings, 2 for an invalid file.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import signal
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from types import FrameType
from typing import Any

from edge.core.config import Config, load_config, to_dict, with_overrides
from edge.core.errors import ConfigError
from edge.core.overrides import parse_overrides
from edge.runtime.replay import OFFLINE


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
    p.add_argument(
        "--texture", action="store_true",
        help="also record /stereo/left/image_restored and colour the points from it",
    )  # fmt: skip
    _add_common(p)
    p.set_defaults(handler=cmd_replay)

    c = sub.add_parser("config", help="check or show a config file")
    c.add_argument("action", choices=("check", "show"))
    c.add_argument("file", type=Path, nargs="?", help="TOML config (show: default built-ins)")
    c.add_argument(
        "--vehicle", action="store_true",
        help="check: judge the file as a vehicle's (default: when it sets mavlink.url)",
    )  # fmt: skip
    c.add_argument("--strict", action="store_true", help="check: warnings fail (exit 1)")
    c.set_defaults(handler=cmd_config)


def cmd_config(args: argparse.Namespace) -> int:
    if args.action == "check":
        from edge.core.checks import check_config, is_vehicle

        if args.file is None:
            raise ConfigError("config check", "needs a FILE")
        cfg = load_config(args.file)
        vehicle = args.vehicle or is_vehicle(cfg)
        warnings = check_config(cfg, vehicle=vehicle)
        for w in warnings:
            print(f"{args.file}: warning: {w}")
        kind = "vehicle config" if vehicle else "config"
        n = len(warnings)
        print(f"{args.file}: ok ({kind}, {n} warning{'' if n == 1 else 's'})")
        return 1 if warnings and args.strict else 0
    print(json.dumps(to_dict(load_config(args.file)), indent=1))
    return 0


class _Progress:
    """The run's progress line on stderr (edge.commands.progress: a line every 10 s when
    stderr is not a terminal): the bar by ``total`` frames or ``duration`` s, if given."""

    def __init__(self, total: int | None, duration: float | None, quiet: bool) -> None:
        from edge.commands.progress import ProgressLine

        self.total, self.duration = total, duration
        self.t0 = time.monotonic()
        self.line = ProgressLine(quiet=quiet, every_s=10.0, width=160)

    def __call__(self, summary: Any, health: dict[str, Any]) -> None:
        n = summary.frames_processed
        frac = None
        if self.total:
            frac = min(1.0, n / self.total)
        elif self.duration:
            frac = min(1.0, (time.monotonic() - self.t0) / self.duration)
        lat = (health.get("latency_ms") or {}).get("total")
        faults = health.get("faults") or {}
        text = (
            f"{n} frames  {health.get('fps', 0):.2f} fps  "
            f"{'-' if lat is None else f'{lat:.0f} ms'}  "
            f"rss {health.get('rss_mb') or 0:.0f} MB"
            + (f"  FAULT {'; '.join(f'{k}: {v}' for k, v in faults.items())}" if faults else "")
        )
        self.line.update(frac, text)

    def done(self) -> None:
        self.line.close()


def _print_summary(summary: Any, as_json: bool, extra: dict[str, Any] | None = None) -> None:
    d = summary.as_dict()
    if extra:
        d.update(extra)
    if as_json:
        print(json.dumps(d, indent=1, default=str))
        return
    lat = d["latency_ms"]
    stages = "  ".join(f"{k} {v:.0f}" for k, v in lat.items() if k != "total" and v >= 0.05)
    skipped = f", {d['frames_skipped']} skipped" if d.get("frames_skipped") else ""
    print(
        f"frames     {d['frames_processed']} processed, {d['frames_recorded']} recorded "
        f"({d['frames_captured']} captured, {d['dropped_capture']} dropped before compute, "
        f"{d['dropped_record']} before recording{skipped})"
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
    for r in d.get("recording", []):
        print(f"recording  {r}")
    for f in d["faults"]:
        print(f"fault      {f}")


class Interrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM during set-up: the CLI exits 128 + ``signum``."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


@contextlib.contextmanager
def _signals(stop: threading.Event) -> Iterator[Callable[[], None]]:
    """SIGINT and SIGTERM abort the set-up (:class:`Interrupted`, so what was started is
    closed on the way out) until the yielded ``running()`` is called; from then on they
    only set ``stop``, and the run ends by itself. The old handlers come back at the end."""
    sigs = (signal.SIGINT, signal.SIGTERM)
    if threading.current_thread() is not threading.main_thread():
        yield lambda: None
        return

    def abort(signum: int, frame: FrameType | None) -> None:
        raise Interrupted(signum)

    def end(signum: int, frame: FrameType | None) -> None:
        stop.set()

    def running() -> None:
        for s in sigs:
            signal.signal(s, end)

    old = {s: signal.signal(s, abort) for s in sigs}
    try:
        yield running
    finally:
        for s, h in old.items():
            signal.signal(s, h)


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
    from edge.runtime.compose import open_run

    stop = threading.Event()
    with _signals(stop) as running:
        built = open_run(cfg, output=output, record=record, source=source, frames=frames)
        rt = built.runtime
        if on_frame is not None:
            rt.on_frame.append(on_frame)
        running()
        progress = _Progress(frames, duration, args.quiet)
        try:
            summary = built.run(stop, duration_s=duration, progress=progress)
        finally:
            progress.done()
    return rt, summary


def cmd_run(args: argparse.Namespace) -> int:
    cfg = load_config(args.config)
    over = parse_overrides(args.set)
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
    from edge.camera.mcap_source import McapSource
    from edge.runtime.replay import DisparityCheck, replay_config

    user = parse_overrides(args.set)
    if args.texture:
        user["texture.enabled"] = True
    src = McapSource(args.input)
    try:
        cfg = replay_config(src, args.input, args.output, user)
    except BaseException:
        src.close()
        raise
    # compare each frame's new disparity with the recorded one (bit for bit)
    check = DisparityCheck(src)
    counts = check.counts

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
    changed = sorted(user)
    note = (
        f"{counts['identical']} of {sum(counts.values())} frames reproduce the recorded "
        "disparity bit for bit" + (f" (config changed: {', '.join(changed)})" if changed else "")
    )
    _print_summary(summary, args.json, {"replay": note, "replay_counts": counts})
    return 0


__all__ = ["OFFLINE", "Interrupted", "cmd_config", "cmd_replay", "cmd_run", "register"]
