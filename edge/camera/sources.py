"""The frame sources: sim, files, opencv (mcap lives in edge.camera.mcap_source).

Each fills the caller's uint8 grey buffers of ``size`` = (H, W), and the optional uint8
(H, W, 3) RGB ``colour`` buffer of the left image (see edge.camera).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np

from edge.camera import (
    EndOfStream,
    FrameError,
    FrameInfo,
    PinholeRig,
    SourceDefaults,
    SourceError,
    check_buffers,
    grey_to_colour,
)
from edge.core.config import CameraConfig
from edge.core.errors import ImageReadError, ShapeMismatchError
from edge.formats.images import IMAGE_SUFFIXES, read_image

# the defaults are the runtime's ([camera], [camera.sim]): one place, edge.core.config
_CAM = CameraConfig()
_SIM = _CAM.sim

if TYPE_CHECKING:
    from edge.core.config import SimConfig


def _grey_into(img: np.ndarray, out: np.ndarray, what: str, *, bgr: bool = False) -> None:
    """RGB (BGR) or grey image -> the grey buffer ``out`` (ShapeMismatchError if sizes differ)."""
    if img.shape[:2] != out.shape:
        raise ShapeMismatchError(what, img.shape[:2], out.shape)
    if img.ndim == 2:
        out[...] = img
    else:
        code = cv2.COLOR_BGR2GRAY if bgr else cv2.COLOR_RGB2GRAY
        cv2.cvtColor(np.ascontiguousarray(img), code, dst=out)


def _colour_into(img: np.ndarray, out: np.ndarray | None, *, bgr: bool = False) -> bool:
    """RGB (BGR) or grey image (sizes checked by :func:`_grey_into`) -> the RGB buffer
    ``out`` (a grey image into all three channels); True when ``img`` has colour."""
    if img.ndim == 2:
        grey_to_colour(img, out)
        return False
    if out is not None:
        if bgr:  # a side-by-side half is a strided view: cvtColor takes it without a copy
            cv2.cvtColor(img, cv2.COLOR_BGR2RGB, dst=out)
        else:
            out[...] = img
    return True


def rig_params(sim: SimConfig, fps: float) -> dict[str, Any]:
    """The keyword arguments of edge.sim.rig.SimRig (and of :class:`SimSource`, which takes
    the same names) for the ``[camera.sim]`` table at ``fps``: the one mapping, used by the
    runtime's source and by bench/runtime.py's OpenCV frames."""
    return dict(
        seed=sim.seed, fps=float(fps), kind=sim.target, bubbles=sim.bubbles,
        depth_range_m=(sim.depth_min_m, sim.depth_max_m), backgrounds=sim.backgrounds or None,
        baseline_m=sim.baseline_m,
    )  # fmt: skip


class SimSource(SourceDefaults):
    """The simulated rig (edge.sim.rig.SimRig): frame i at i / fps seconds.

    ``realtime``: paced at ``fps`` like a camera (live: the runtime drops frames when it
    falls behind); otherwise every frame is delivered as fast as it is taken, so a run is
    deterministic. ``frames``: stop after this many (None: endless). ``process``: render in
    a child process (edge.camera.sim_worker; the default, as a camera is a device of its
    own), else in this one. ``clip`` > 0 (with ``process``): the rig's first ``clip`` frames
    pre-rendered once and played in a loop (frame i shows clip frame i mod clip; the
    timestamps keep counting), so the renderer takes no core from the pipeline.
    ``stall_s``: a realtime run's stall (``camera.opencv.timeout_s``, as for every live
    source the runtime builds).
    """

    name = "sim"
    calibrated = True  # the rig's own pinhole: exact by construction

    def __init__(
        self,
        size: tuple[int, int],
        *,
        fps: float = _CAM.fps,
        seed: int = _SIM.seed,
        kind: str = _SIM.target,
        bubbles: bool = _SIM.bubbles,
        depth_range_m: tuple[float, float] = (_SIM.depth_min_m, _SIM.depth_max_m),
        backgrounds: str | None = None,
        baseline_m: float = _SIM.baseline_m,
        realtime: bool = _SIM.realtime,
        frames: int | None = None,
        clock_ns: Callable[[], int] = time.time_ns,
        process: bool = True,
        clip: int = _SIM.clip,
        stall_s: float = _CAM.opencv.timeout_s,
    ) -> None:
        self.size = (int(size[0]), int(size[1]))
        self.stall_s = float(stall_s)
        self.fps = float(fps)
        self.live = bool(realtime)
        self.frames = frames
        self._clock_ns = clock_ns
        kwargs = dict(
            seed=seed, fps=fps, kind=kind, bubbles=bubbles, depth_range_m=depth_range_m,
            backgrounds=backgrounds or None, baseline_m=baseline_m,
        )  # fmt: skip
        self._kwargs = kwargs
        if clip and not process:
            raise ValueError("a pre-rendered clip is played by the simulator process")
        self.clip = int(clip)
        self.rig = None
        self.worker = None
        if process:
            from edge.camera.sim_worker import SimWorker

            self.worker = SimWorker(self.size, kwargs, clip=self.clip)
            focal = self.worker.focal_px
        else:
            from edge.sim.rig import SimRig

            self.rig = SimRig(self.size, **kwargs)  # type: ignore[arg-type]
            focal = self.rig.focal_px
        h, w = self.size
        self.calibration = PinholeRig(focal, w / 2 - 0.5, h / 2 - 0.5, baseline_m, (h, w))
        self._next = 0
        self._t0 = 0.0
        self._stamp0 = 0

    def open(self) -> None:
        if self.worker is None and self.rig is None:
            from edge.camera.sim_worker import SimWorker

            self.worker = SimWorker(self.size, self._kwargs, clip=self.clip)
        self._next = 0
        self._t0 = time.monotonic()
        self._stamp0 = self._clock_ns()

    def read(
        self,
        left: np.ndarray,
        right: np.ndarray,
        timeout_s: float,
        colour: np.ndarray | None = None,
    ) -> FrameInfo | None:
        """The rig is mono: ``colour`` gets the left grey in all three channels."""
        check_buffers(self.size, left, right, colour)
        if self.frames is not None and self._next >= self.frames:
            raise EndOfStream
        i = self._next
        if self.live:
            # skip the frames whose time has passed (a camera does not wait), wait for the next
            now = time.monotonic() - self._t0
            i = max(i, int(now * self.fps))
            if self.frames is not None and i >= self.frames:
                raise EndOfStream
            wait = i / self.fps - now
            if wait > timeout_s:
                time.sleep(max(timeout_s, 0.0))
                return None
            if wait > 0:
                time.sleep(wait)
        if self.worker is not None:
            z = self.worker.render(i, left, right)
        else:
            assert self.rig is not None
            f = self.rig.frame(i)
            left[...] = f.left
            right[...] = f.right
            z = self.rig.pose(i)[2]
        grey_to_colour(left, colour)
        self._next = i + 1
        stamp = self._stamp0 + round(i / self.fps * 1e9)
        return FrameInfo(stamp, i, z)

    def close(self) -> None:
        """Ends the simulator process (``open`` starts a new one)."""
        if self.worker is not None:
            self.worker.close()
            self.worker = None


def _pair_list(folder: Path) -> list[tuple[Path, Path]]:
    """Pairs of a folder: left/ + right/ sub-folders with the same names, ``*_left.*`` +
    ``*_right.*`` files, or scene folders each holding ``left.*`` and ``right.*``."""

    def images(d: Path) -> list[Path]:
        return sorted(p for p in d.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file())

    if (folder / "left").is_dir() and (folder / "right").is_dir():
        lefts = images(folder / "left")
        rights = {p.name: p for p in images(folder / "right")}
        return [(p, rights[p.name]) for p in lefts if p.name in rights]
    pairs = []
    for p in images(folder):
        stem = p.stem
        if stem.endswith("_left"):
            for q in images(folder):
                if q.stem == stem[: -len("_left")] + "_right":
                    pairs.append((p, q))
                    break
    if pairs:
        return pairs
    for d in sorted(x for x in folder.iterdir() if x.is_dir()):
        ls = [p for p in images(d) if p.stem == "left"]
        rs = [p for p in images(d) if p.stem == "right"]
        if ls and rs:
            pairs.append((ls[0], rs[0]))
    return pairs


class FilesSource(SourceDefaults):
    """Rectified pairs from a folder (see :func:`_pair_list` for the layouts), in name order.

    ``size`` (H, W): None (the runtime's) takes the folder's own, the size of its first
    readable pair; given, every image must have it. A pair that cannot be delivered (an
    image that does not decode, the two of different sizes, or not the folder's size) is
    skipped: ``read`` raises FrameError naming the file and the next ``read`` goes on with
    the next pair (counted in ``skipped``); SourceError when no pair at all can be read.
    ``fps`` stamps the frames (frame ``index`` counts the pairs read, so a skipped pair
    leaves a gap); ``loop`` starts again at the end; ``frames`` stops after that many
    delivered. A colour left image is the frame's ``colour`` (its grey is derived from it);
    a grey one is mono.
    """

    name = "files"
    live = False

    def __init__(
        self,
        folder: str | Path,
        size: tuple[int, int] | None = None,
        *,
        fps: float = _CAM.fps,
        loop: bool = _CAM.loop,
        baseline_m: float = _SIM.baseline_m,
        frames: int | None = None,
        clock_ns: Callable[[], int] = time.time_ns,
        rig: PinholeRig | None = None,
    ) -> None:
        self.folder = Path(folder)
        where = f"files:{self.folder}"
        if not self.folder.is_dir():
            raise SourceError(where, "no such folder")
        self.pairs = _pair_list(self.folder)
        if not self.pairs:
            raise SourceError(
                where,
                "no stereo pairs (expected left/ and right/ folders, *_left/*_right files, "
                "or scene folders with left.* and right.*)",
            )
        self.size = self._first_size() if size is None else (int(size[0]), int(size[1]))
        self.fps, self.loop, self.frames = float(fps), bool(loop), frames
        # ``rig``: the rectified pinhole of the camera pair, when known; otherwise a placeholder
        # and no metric output (points, ranges) unless calibration.file is set
        self.calibrated = rig is not None
        self.calibration = rig if rig is not None else PinholeRig.default(self.size, baseline_m)
        self._clock_ns = clock_ns
        self.skipped = 0  # pairs skipped (FrameError) since construction
        self._i = 0
        self._delivered = 0
        self._bad_run = 0  # pairs skipped in a row: a whole folder of them is an error
        self._stamp0 = 0

    def _first_size(self) -> tuple[int, int]:
        """(H, W) of the first left image that decodes (SourceError if none does)."""
        last: ImageReadError | None = None
        for lp, _ in self.pairs:
            try:
                h, w = read_image(lp).shape[:2]
                return int(h), int(w)
            except ImageReadError as exc:
                last = exc
        raise SourceError(f"files:{self.folder}", f"no readable image ({last})")

    def open(self) -> None:
        self._i = self._delivered = self._bad_run = 0
        self._stamp0 = self._clock_ns()

    def read(
        self,
        left: np.ndarray,
        right: np.ndarray,
        timeout_s: float,
        colour: np.ndarray | None = None,
    ) -> FrameInfo | None:
        check_buffers(self.size, left, right, colour)
        if self.frames is not None and self._delivered >= self.frames:
            raise EndOfStream
        n = len(self.pairs)
        if self._i >= n and not self.loop:
            raise EndOfStream
        lp, rp = self.pairs[self._i % n]
        i = self._i
        self._i += 1
        try:
            img = read_image(lp)  # RGB or grey
            _grey_into(img, left, f"{lp} vs the source's frames")
            _grey_into(read_image(rp), right, f"{rp} vs the source's frames")
        except (ImageReadError, ShapeMismatchError) as exc:
            self.skipped += 1
            self._bad_run += 1
            where = f"files:{self.folder}"
            if self._bad_run >= n:
                raise SourceError(where, f"no pair can be read (the last: {exc})") from exc
            raise FrameError(where, f"pair {i}: {exc}") from exc
        self._bad_run = 0
        has_colour = _colour_into(img, colour)
        self._delivered += 1
        return FrameInfo(self._stamp0 + round(i / self.fps * 1e9), i, colour=has_colour)

    def close(self) -> None:
        pass


class OpenCVSource(SourceDefaults):
    """Two V4L2/UVC devices (or video files), or one side-by-side device (``right`` = "").

    A thread per device grabs continuously and keeps the newest frame with its arrival time;
    ``read`` pairs the two newest frames when their times differ by at most
    ``pair_tolerance_ms`` (otherwise the older one is dropped and counted as unpaired), and
    returns None when no pair came within ``timeout_s``. The grey is cvtColor of the BGR
    frame; ``colour`` gets the left frame in RGB.

    Cameras or playback, chosen once at construction: ``playback`` True plays the devices as
    video files, whose end is the end of the stream (EndOfStream). False: they are cameras,
    and a device that stops delivering (a failed read: unplugged, a stream that ended) or
    delivers nothing for ``stall_s`` is lost: ``read`` raises SourceError naming it until
    ``close()`` + ``open()`` reopen it (the runtime tries every second). None: playback when
    every device is a regular file. A regular file is paced at ``fps`` either way (it has no
    rate of its own); a camera delivers at its own.
    Devices are "/dev/videoN", an index ("0"), a video file path or a stream URL.

    Counters for health: ``losses`` (a device lost; once per open), ``reopens`` (successful
    opens after the first), ``unpaired``, ``delivered``.
    """

    name = "opencv"
    live = True
    calibrated = False  # an invented pinhole: metric output needs calibration.file

    def __init__(
        self,
        left: str,
        right: str,
        size: tuple[int, int],
        *,
        fps: float,
        pair_tolerance_ms: float,
        stall_s: float,
        baseline_m: float = _SIM.baseline_m,
        frames: int | None = None,
        playback: bool | None = None,
    ) -> None:
        self.devices = (left, right)
        self._devs = [d for d in self.devices if d]
        self.size = (int(size[0]), int(size[1]))
        self.fps = float(fps)
        self.tol_ns = round(pair_tolerance_ms * 1e6)
        self.stall_s = float(stall_s)
        self.frames = frames
        self.calibration = PinholeRig.default(self.size, baseline_m)
        self.playback = all(Path(d).is_file() for d in self._devs) if playback is None else playback
        self.unpaired = 0
        self.delivered = 0
        self.losses = 0
        self.reopens = 0
        self._opens = 0
        self._cond = threading.Condition()
        # one open's state, all under _cond; a grab thread of an earlier open that outlived
        # close() (stuck in a device read) sees a newer ``_gen`` and leaves it alone
        self._gen = 0
        self._is_open = False
        self._latest: list[tuple[int, np.ndarray] | None] = [None, None]
        self._ended = [False, False]
        self._last_s = [0.0, 0.0]  # monotonic time of each device's last frame (or the open)
        # (source, reason) of a loss and of the last failed open; each read raises a new
        # SourceError of them (re-raising one instance would grow its traceback every retry)
        self._lost: tuple[str, str] | None = None
        self._open_error: tuple[str, str] | None = None
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []

    @staticmethod
    def _open(dev: str) -> cv2.VideoCapture:
        cap = cv2.VideoCapture(int(dev) if dev.isdigit() else dev)
        if not cap.isOpened():
            cap.release()
            raise SourceError(f"opencv:{dev}", "cannot open the device")
        return cap

    def open(self) -> None:
        """Open every device and start its grab thread; after ``close()`` this is a reopen
        with a fresh state. SourceError (naming the device) when one cannot be opened."""
        self.close()
        caps: list[cv2.VideoCapture] = []
        try:
            for d in self._devs:
                caps.append(self._open(d))
        except SourceError as exc:
            for cap in caps:
                cap.release()
            self._open_error = (exc.source, exc.reason)  # read() repeats it: one fault
            raise
        now = time.monotonic()
        with self._cond:
            self._gen += 1
            self._latest = [None, None]
            self._ended = [False, False]
            self._last_s = [now, now]
            self._lost = self._open_error = None
            self._stop = threading.Event()
            self._is_open = True
            gen, stop = self._gen, self._stop
        self._opens += 1
        if self._opens > 1:
            self.reopens += 1
        for k, (cap, dev) in enumerate(zip(caps, self._devs, strict=True)):
            pace = Path(dev).is_file()
            t = threading.Thread(
                target=self._grab, args=(k, cap, gen, stop, pace), daemon=True, name=f"cam{k}"
            )
            t.start()
            self._threads.append(t)

    def _grab(
        self, k: int, cap: cv2.VideoCapture, gen: int, stop: threading.Event, pace: bool
    ) -> None:
        period = 1.0 / self.fps
        try:
            while not stop.is_set():
                t0 = time.monotonic()
                ok, img = cap.read()
                stamp = time.time_ns()
                with self._cond:
                    if gen != self._gen:
                        return
                    if not ok:
                        self._ended[k] = True
                        self._cond.notify_all()
                        return
                    self._latest[k] = (stamp, img)
                    self._last_s[k] = time.monotonic()
                    self._cond.notify_all()
                if pace:  # a file plays at its rate, not at once
                    stop.wait(max(0.0, period - (time.monotonic() - t0)))
        finally:
            cap.release()  # here, by its reader: never under a read in progress

    def counters(self) -> dict[str, int]:
        """For health (``camera_losses``, ``camera_reopens``)."""
        return {"losses": self.losses, "reopens": self.reopens}

    def _check_lost(self) -> None:
        """Under _cond: raise when a device has ended (playback) or is lost (camera)."""
        if self._lost is not None:
            raise SourceError(*self._lost)
        n = len(self._devs)
        ended = [k for k in range(n) if self._ended[k]]
        if ended and self.playback:
            raise EndOfStream
        if not self.playback:
            now = time.monotonic()
            stalled = [k for k in range(n) if now - self._last_s[k] > self.stall_s]
            if ended or stalled:
                k = (ended or stalled)[0]
                why = (
                    "the camera stopped delivering"
                    if ended
                    else f"no frame for over {self.stall_s:.1f} s"
                )
                self.losses += 1
                self._lost = (f"opencv:{self._devs[k]}", why)
                raise SourceError(*self._lost)

    def read(
        self,
        left: np.ndarray,
        right: np.ndarray,
        timeout_s: float,
        colour: np.ndarray | None = None,
    ) -> FrameInfo | None:
        check_buffers(self.size, left, right, colour)
        if self.frames is not None and self.delivered >= self.frames:
            raise EndOfStream
        two = len(self._devs) == 2
        deadline = time.monotonic() + timeout_s
        with self._cond:
            if not self._is_open:
                raise SourceError(*(self._open_error or (f"opencv:{self._devs[0]}", "not open")))
            while True:
                got = self._latest[0] is not None and (not two or self._latest[1] is not None)
                if got:
                    a = self._latest[0]
                    b = self._latest[1] if two else a
                    assert a is not None and b is not None
                    if abs(a[0] - b[0]) <= self.tol_ns or not two:
                        self._latest = [None, None]
                        break
                    older = 0 if a[0] < b[0] else 1
                    self._latest[older] = None
                    self.unpaired += 1
                    continue
                self._check_lost()
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return None
                # wake in time to see a stall even when no grab thread notifies
                self._cond.wait(min(remaining, self.stall_s))
        stamp = max(a[0], b[0])
        if two:
            _grey_into(a[1], left, self.devices[0], bgr=True)
            _grey_into(b[1], right, self.devices[1], bgr=True)
            has_colour = _colour_into(a[1], colour, bgr=True)
        else:  # side by side: left half, right half
            w = a[1].shape[1] // 2
            _grey_into(a[1][:, :w], left, f"{self.devices[0]} left half", bgr=True)
            _grey_into(a[1][:, w:], right, f"{self.devices[0]} right half", bgr=True)
            has_colour = _colour_into(a[1][:, :w], colour, bgr=True)
        i = self.delivered
        self.delivered += 1
        return FrameInfo(stamp, i, colour=has_colour)

    def close(self) -> None:
        """Stop and join the grab threads (each releases its device); idempotent. A thread
        still stuck in a device read after 2 s is left to end on its own."""
        with self._cond:
            self._is_open = False
            self._gen += 1
            self._stop.set()
            self._cond.notify_all()
        for t in self._threads:
            t.join(timeout=2.0)
        self._threads.clear()


__all__ = ["FilesSource", "OpenCVSource", "SimSource", "rig_params"]
