"""``auv-edge doctor [--config FILE] [--json]``: is this vehicle ready to run?

One line per check, ``PASS`` / ``WARN`` / ``FAIL``, what was found and, unless it passed,
the fix. Exit status 1 when any check fails (0 with warnings), 2 for a config that does not
load. ``--json``: a list of ``{"check", "status", "detail", "fix"}`` objects.

The checks use the runtime's own parts, so what passes here is what the service will open:
the frame source (``edge.runtime.compose.open_source``: open, size, frame rate, pairing), the
projector driver (HELLO handshake, firmware version), the MAVLink adapter (an autopilot's
heartbeat, the component id free, SYSTEM_TIME against this clock; doctor listens first and
speaks as a ground station of its own, never as the id it checks), the calibration file
against the cameras, the recording disk (free space, a short sustained fsynced write against
the recording rate), the models' sha256 (their cards), the CPU (features, cores against the
configured threads) and the Numba cache. Run it with the service stopped: the service holds
the cameras, the serial line and the component id.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import platform
import tempfile
import time
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from edge.core.config import Config, load_config
from edge.runtime.health import disk_usage

PASS, WARN, FAIL = "pass", "warn", "fail"
BLUEOS_CAMERA_IDS = range(100, 106)  # BlueOS's camera manager claims these component ids
MAVLINK_LISTEN_S = 3.5  # ArduSub beats at 1 Hz and sends SYSTEM_TIME at about 1 Hz
MAVLINK_QUIET_S = 1.0  # listen this long before saying anything (see check_mavlink)
# Doctor's own MAVLink identity: a ground station's (MAV_TYPE_GCS from component 190,
# MAV_COMP_ID_MISSIONPLANNER) on system 254, which no vehicle part uses and which is not
# ArduPilot's SYSID_MYGCS (255: its heartbeat would count as the pilot's GCS for failsafes).
PROBE_SYSID, PROBE_COMPID = 254, 190
WRITE_TEST_S = 2.0  # the sustained write lasts about this long (at least 16 MB)


@dataclass(frozen=True, slots=True)
class Check:
    check: str
    status: str  # pass | warn | fail
    detail: str
    fix: str = ""

    def line(self) -> str:
        fix = f" -> fix: {self.fix}" if self.fix and self.status != PASS else ""
        return f"{self.status.upper():<4} {self.check}: {self.detail}{fix}"


def register(sub: argparse._SubParsersAction) -> None:
    d = sub.add_parser("doctor", help="check cameras, projector, link, disk, models, CPU")
    d.add_argument("--config", type=Path, help="TOML config (default /etc/auv-edge/auv-edge.toml)")
    d.add_argument("--json", action="store_true", help="print the checks as JSON")
    d.set_defaults(handler=cmd_doctor)


def cmd_doctor(args: argparse.Namespace) -> int:
    path = args.config
    if path is None and Path("/etc/auv-edge/auv-edge.toml").is_file():
        path = Path("/etc/auv-edge/auv-edge.toml")
    cfg = load_config(path)  # ConfigError: one line, exit 2 (edge.cli)
    results = []
    for fn in CHECKS:
        for c in _guarded(fn, cfg):
            results.append(c)
            if not args.json:
                print(c.line(), flush=True)
    fails = sum(c.status == FAIL for c in results)
    warns = sum(c.status == WARN for c in results)
    if args.json:
        print(json.dumps([asdict(c) for c in results], indent=1))
    else:
        print(f"{len(results)} checks: {fails} failed, {warns} warnings")
    return 1 if fails else 0


def _guarded(fn: Callable[[Config], Iterator[Check]], cfg: Config) -> list[Check]:
    """A check that raises is a failed check naming the error, not a doctor that crashes."""
    name = fn.__name__.removeprefix("check_")
    out: list[Check] = []
    try:
        out.extend(fn(cfg))
    except Exception as exc:
        out.append(Check(name, FAIL, f"{type(exc).__name__}: {exc}", "see the error above"))
    return out


# -- the checks, in the order an operator fixes things ------------------------------------


def check_config(cfg: Config) -> Iterator[Check]:
    from edge.core.checks import check_config as warnings_of
    from edge.core.checks import is_vehicle

    ws = [w for w in warnings_of(cfg, vehicle=is_vehicle(cfg)) if w.key != "calibration.file"]
    if not ws:
        yield Check("config", PASS, "no warnings")
    for w in ws:  # calibration.file is the calibration check's
        what, _, fix = w.message.partition("; ")
        yield Check("config", WARN, f"{w.key}: {what}", fix)


def check_cameras(cfg: Config) -> Iterator[Check]:
    from edge.camera import EndOfStream, SourceError
    from edge.runtime.compose import open_source

    cam = cfg.camera
    want = 4
    src = open_source(cfg, frames=want)
    H, W = src.size  # a files folder's own size, else camera.width / height
    what = f"{cam.source} {' + '.join(d for d in (cam.opencv.left, cam.opencv.right) if d)}"
    if cam.source != "opencv":
        what = cam.source if not cam.path else f"{cam.source} {cam.path}"
    left, right = np.zeros((H, W), np.uint8), np.zeros((H, W), np.uint8)
    stamps: list[int] = []
    try:
        src.open()
        t_end = time.monotonic() + max(5.0, want / cam.fps + 3.0)
        while len(stamps) < want and time.monotonic() < t_end:
            try:
                info = src.read(left, right, timeout_s=1.0)
            except EndOfStream:
                break
            if info is not None:
                stamps.append(info.stamp_ns)
    except SourceError as exc:
        yield Check("cameras", FAIL, f"{what}: {exc.reason}", _camera_fix(cfg))
        return
    finally:
        src.close()
    if not stamps:
        yield Check("cameras", FAIL, f"{what}: opened, but no frame came", _camera_fix(cfg))
        return
    detail = f"{what}: {W}x{H}, {len(stamps)} pairs"
    if len(stamps) >= 2 and src.live:
        fps = (len(stamps) - 1) / ((stamps[-1] - stamps[0]) / 1e9 or 1e-9)
        detail += f" at {fps:.2f} frames/s (camera.fps {cam.fps:g})"
        if fps < 0.8 * cam.fps:
            yield Check(
                "cameras",
                WARN,
                detail,
                "the cameras deliver fewer frames than camera.fps: lower it, or "
                "check their exposure (a long one caps the rate) and the USB bus",
            )
            return
    unpaired = src.unpaired
    if unpaired:
        detail += f", {unpaired} frames not paired within {cam.opencv.pair_tolerance_ms:g} ms"
        if unpaired > len(stamps):
            yield Check(
                "cameras",
                WARN,
                detail,
                "the two cameras drift apart: hardware-trigger them, or raise "
                "camera.opencv.pair_tolerance_ms",
            )
            return
    yield Check("cameras", PASS, detail)


def _camera_fix(cfg: Config) -> str:
    if cfg.camera.source == "opencv":
        return (
            "plug the cameras in and set camera.opencv.left/right to their /dev/v4l/by-id/ "
            "names (`ls -l /dev/v4l/by-id/`); the user needs the video group"
        )
    return "check camera.source and camera.path"


def check_projector(cfg: Config) -> Iterator[Check]:
    from firmware_interface.projector import ProjectorDriver
    from firmware_interface.projector.errors import (
        ProjectorError,
        ProjectorLinkDown,
        ProjectorVersionError,
    )

    port = cfg.projector.port
    if not port:
        yield Check("projector", PASS, 'off (projector.port = "")')
        return
    with _projector_port(port) as url:
        drv = ProjectorDriver(url, keepalive_s=cfg.projector.keepalive_s)
        try:
            drv.open(background=False)
            st = drv.refresh_status()
        except ProjectorLinkDown as exc:
            yield Check(
                "projector",
                FAIL,
                f"{port}: {exc.reason}",
                "plug in the projector's USB-UART and set projector.port to its "
                "/dev/serial/by-id/ name (`ls -l /dev/serial/by-id/`); the user needs "
                "the dialout group",
            )
            return
        except ProjectorVersionError as exc:
            yield Check(
                "projector",
                FAIL,
                f"{port}: {exc}",
                "update the projector's firmware to this auv-edge's protocol "
                "(firmware_interface/projector/SPEC.md)",
            )
            return
        except ProjectorError as exc:
            yield Check(
                "projector",
                FAIL,
                f"{port}: no handshake ({exc})",
                "is the projector powered? is projector.port its controller (not "
                "the autopilot)? 115200 8N1 unless ?baud=",
            )
            return
        finally:
            drv.close(turn_off=False)
    faults = f", faults {', '.join(st.faults)}" if st.faults else ""
    detail = f"{port}: handshake ok, firmware {st.fw_version}{faults}"
    if st.faults:
        yield Check("projector", WARN, detail, "see the projector's faults (temperature, battery)")
    else:
        yield Check("projector", PASS, detail)


@contextlib.contextmanager
def _projector_port(port: str) -> Iterator[str]:
    """``emulator``: serve the reference firmware on a pty for the check (the sim rig's)."""
    if port != "emulator":
        yield port
        return
    from firmware_interface.projector.emulator import serve_emulator

    with serve_emulator() as emu:
        yield emu.port_path


def check_mavlink(cfg: Config) -> Iterator[Check]:
    from firmware_interface.mavlink.errors import MavlinkError
    from firmware_interface.mavlink.link import MavlinkLink
    from firmware_interface.mavlink.messages import (
        MAV_AUTOPILOT_INVALID,
        MAV_TYPE_GCS,
        Heartbeat,
        HeartbeatOut,
        SystemTime,
    )

    m = cfg.mavlink
    comp = m.component_id
    if m.url and comp in BLUEOS_CAMERA_IDS:  # free now, but the camera manager may start later
        yield Check(
            "mavlink.component_id",
            WARN,
            f"{comp} is in 100-105, which BlueOS's camera manager claims",
            "on BlueOS set mavlink.component_id outside 100-105 (deploy/blueos uses 192, "
            "MAV_COMP_ID_ONBOARD_COMPUTER2); without BlueOS 100 is the camera id "
            "QGroundControl's camera panel looks for",
        )
    if not m.url:
        yield Check("mavlink", PASS, 'off (mavlink.url = ""): no vehicle link, no clock check')
        return
    # Never as the id under test: ArduPilot's routing (MAVLink_routing.cpp, and
    # mavlink-router alike) learns which link each (sysid, compid) speaks on and forwards a
    # heartbeat to no link where its sender was learned, so a probe as 1/100 made the
    # running camera's heartbeats unreachable here ("free" while it ran) and on this port
    # until the autopilot rebooted. And listen first: over serial, TCP or a bound UDP port
    # the traffic comes unasked and doctor never speaks; a router's UDP server (udpout)
    # only answers who spoke, so after MAVLINK_QUIET_S of silence doctor beats once a
    # second and listens MAVLINK_LISTEN_S from its first beat.
    link = MavlinkLink(m.url, source_system=PROBE_SYSID, source_component=PROBE_COMPID)
    autopilot: Heartbeat | None = None
    taken = False
    skew_s: float | None = None
    try:
        link.open()
        start = time.monotonic()
        end = start + MAVLINK_LISTEN_S
        heard = False
        next_hb: float | None = None  # None: not speaking
        while time.monotonic() < end:
            now = time.monotonic()
            if next_hb is None and not heard and now >= start + MAVLINK_QUIET_S:
                next_hb = now
                end = now + MAVLINK_LISTEN_S
            if next_hb is not None and now >= next_hb:
                link.send(HeartbeatOut(type=MAV_TYPE_GCS))
                next_hb = now + 1.0
            msgs = link.recv()
            heard = heard or bool(msgs)
            for msg in msgs:
                if isinstance(msg, Heartbeat):
                    if msg.autopilot != MAV_AUTOPILOT_INVALID and autopilot is None:
                        autopilot = msg
                    if msg.compid == comp and (autopilot is None or msg.sysid == autopilot.sysid):
                        taken = True
                elif isinstance(msg, SystemTime) and msg.time_unix_usec:
                    skew_s = time.time() - msg.time_unix_usec / 1e6
            time.sleep(0.05)
    except MavlinkError as exc:
        yield Check(
            "mavlink",
            FAIL,
            f"{m.url}: {exc}",
            "check mavlink.url: BlueOS/mavlink-router need a UDP server endpoint for "
            "it (udpout:127.0.0.1:PORT), or the autopilot's serial port",
        )
        return
    finally:
        link.close()
    if autopilot is None:
        yield Check(
            "mavlink",
            FAIL,
            f"{m.url}: no autopilot heartbeat in {MAVLINK_LISTEN_S:g} s",
            "is the autopilot powered and the router endpoint up? (BlueOS: Vehicle > "
            "MAVLink Endpoints)",
        )
        return
    yield Check("mavlink", PASS, f"{m.url}: heartbeat of system {autopilot.sysid}")
    if taken:
        yield Check(
            "mavlink.component_id",
            FAIL,
            f"{comp} already sends heartbeats on system {autopilot.sysid}",
            "stop the other component (a running auv-edge service? BlueOS's camera "
            "manager takes 100-105) or pick a free mavlink.component_id",
        )
    else:
        yield Check("mavlink.component_id", PASS, f"{comp} is free on system {autopilot.sysid}")
    if skew_s is None:
        yield Check(
            "clock",
            WARN,
            "no SYSTEM_TIME with a time from the autopilot",
            "the autopilot has no time yet (GPS or the ground station sets it); "
            "photo and recording times are this computer's",
        )
    elif abs(skew_s) > 1.0:
        yield Check(
            "clock",
            WARN,
            f"this clock is {skew_s:+.1f} s from the autopilot's",
            "enable NTP or chrony on the companion computer (BlueOS syncs it from "
            "the ground station)",
        )
    else:
        yield Check("clock", PASS, f"within {abs(skew_s):.2f} s of the autopilot's")


def check_calibration(cfg: Config) -> Iterator[Check]:
    from edge.geometry.calibration import read_calibration

    file = cfg.calibration.file
    live = cfg.camera.source in ("opencv", "files")
    if not file:
        if live:
            yield Check(
                "calibration",
                FAIL,
                "calibration.file is not set: ranges and points would be invented",
                "calibrate the rig behind its port (`auv-edge calibrate`) and set calibration.file",
            )
        else:
            yield Check("calibration", PASS, f"the {cfg.camera.source} source's own rig")
        return
    if not Path(file).is_file():
        yield Check(
            "calibration",
            FAIL,
            f"{file} does not exist (the run would stop)",
            "copy the calibration set there or fix calibration.file",
        )
        return
    calset = read_calibration(file)
    w, h = calset.image_size
    if (w, h) != (cfg.camera.width, cfg.camera.height):
        yield Check(
            "calibration",
            FAIL,
            f"{file} is for {w}x{h}, the cameras run at {cfg.camera.width}x{cfg.camera.height}",
            "set camera.width/height to the calibration's, or calibrate at this size",
        )
        return
    yield Check("calibration", PASS, f"{file}: {w}x{h}, {len(calset.bands)} depth bands")


def recording_rate_mb_s(cfg: Config) -> float:
    """What the recorder writes at most (MB/s, before compression): the left image (RGB),
    the right (grey), the float32 disparity and the points (x y z float32 + rgb) per frame."""
    px = cfg.camera.width * cfg.camera.height
    points = px / cfg.points.stride**2 * (12 + 3)
    return (px * (3 + 1 + 4) + points) * cfg.camera.fps / 1e6


def check_disk(cfg: Config) -> Iterator[Check]:
    folder = Path(cfg.recorder.directory)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        yield Check(
            "disk",
            FAIL,
            f"{folder}: cannot create ({exc.strerror})",
            "create it, owned by the auv-edge user (install.sh does)",
        )
        return
    free_mb = disk_usage(folder).free / 1e6  # the recorder's MB
    rate = recording_rate_mb_s(cfg)
    need_mb = max(cfg.recorder.min_free_mb, cfg.mavlink.capture.low_disk_mib * 1.048576)
    minutes = (free_mb - need_mb) / rate / 60 if rate > 0 else float("inf")
    left_min = max(0.0, minutes)
    detail = f"{folder}: {free_mb / 1e3:.1f} GB free, about {left_min:.0f} min of recording"
    if free_mb < need_mb:
        yield Check(
            "disk",
            FAIL,
            detail,
            f"free at least {need_mb:.0f} MB (old recordings: copy them off and delete them)",
        )
    elif minutes < 30:
        yield Check("disk", WARN, detail, "free space for a longer mission")
    else:
        yield Check("disk", PASS, detail)
    try:
        speed = _write_speed_mb_s(folder, max(16.0, rate * WRITE_TEST_S))
    except OSError as exc:
        yield Check(
            "disk write",
            FAIL,
            f"{folder}: {exc.strerror or exc}",
            "the recording folder must be writable by the auv-edge user",
        )
        return
    detail = f"{speed:.0f} MB/s sustained (fsynced), recording needs up to {rate:.1f} MB/s"
    if speed < rate:
        yield Check(
            "disk write",
            FAIL,
            detail,
            "record to a faster disk (a USB 3 SSD), or lower camera.fps / the image size",
        )
    elif speed < 2 * rate:
        yield Check(
            "disk write",
            WARN,
            detail,
            "little headroom: a slower moment of the card drops frames; a faster disk is safer",
        )
    else:
        yield Check("disk write", PASS, detail)


def _write_speed_mb_s(folder: Path, total_mb: float) -> float:
    """Write ``total_mb`` of incompressible data in 4 MB chunks, each fsynced (as the
    recorder's chunks are), into a temporary file in ``folder``; MB/s over the whole."""
    block = np.random.default_rng(0).integers(0, 256, 4 << 20, np.uint8).tobytes()
    n = max(1, round(total_mb * 1e6 / len(block)))
    fd, name = tempfile.mkstemp(prefix=".doctor-", dir=folder)
    try:
        t0 = time.perf_counter()
        for _ in range(n):
            os.write(fd, block)
            os.fsync(fd)
        dt = time.perf_counter() - t0
    finally:
        os.close(fd)
        os.unlink(name)
    return n * len(block) / 1e6 / max(dt, 1e-6)


def check_models(cfg: Config) -> Iterator[Check]:
    from edge.core.errors import ModelError
    from edge.infer.session import load_model

    st = cfg.stereo
    names = ([st.model] if st.cost in ("cnn", "fused") else []) + (
        [st.seg_model] if st.segment and st.cost != "census" else []
    )
    if not names:
        yield Check("models", PASS, f"stereo.cost = {st.cost!r} needs no model")
        return
    for name in names:
        try:
            mf = load_model(name)
        except ModelError as exc:
            yield Check(
                "models",
                FAIL,
                str(exc),
                "reinstall auv-edge (install.sh) or point "
                "stereo.model / stereo.seg_model at a model with its card",
            )
            continue
        yield Check("models", PASS, f"{mf.path.name}: sha256 {mf.sha256[:12]}... matches its card")


def check_cpu(cfg: Config) -> Iterator[Check]:
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    flags: set[str] = set()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith(("flags", "Features")):
                flags.update(line.split(":", 1)[1].split())
    except OSError:
        pass
    arch = platform.machine()
    want = {"x86_64": ("avx2", "fma"), "aarch64": ("asimd",)}.get(arch, ())
    missing = [f for f in want if f not in flags]
    have = " ".join(f for f in want if f in flags) or "no SIMD flags read"
    detail = f"{arch}, {cores} cores; {have}"
    if missing:
        yield Check(
            "cpu",
            WARN,
            f"{detail}; missing {' '.join(missing)}",
            "the kernels run without these, slower: expect a lower frame rate than BENCHMARKS.md",
        )
    else:
        yield Check("cpu", PASS, detail)
    threads = cfg.stereo.threads
    if cores and threads > cores:
        yield Check(
            "cpu threads",
            WARN,
            f"stereo.threads = {threads} on {cores} cores",
            f"set stereo.threads <= {cores}: more threads than cores contend",
        )
    else:
        yield Check("cpu threads", PASS, f"stereo.threads = {threads} on {cores} cores")


def check_numba_cache(cfg: Config) -> Iterator[Check]:
    from edge.stereo._jit import configure_cache

    folder = configure_cache() or Path(os.environ.get("NUMBA_CACHE_DIR") or "__pycache__")
    if not folder.is_dir() or not os.access(folder, os.W_OK):
        yield Check(
            "numba cache",
            WARN,
            f"{folder}: missing or not writable",
            "every start compiles the kernels (about 25 s): set NUMBA_CACHE_DIR to a "
            "writable folder (the unit uses /var/cache/auv-edge/numba)",
        )
        return
    n = sum(1 for _ in folder.rglob("*.nbi"))
    if n == 0:
        yield Check(
            "numba cache",
            WARN,
            f"{folder}: empty",
            "the first start compiles the kernels (about 25 s): warm it before the vehicle "
            "goes out (install.sh does; or `auv-edge run --source sim --frames 2 --no-record` "
            "with this config, as the service's user)",
        )
    else:
        yield Check("numba cache", PASS, f"{folder}: {n} compiled kernels")


CHECKS: tuple[Callable[[Config], Iterator[Check]], ...] = (
    check_config,
    check_cameras,
    check_projector,
    check_mavlink,
    check_calibration,
    check_disk,
    check_models,
    check_cpu,
    check_numba_cache,
)

__all__ = ["CHECKS", "FAIL", "PASS", "WARN", "Check", "cmd_doctor", "recording_rate_mb_s"]
