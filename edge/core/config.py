"""The one configuration tree of auv-edge: frozen dataclasses loaded from one TOML file.

    cfg = load_config("deploy/auv-edge.toml")      # or Config() for the defaults
    cfg.stereo.max_disp, cfg.camera.source, ...

Rules. Every key in the file must be a field of the tree (an unknown key is an error naming
it, with the nearest known key as a hint); every value must have the field's type (ints are
accepted for floats, nothing else is coerced); ranges and choices are checked in each
section's ``__post_init__``. Errors are :class:`~edge.core.errors.ConfigError` with the dotted
key (``stereo.max_disp``). Missing keys take the defaults, and the defaults run everything on
the simulated rig. ``schema_version`` is 1. The runtime never writes a config file; it records
the loaded tree as JSON (:func:`to_dict`) in each recording, and :func:`from_dict` rebuilds it
for replay. The reference file with every key commented is ``deploy/auv-edge.toml``.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import sys
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, get_args, get_origin

from edge.core.errors import ConfigError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

SCHEMA_VERSION = 1


def _check(key: str, ok: bool, reason: str) -> None:
    if not ok:
        raise ConfigError(key, reason)


def _choice(key: str, value: str, choices: tuple[str, ...]) -> None:
    _check(key, value in choices, f"must be one of {', '.join(choices)}; got {value!r}")


def _range(key: str, value: float, lo: float | None = None, hi: float | None = None) -> None:
    ok = math.isfinite(value) and (lo is None or value >= lo) and (hi is None or value <= hi)
    lo_s = "" if lo is None else f">= {lo}"
    hi_s = "" if hi is None else f"<= {hi}"
    _check(key, ok, f"must be {' and '.join(s for s in (lo_s, hi_s) if s)}; got {value!r}")


@dataclass(frozen=True, slots=True)
class SimConfig:
    """The simulated rig: one fish- or diver-like target moving at 0.5-1.0 m."""

    seed: int = 0
    target: str = "fish"  # fish | diver
    bubbles: bool = True  # the paper's bubble conditions, changing every few seconds
    depth_min_m: float = 0.5
    depth_max_m: float = 1.0
    backgrounds: str = (
        ""  # folder of underwater photos; "" = ../shared/data/underwater or procedural
    )
    baseline_m: float = 0.1
    realtime: bool = True  # pace frames at camera.fps; False: as fast as the pipeline takes them
    # > 0: play the first `clip` frames in a loop, pre-rendered once (cached in
    # ~/.cache/auv-edge/sim), so rendering (~0.13 s a 640x480 frame) takes no core from the
    # pipeline: the demo and bench/runtime.py show the runtime's speed, not the renderer's
    clip: int = 0

    def __post_init__(self) -> None:
        _choice("camera.sim.target", self.target, ("fish", "diver"))
        _range("camera.sim.seed", self.seed, 0)
        _range("camera.sim.depth_min_m", self.depth_min_m, 0.3, 10.0)
        _range("camera.sim.depth_max_m", self.depth_max_m, self.depth_min_m, 10.0)
        _range("camera.sim.baseline_m", self.baseline_m, 0.01, 1.0)
        _range("camera.sim.clip", self.clip, 0, 3600)


@dataclass(frozen=True, slots=True)
class OpenCVConfig:
    """Two V4L2/UVC devices, or one side-by-side device (``right`` empty)."""

    left: str = "/dev/video0"
    right: str = "/dev/video2"
    pair_tolerance_ms: float = 10.0
    timeout_s: float = 2.0  # no frame for this long: the camera has stopped

    def __post_init__(self) -> None:
        _check("camera.opencv.left", bool(self.left), "must name a device")
        _range("camera.opencv.pair_tolerance_ms", self.pair_tolerance_ms, 0.0, 1000.0)
        _range("camera.opencv.timeout_s", self.timeout_s, 0.1, 60.0)


def _vector3(key: str, value: tuple[float, ...]) -> None:
    ok = len(value) == 3 and all(
        isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) for v in value
    )
    _check(key, ok, f"must be 3 finite numbers [x, y, z]; got {list(value)!r}")


@dataclass(frozen=True, slots=True)
class CameraConfig:
    """The stereo head. ``mount_xyz_m`` / ``mount_rpy_deg``: where the left camera sits on the
    vehicle, as ``base_link -> stereo_left`` in /tf. base_link is the vehicle body in REP-103
    axes, FLU (x forward, y left, z up; ArduSub's FRD body turned 180 deg about x), so
    ``mount_xyz_m`` = [forward, left, up] of the left camera's optical centre in metres. The
    angles (fixed-axis roll about x, then pitch about y, then yaw about z, as tf's setRPY)
    turn a camera that looks forward with its image upright: all 0 looks along the vehicle's
    x; ``[0, 90, 0]`` looks straight down with the image's top to the bow (positive pitch
    tips x down in FLU)."""

    source: str = "sim"  # sim | opencv | files | mcap
    width: int = 640
    height: int = 480
    fps: float = 2.0
    path: str = ""  # files: a folder of pairs; mcap: a recording
    loop: bool = False  # files / mcap: start again at the end
    mount_xyz_m: tuple[float, ...] = (0.0, 0.0, 0.0)
    mount_rpy_deg: tuple[float, ...] = (0.0, 0.0, 0.0)
    sim: SimConfig = field(default_factory=SimConfig)
    opencv: OpenCVConfig = field(default_factory=OpenCVConfig)

    def __post_init__(self) -> None:
        _choice("camera.source", self.source, ("sim", "opencv", "files", "mcap"))
        _range("camera.width", self.width, 64, 4096)
        _range("camera.height", self.height, 64, 4096)
        _range("camera.fps", self.fps, 0.1, 120.0)
        _vector3("camera.mount_xyz_m", self.mount_xyz_m)
        _vector3("camera.mount_rpy_deg", self.mount_rpy_deg)


# The shipped networks used when nothing names one (models/NAME.onnx with its card); the
# one place these names live: edge.pipeline, the CLI, the evaluation and the benches take
# them from here. mcnet11_trans2 (MC-CNN-fast style, 11 x 11 patch, 800 steps of bubble
# stage): the best measured net with bubbles, alone and fused (BENCHMARKS.md "Issue 15: the
# post-filter, a small net's bubble stage, and the default"); msnet1w_trans before it.
DEFAULT_CNN = "mcnet11_trans2"
DEFAULT_SEG = "unet"


@dataclass(frozen=True, slots=True)
class StereoConfig:
    max_disp: int = 128
    min_disp: int = 0
    # The default cost and penalty rule are the best measured with bubbles (issue 15,
    # BENCHMARKS.md "Issue 15: the post-filter, a small net's bubble stage, and the
    # default"): on the 6 validation scenes x (clean + 8 bubble conditions), dense bad-2
    # after the fill and its median, clean / bubbles, fused + uniform with mcnet11_trans2
    # 5.52 / 10.40 %, census + guided 4.62 / 10.74 %, census + uniform 4.46 / 11.08 %, the
    # CNN cost (msnet1w_trans, the default before) 6.71 / 12.78 %. Census is best clean and
    # 3x faster (`--set stereo.cost=census` on a CPU that cannot keep up).
    cost: str = "fused"  # census | cnn | fused (census + the CNN, edge.stereo.fused)
    # SGM penalties: "uniform" (one P1, P2 per cost) or "guided" (MC-CNN's image-guided
    # rule, ~1.3x the kernel's time); per-cost settings in edge.pipeline.default_params.
    # Guided with two levels since issue 26 (``levels`` below has the figures)
    penalties: str = "guided"
    model: str = DEFAULT_CNN  # a name in models/ or a path to an .onnx with its card
    segment: bool = True
    seg_model: str = DEFAULT_SEG
    paths: int = 8
    median: int = 5  # k x k median of the valid disparities (0 off, 3, 5)
    threads: int = 2
    tile_rows: int = 480  # one feature window for a 480-row frame
    # bound on a matcher's buffers up to 640x480 px x 128 disparities; a larger frame or
    # range scales it by H x W x D (edge.stereo.matcher.workspace_for): no setting to raise
    workspace_mb: float = 160.0
    # with segment: features, cost, SGM and checks only in the target's window (its box,
    # halo and margin, over its disparity band); an unsure mask runs the whole frame
    window: bool = True
    # SGM strips are planned for this many workers (0: this machine's Numba threads). The
    # disparity depends on the strip seams, so a run records the number it used in
    # /run/config and a replay of it on a machine with other cores reproduces it bit for bit
    strips: int = 0
    # --- coarse-to-fine (issue 26; edge.stereo.pyramid, edge.pipeline) ---
    # 1: one level at full resolution (the matcher above, as before); 2 or 3: the pair is
    # first matched at 1/2 or 1/4 of its size with ``cost`` (the learned features are
    # computed there only), then each full-size pixel only near the surface found there;
    # 0: by the frame (edge.stereo.pyramid.auto_levels): 2 for the rig's 640x480x128 and
    # every shared scene, 3 for 1280x960x256 (at 2: 717 MB, 3.0 frames/s; at 3: 498 MB,
    # 5.2; on 2x enlarged scenes 3 levels are worse than 2: validation 8.27 / 15.27 % against
    # 6.66 / 14.67, training 21.28 / 28.00 against 17.24 / 26.31; BENCHMARKS.md, issue 26).
    # Validation scenes (bench/tune/coarse.py --split validation --conditions 8; dense bad-2
    # after the fill, clean / bubbles): two levels, guided, radii 2 / 12, mean width 32
    # 5.32 / 10.24 %; the same uniform 5.71 / 10.80; one level fused uniform (the default
    # before) 5.52 / 10.40, fused guided 5.23 / 10.69 (BENCHMARKS.md, issue 15)
    levels: int = 0
    # the full-size level's cost: "census", or "fused" with the coarse level's features
    # sampled at its stride (nearest; needs cost = fused)
    fine_cost: str = "census"
    # fine half-widths (full-size px): +- fine_radius around s x the coarse disparity where
    # the coarse match is valid (LR-consistent, unique) and its 3x3 neighbours agree;
    # +- edge_radius around the min..max of the valid neighbours at a depth edge or next
    # to an invalid coarse pixel; the whole band where no neighbour is valid
    fine_radius: int = 2
    edge_radius: int = 12
    # the fine level's budget: the widest range of one pixel (0: the whole band) and the
    # mean width per row (its workspace is W x range_mean_width per row, not W x D); an
    # over-full row has its widest ranges narrowed about their centres (fit_ranges)
    range_max_width: int = 0
    range_mean_width: int = 32

    def __post_init__(self) -> None:
        _range("stereo.max_disp", self.max_disp, 1, 1024)
        _range("stereo.min_disp", self.min_disp, 0, self.max_disp - 1)
        _choice("stereo.cost", self.cost, ("census", "cnn", "fused"))
        _choice("stereo.penalties", self.penalties, ("uniform", "guided"))
        _check("stereo.paths", self.paths in (4, 8), f"must be 4 or 8; got {self.paths!r}")
        _check("stereo.median", self.median in (0, 3, 5),
               f"must be 0 (off), 3 or 5; got {self.median!r}")  # fmt: skip
        _range("stereo.threads", self.threads, 1, 64)
        _range("stereo.tile_rows", self.tile_rows, 16, 4096)
        _range("stereo.workspace_mb", self.workspace_mb, 8.0, 65536.0)
        _range("stereo.strips", self.strips, 0, 1024)
        _check("stereo.levels", self.levels in (0, 1, 2, 3),
               f"must be 0 (by the frame), 1, 2 or 3; got {self.levels!r}")  # fmt: skip
        _choice("stereo.fine_cost", self.fine_cost, ("census", "fused"))
        _check("stereo.fine_cost", self.fine_cost == "census" or self.cost == "fused",
               f"fused needs stereo.cost = fused; got {self.cost!r}")  # fmt: skip
        _check("stereo.fine_cost", self.fine_cost == "census" or self.levels != 3,
               "fused reads the coarse features at stride 2: levels 0, 1 or 2")  # fmt: skip
        _range("stereo.fine_radius", self.fine_radius, 0, 64)
        _range("stereo.edge_radius", self.edge_radius, self.fine_radius, 128)
        _range("stereo.range_mean_width", self.range_mean_width, 1, 1024)
        _check("stereo.range_max_width",
               self.range_max_width == 0 or self.range_max_width >= 2 * self.edge_radius + 1,
               f"must be 0 (the whole band) or >= 2 x edge_radius + 1 "
               f"({2 * self.edge_radius + 1}); got {self.range_max_width!r}")  # fmt: skip


@dataclass(frozen=True, slots=True)
class PointsConfig:
    """Point cloud from the disparity: every ``stride``-th pixel, nearer than max_depth_m; a
    point is an outlier unless ``min_neighbours`` of its 8 grid neighbours (``stride`` px
    away) have a disparity within ``neighbour_tol_px`` of its own."""

    stride: int = 2
    max_depth_m: float = 3.0
    min_neighbours: int = 3  # 0: no outlier removal
    neighbour_tol_px: float = 1.0

    def __post_init__(self) -> None:
        _range("points.stride", self.stride, 1, 16)
        _range("points.max_depth_m", self.max_depth_m, 0.05, 100.0)
        _range("points.min_neighbours", self.min_neighbours, 0, 8)
        _range("points.neighbour_tol_px", self.neighbour_tol_px, 0.01, 100.0)


DEFAULT_TEXTURE = "texture"
DEFAULT_TEXTURE_PATTERN = "texture_pattern"


@dataclass(frozen=True, slots=True)
class TextureConfig:
    """Texture recovery (edge.infer.texture), off by default: the 3-resolution nets remove the
    bubbles and the projected pattern from the left image, recorded as
    /stereo/left/image_restored, and the points take their colours from it. ``model`` (the
    net trained on both) runs first, then ``pattern_model`` (trained on the pattern alone,
    "" = none) on its output: on held-out rendered frames with the pattern and bubbles the
    two gain 7.6 dB over the input, the first alone 6.6 (BENCHMARKS.md, issue 17). On photos
    without a pattern the second costs 1.2 dB: set it to "" for a rig without a projector.
    They run on the compute thread after the disparity (edge.runtime.compute ``compute``),
    ``threads`` ORT threads: about 0.12 s per net for a 640x480 grey frame on one core, 0.36 s
    for an RGB one (BENCHMARKS.md), so on board only at a low frame rate; offline in
    ``auv-edge replay --texture``. Models: a name in models/ or a path to an .onnx with its
    card."""

    enabled: bool = False
    model: str = DEFAULT_TEXTURE
    pattern_model: str = DEFAULT_TEXTURE_PATTERN
    threads: int = 1

    def __post_init__(self) -> None:
        _check("texture.model", bool(self.model), "must name a model (texture) or a path")
        _range("texture.threads", self.threads, 1, 64)


@dataclass(frozen=True, slots=True)
class CalibrationConfig:
    file: str = ""  # calibration set (auv-edge calibrate); "" = the sim rig's ideal pinhole
    hysteresis_m: float = 0.02
    median_frames: int = 5

    def __post_init__(self) -> None:
        _range("calibration.hysteresis_m", self.hysteresis_m, 0.0, 1.0)
        _range("calibration.median_frames", self.median_frames, 1, 100)


@dataclass(frozen=True, slots=True)
class RecorderConfig:
    """Every recorder knob (edge.log.recorder.Recorder takes this section as it is). Sizes in
    MB (10^6 bytes), durations in seconds.

    ``fsync``: "chunk" calls fsync(2) after each chunk is ended (and when a file is finished,
    and on its folder when a file is created), so a power cut loses at most the open chunk
    (<= ``chunk_flush_s``); "off" only hands the bytes to the OS, so a power cut loses
    whatever the kernel had not written back yet (up to ~30 s of dirty pages by default).
    The default is "chunk" (the vehicle's choice): measured +2.9 ms median per 2.4 MB chunk on
    the CI machine's ext4, +0.1 ms on tmpfs (BENCHMARKS.md, "Recorder fsync"), about one
    chunk a second on the record thread, against up to ~30 s of unwritten pages lost in a
    power cut with "off"; benches that measure the pipeline set "off". Before each write the
    recorder keeps room for the open chunk and the file's summary above ``min_free_mb``.
    """

    enabled: bool = True
    directory: str = "recordings"
    image_encoding: str = "raw"  # raw (foxglove.RawImage) | png (CompressedImage, lossless)
    max_file_mb: float = 2048.0
    max_file_s: float = 600.0
    chunk_flush_s: float = 1.0
    chunk_mb: float = 4.0  # a chunk also ends when it holds this much message data
    compression: str = "zstd"  # zstd | lz4 | none (per chunk)
    fsync: str = "chunk"  # chunk | off
    min_free_mb: float = 200.0

    def __post_init__(self) -> None:
        _choice("recorder.image_encoding", self.image_encoding, ("raw", "png"))
        _range("recorder.max_file_mb", self.max_file_mb, 0.001)
        _range("recorder.max_file_s", self.max_file_s, 1.0)
        _range("recorder.chunk_flush_s", self.chunk_flush_s, 0.05, 1.0)
        _range("recorder.chunk_mb", self.chunk_mb, 0.001, self.max_file_mb)
        _choice("recorder.compression", self.compression, ("zstd", "lz4", "none"))
        _choice("recorder.fsync", self.fsync, ("chunk", "off"))
        _range("recorder.min_free_mb", self.min_free_mb, 0.0)


@dataclass(frozen=True, slots=True)
class RuntimeConfig:
    queue_frames: int = 2  # capture -> compute queue; drop-oldest when full
    record_queue_frames: int = 4  # compute -> recorder queue; drop-oldest when full
    health_period_s: float = 1.0

    def __post_init__(self) -> None:
        _range("runtime.queue_frames", self.queue_frames, 1, 64)
        _range("runtime.record_queue_frames", self.record_queue_frames, 1, 64)
        _range("runtime.health_period_s", self.health_period_s, 0.1, 60.0)


@dataclass(frozen=True, slots=True)
class CaptureConfig:
    """When to record (the capture policy of edge.control): ``mode`` "command" records only
    when an operator or a mission asks; "auto" also while armed (unless ``require_armed`` is
    off) and inside the depth window. Each stop condition can be switched off."""

    mode: str = "command"  # command | auto
    require_armed: bool = True
    min_depth_m: float = 1.0
    max_depth_m: float = 300.0
    depth_hysteresis_m: float = 0.3
    stop_on_surface: bool = True
    surface_depth_m: float = 0.5
    stop_on_low_disk: bool = True
    low_disk_mib: float = 1024.0
    stop_on_over_temp: bool = True
    max_cpu_temp_c: float = 85.0
    temp_hysteresis_c: float = 5.0
    stop_on_link_lost: bool = True

    def __post_init__(self) -> None:
        _choice("mavlink.capture.mode", self.mode, ("command", "auto"))
        _check(
            "mavlink.capture.min_depth_m",
            0 <= self.min_depth_m < self.max_depth_m,
            f"need 0 <= min_depth_m < max_depth_m, got {self.min_depth_m}, {self.max_depth_m}",
        )
        for key in ("depth_hysteresis_m", "low_disk_mib", "temp_hysteresis_c", "surface_depth_m"):
            _range(f"mavlink.capture.{key}", getattr(self, key), 0.0)


WATER_DENSITY_KG_M3 = {"salt": 1025.0, "fresh": 997.0}


@dataclass(frozen=True, slots=True)
class MavlinkConfig:
    url: str = ""  # "" = off; udpin:0.0.0.0:14550, udpout:..., tcp:..., serial:/dev/ttyACM0?baud=N
    system_id: int = 0  # 0 = the autopilot's, learned from its heartbeat
    component_id: int = 100  # MAV_COMP_ID_CAMERA (BlueOS's camera manager claims 100-105)
    allowed_system_ids: tuple[int, ...] = (245, 255)  # ground stations allowed to command
    signing_key_file: str = ""  # 32-byte key, mode 0600; "" = no signing
    signing_timestamp_file: str = ""  # "" = next to the key file
    index_file: str = "recordings/.image_index.json"  # the image index, kept across restarts
    command_rate_hz: float = 20.0
    # ArduSub beats at 1 Hz: 2.5 s tolerates one lost heartbeat and still stops recording
    # within 3 s of the last one
    heartbeat_timeout_s: float = 2.5
    water: str = "salt"  # salt (1025 kg/m^3) | fresh (997): depth from raw pressure
    capture: CaptureConfig = field(default_factory=CaptureConfig)

    @property
    def water_density_kg_m3(self) -> float:
        return WATER_DENSITY_KG_M3[self.water]

    def __post_init__(self) -> None:
        _choice("mavlink.water", self.water, tuple(WATER_DENSITY_KG_M3))
        _range("mavlink.system_id", self.system_id, 0, 255)
        _range("mavlink.component_id", self.component_id, 1, 255)
        for s in self.allowed_system_ids:
            _range("mavlink.allowed_system_ids", s, 1, 255)
        _range("mavlink.command_rate_hz", self.command_rate_hz, 0.1, 1000.0)
        _range("mavlink.heartbeat_timeout_s", self.heartbeat_timeout_s, 0.5, 600.0)


@dataclass(frozen=True, slots=True)
class ProjectorConfig:
    port: str = "emulator"  # "" = off; /dev/serial/by-id/..., socket://host:port, loop://;
    # "emulator": the reference firmware on a pty in this process (the simulated rig's)
    intensity_pct: float = 80.0
    pattern_id: int = 0
    keepalive_s: float = 2.0

    def __post_init__(self) -> None:
        _range("projector.intensity_pct", self.intensity_pct, 0.0, 100.0)
        _range("projector.pattern_id", self.pattern_id, 0, 255)
        _range("projector.keepalive_s", self.keepalive_s, 0.2, 60.0)


@dataclass(frozen=True, slots=True)
class LiveConfig:
    """The live view topside (edge.live): a Foxglove WebSocket server, off by default.

    ``host`` is the address bound (loopback by default; the tether's interface on the
    vehicle); ``port`` 0 takes a free one. ``max_kbps`` is the budget of all topics together
    (kilobits per second of message data, a token bucket of one second's worth); a message
    due while the bucket is empty is dropped and counted (health ``live.dropped_budget``).
    Each topic has its own rate (Hz): images as JPEG (CompressedImage, ``image_scale`` of the
    camera's size at ``jpeg_quality``), the disparity colour-mapped as JPEG ("colour") or
    RawImage 16UC1 in 1/16 px ("16bit", 0 invalid), clouds decimated to ``max_points``. At
    most ``max_clients`` connect at a time (others get HTTP 503); a client slower than the
    budget has its oldest queued messages dropped beyond ``client_buffer_kb`` (counted,
    ``live.dropped_client``). Clients may change nothing on the vehicle unless
    ``allow_commands`` (then: the recording switch, edge.live.server).
    """

    enabled: bool = False
    host: str = "127.0.0.1"
    port: int = 8765
    max_kbps: float = 2000.0
    max_clients: int = 2
    allow_commands: bool = False
    image_hz: float = 2.0
    disparity_hz: float = 1.0
    points_hz: float = 1.0
    health_hz: float = 1.0
    state_hz: float = 5.0  # /vehicle/state and /stereo/band
    image_scale: float = 0.5
    jpeg_quality: int = 70
    disparity: str = "colour"  # colour (CompressedImage JPEG) | 16bit (RawImage 16UC1)
    max_points: int = 20000
    client_buffer_kb: float = 512.0

    def __post_init__(self) -> None:
        _check("live.host", bool(self.host), "must name an address (127.0.0.1 = loopback)")
        _range("live.port", self.port, 0, 65535)
        _range("live.max_kbps", self.max_kbps, 8.0, 1e6)
        _range("live.max_clients", self.max_clients, 1, 64)
        for key in ("image_hz", "disparity_hz", "points_hz", "health_hz", "state_hz"):
            _range(f"live.{key}", getattr(self, key), 0.0, 60.0)
        _range("live.image_scale", self.image_scale, 0.05, 1.0)
        _range("live.jpeg_quality", self.jpeg_quality, 1, 100)
        _choice("live.disparity", self.disparity, ("colour", "16bit"))
        _range("live.max_points", self.max_points, 1, 10_000_000)
        _range("live.client_buffer_kb", self.client_buffer_kb, 16.0, 65536.0)


@dataclass(frozen=True, slots=True)
class MeasureConfig:
    """The target's measurement (edge.measure, ``auv-edge measure``): per frame, the length,
    height, range and bearing of each mask component of at least ``min_area_px`` pixels;
    per target, the unflagged frames combined. ``refine``: each component is a seed, the
    target's silhouette is the pixels around it whose disparity is within ``refine_tol`` (a
    share) of the seed's disparity plane (the segmenter's mask is coarse); a silhouette over
    ``max_area_share`` of the frame is the background's (not a target). Flags: the mask
    within ``edge_margin_px`` of the border or out of the right view (cut), fewer than
    ``min_points`` depth samples or ``min_end_points`` at an end (sparse), the axis more
    than ``max_oblique_deg`` off the image plane (oblique), more of the seed on the target's
    layer beyond the silhouette's ends, ``split_share`` of its area or more (split: bubbles
    cut it, the silhouette is part of the target).
    ``erode_px``: the mask's rim left out of the depth samples; ``end_zone``: the share of
    the length at each end whose ``end_quantile`` of disparity (towards its rim: the body
    bulges towards the camera) is the end's depth. Uncertainty: ``sigma_d_px`` the
    disparity's precision (px, measured on the rig, BENCHMARKS.md issue 28), one sample in
    ``corr_px`` independent, ``mask_edge_px`` the mask's edge (px, one sigma). Frames join a
    target when their centroids are within ``max_jump_m`` and their lengths within a ratio
    of ``max_size_ratio``, at most ``max_gap_s`` apart. ``live``: the runtime measures each
    frame (edge.frame) and records ``/stereo/measurement``; its stereo then searches the
    segmenter's mask grown (edge.pipeline ``MEASURE_GROW``), so the disparity changes."""

    live: bool = False
    min_area_px: int = 400
    refine: bool = True
    refine_tol: float = 0.15
    max_area_share: float = 0.5
    edge_margin_px: int = 2
    min_points: int = 200
    min_end_points: int = 10
    max_oblique_deg: float = 35.0
    split_share: float = 0.05
    erode_px: int = 1
    end_zone: float = 0.05
    end_quantile: float = 0.1
    sigma_d_px: float = 0.2
    corr_px: float = 25.0
    # 3, not 2 (the silhouette's edge alone): the thin tips lose their disparity, a bias the
    # frames share; with `split` 2 px held 84 % of the bubbles' targets, 3 px 93 % (issue 28)
    mask_edge_px: float = 3.0
    max_jump_m: float = 0.3
    max_size_ratio: float = 1.5
    max_gap_s: float = 2.0

    def __post_init__(self) -> None:
        _range("measure.min_area_px", self.min_area_px, 1, 10_000_000)
        _range("measure.refine_tol", self.refine_tol, 0.01, 1.0)
        _range("measure.max_area_share", self.max_area_share, 0.01, 1.0)
        _range("measure.end_quantile", self.end_quantile, 0.0, 1.0)
        _range("measure.edge_margin_px", self.edge_margin_px, 1, 100)
        _range("measure.min_points", self.min_points, 3, 10_000_000)
        _range("measure.min_end_points", self.min_end_points, 1, 100_000)
        _range("measure.max_oblique_deg", self.max_oblique_deg, 0.0, 90.0)
        _range("measure.split_share", self.split_share, 0.001, 100.0)
        _range("measure.erode_px", self.erode_px, 0, 50)
        _check("measure.end_zone", 0.0 < self.end_zone <= 0.5,
               f"must be > 0 and <= 0.5; got {self.end_zone!r}")  # fmt: skip
        _range("measure.sigma_d_px", self.sigma_d_px, 0.0, 10.0)
        _range("measure.corr_px", self.corr_px, 1.0, 10_000.0)
        _range("measure.mask_edge_px", self.mask_edge_px, 0.0, 50.0)
        _range("measure.max_jump_m", self.max_jump_m, 0.001, 100.0)
        _range("measure.max_size_ratio", self.max_size_ratio, 1.0, 100.0)
        _range("measure.max_gap_s", self.max_gap_s, 0.0, 3600.0)


@dataclass(frozen=True, slots=True)
class Config:
    schema_version: int = SCHEMA_VERSION
    camera: CameraConfig = field(default_factory=CameraConfig)
    stereo: StereoConfig = field(default_factory=StereoConfig)
    points: PointsConfig = field(default_factory=PointsConfig)
    calibration: CalibrationConfig = field(default_factory=CalibrationConfig)
    recorder: RecorderConfig = field(default_factory=RecorderConfig)
    runtime: RuntimeConfig = field(default_factory=RuntimeConfig)
    mavlink: MavlinkConfig = field(default_factory=MavlinkConfig)
    projector: ProjectorConfig = field(default_factory=ProjectorConfig)
    live: LiveConfig = field(default_factory=LiveConfig)
    texture: TextureConfig = field(default_factory=TextureConfig)
    measure: MeasureConfig = field(default_factory=MeasureConfig)

    def __post_init__(self) -> None:
        _check(
            "schema_version",
            self.schema_version == SCHEMA_VERSION,
            f"this auv-edge reads schema_version {SCHEMA_VERSION}; got {self.schema_version!r}",
        )


# ---- loading ---------------------------------------------------------------------------


def _type_name(tp: Any) -> str:
    if get_origin(tp) is tuple:
        return f"a list of {_type_name(get_args(tp)[0])}"
    return {int: "an integer", float: "a number", str: "a string", bool: "true or false"}.get(
        tp, getattr(tp, "__name__", str(tp))
    )


def _convert(key: str, tp: Any, value: Any) -> Any:
    if dataclasses.is_dataclass(tp):
        _check(key, isinstance(value, dict), f"must be a table [{key}]; got {value!r}")
        return _build(typing.cast(type, tp), value, key)
    if get_origin(tp) is tuple:
        _check(key, isinstance(value, list), f"must be {_type_name(tp)}; got {value!r}")
        return tuple(_convert(key, get_args(tp)[0], v) for v in value)
    if tp is float:
        ok = isinstance(value, (int, float)) and not isinstance(value, bool)
        _check(key, ok, f"must be a number; got {value!r}")
        return float(value)
    ok = isinstance(value, tp) and not (tp is int and isinstance(value, bool))
    _check(key, ok, f"must be {_type_name(tp)}; got {value!r}")
    return value


def _build(cls: type, data: dict[str, Any], prefix: str = "") -> Any:
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    kwargs: dict[str, Any] = {}
    for k, v in data.items():
        key = f"{prefix}.{k}" if prefix else k
        if k not in names:
            near = difflib.get_close_matches(k, names, n=1)
            hint = f" (did you mean {near[0]!r}?)" if near else ""
            where = f"[{prefix}]" if prefix else "the top level"
            raise ConfigError(key, f"unknown key in {where}{hint}")
        kwargs[k] = _convert(key, hints[k], v)
    return cls(**kwargs)


def from_dict(data: dict[str, Any]) -> Config:
    """Build and validate a Config from a (TOML-shaped) dict."""
    cfg: Config = _build(Config, data)
    return cfg


# Keys added after recordings were first made, with the value the runtime ran as before each
# existed (a recording's /run/config holds every key of its day, so a key it lacks is one
# added since): a recording replays as it was made, not with a newer default.
BEFORE_ADDED: dict[str, Any] = {
    "stereo.levels": 1,  # issue 26: two levels became the default; before, one
}


def from_recorded(data: dict[str, Any]) -> Config:
    """The Config of a recording's ``/run/config`` dict: :func:`from_dict` with each key of
    :data:`BEFORE_ADDED` the recording lacks set to its value from before it existed."""
    tree = {k: dict(v) if isinstance(v, dict) else v for k, v in data.items()}
    for key, value in BEFORE_ADDED.items():
        section, name = key.split(".", 1)
        sub = tree.get(section)
        if isinstance(sub, dict) and name not in sub:
            sub[name] = value
    return from_dict(tree)


def load_config(path: str | Path | None = None) -> Config:
    """Read ``path`` (TOML); None gives the defaults. ConfigError on any problem."""
    if path is None:
        return Config()
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(str(p), "config file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(str(p), f"cannot be read ({exc})") from exc
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(str(p), f"not valid TOML: {exc}") from exc
    return from_dict(data)


def to_dict(cfg: Any) -> dict[str, Any]:
    """The tree as plain dicts, lists and scalars (JSON and TOML shaped)."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(cfg):
        v = getattr(cfg, f.name)
        if dataclasses.is_dataclass(v):
            out[f.name] = to_dict(v)
        elif isinstance(v, tuple):
            out[f.name] = list(v)
        else:
            out[f.name] = v
    return out


def with_overrides(cfg: Config, overrides: dict[str, Any]) -> Config:
    """A copy with dotted keys replaced (``{"stereo.cost": "census"}``), validated."""
    data = to_dict(cfg)
    for dotted, value in overrides.items():
        node = data
        parts = dotted.split(".")
        for part in parts[:-1]:
            _check(dotted, isinstance(node.get(part), dict), "unknown section")
            node = node[part]
        _check(dotted, parts[-1] in node, "unknown key")
        node[parts[-1]] = value
    return from_dict(data)


__all__ = [
    "BEFORE_ADDED",
    "DEFAULT_CNN",
    "DEFAULT_SEG",
    "DEFAULT_TEXTURE",
    "DEFAULT_TEXTURE_PATTERN",
    "SCHEMA_VERSION",
    "CalibrationConfig",
    "CameraConfig",
    "CaptureConfig",
    "Config",
    "LiveConfig",
    "MavlinkConfig",
    "MeasureConfig",
    "OpenCVConfig",
    "PointsConfig",
    "ProjectorConfig",
    "RecorderConfig",
    "RuntimeConfig",
    "SimConfig",
    "StereoConfig",
    "TextureConfig",
    "from_dict",
    "from_recorded",
    "load_config",
    "to_dict",
    "with_overrides",
]
