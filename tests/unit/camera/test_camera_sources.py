"""Frame sources fill caller buffers; sim is deterministic; files and video files are real."""

from __future__ import annotations

import os
import threading
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from edge.camera import EndOfStream, FrameError, FrameInfo, SourceError
from edge.camera.sources import FilesSource, OpenCVSource, SimSource
from edge.core.config import CameraConfig
from edge.sim.rig import ProceduralBackgrounds, SimRig

SIZE = (96, 128)
_CAM = CameraConfig()  # the runtime's settings, as edge.runtime.app.open_source passes them
OPENCV = {"fps": _CAM.fps, "pair_tolerance_ms": _CAM.opencv.pair_tolerance_ms,
          "stall_s": _CAM.opencv.timeout_s}  # fmt: skip


def _bufs(size: tuple[int, int] = SIZE) -> tuple[np.ndarray, np.ndarray]:
    return np.zeros(size, np.uint8), np.zeros(size, np.uint8)


def test_sim_rig_is_deterministic_and_moves() -> None:
    bg = ProceduralBackgrounds()
    a, b = SimRig(SIZE, seed=3, backgrounds=bg), SimRig(SIZE, seed=3, backgrounds=bg)
    f0, g0 = a.frame(5), b.frame(5)
    assert np.array_equal(f0.left, g0.left) and np.array_equal(f0.right, g0.right)
    f1 = a.frame(6)
    assert not np.array_equal(f0.mask, f1.mask)  # the target moved
    lo, hi = a.depth_range_m
    z = [a.pose(i)[2] for i in range(0, 200, 7)]
    assert lo - 1e-9 <= min(z) and max(z) <= hi + 1e-9 and max(z) - min(z) > 0.2
    # GT disparity on the target matches the pose depth (body bulge within 15 cm)
    on = f0.mask > 0
    depth = f0.focal_px * f0.baseline_m / f0.disparity[on]
    assert abs(float(np.median(depth)) - a.pose(5)[2]) < 0.15


def test_sim_source_finite_and_buffers() -> None:
    src = SimSource(SIZE, realtime=False, frames=3, backgrounds=None)
    src.open()
    left, right = _bufs()
    infos = [src.read(left, right, 1.0) for _ in range(3)]
    assert [i.index for i in infos if i] == [0, 1, 2]
    assert left.any() and not np.array_equal(left, right)
    with pytest.raises(EndOfStream):
        src.read(left, right, 1.0)
    with pytest.raises(ValueError, match="buffers"):
        src.read(np.zeros((10, 10), np.uint8), right, 1.0)


def test_sim_source_realtime_paces_and_skips() -> None:
    src = SimSource(SIZE, fps=20.0, realtime=True)
    src.open()
    left, right = _bufs()
    first = src.read(left, right, 1.0)
    time.sleep(0.3)  # a slow consumer: the camera does not wait
    second = src.read(left, right, 1.0)
    assert first is not None and second is not None
    assert second.index - first.index >= 4
    assert second.stamp_ns - first.stamp_ns == pytest.approx(
        (second.index - first.index) / 20 * 1e9
    )


def _heap_rss_kib(pid: int) -> int:
    """Resident KiB of the process's [heap] mappings (glibc's main arena)."""
    total, in_heap = 0, False
    for line in Path(f"/proc/{pid}/smaps").read_text().splitlines():
        head = line.split()
        if "-" in head[0] and not head[0].endswith(":"):  # a mapping's first line
            in_heap = head[-1] == "[heap]"
        elif in_heap and head[0] == "Rss:":
            total += int(head[1])
    return total


def test_the_renderers_frame_temporaries_go_back_to_the_kernel() -> None:
    """Issue 25: the renderer allocates tens of MB of NumPy temporaries per 640x480 frame.
    With glibc's dynamic mmap threshold they came from its heap, which held 71 MB after 4
    frames and crept on (+1.9 MB RSS from frame 30 to 300, peak 210 MB). Pinned as in the
    runtime's process, they are mmaps returned when freed: the heap holds only small objects
    (~9 MB; the bound has 2.5x slack)."""
    src = SimSource((480, 640), realtime=False, backgrounds=None)
    src.open()
    try:
        assert src.worker is not None
        left, right = np.zeros((480, 640), np.uint8), np.zeros((480, 640), np.uint8)
        for _ in range(4):
            assert src.read(left, right, 60.0) is not None
        heap = _heap_rss_kib(src.worker._proc.pid)
    finally:
        src.close()
    assert heap < 24 * 1024, f"the renderer's heap holds {heap} KiB after 4 frames"


def _write_pairs(folder: Path, n: int, size: tuple[int, int] = SIZE) -> list[np.ndarray]:
    rng = np.random.default_rng(0)
    (folder / "left").mkdir(parents=True)
    (folder / "right").mkdir()
    lefts = []
    for i in range(n):
        img = rng.integers(0, 255, size, dtype=np.uint8)
        cv2.imwrite(str(folder / "left" / f"{i:03d}.png"), img)
        cv2.imwrite(str(folder / "right" / f"{i:03d}.png"), np.roll(img, -4, axis=1))
        lefts.append(img)
    return lefts


def test_files_source_reads_in_order_and_ends(tmp_path: Path) -> None:
    lefts = _write_pairs(tmp_path / "pairs", 3)
    src = FilesSource(tmp_path / "pairs", SIZE)
    src.open()
    left, right = _bufs()
    for i in range(3):
        info = src.read(left, right, 1.0)
        assert info is not None and info.index == i
        assert np.array_equal(left, lefts[i])
    with pytest.raises(EndOfStream):
        src.read(left, right, 1.0)


def test_files_source_bad_input(tmp_path: Path) -> None:
    with pytest.raises(SourceError, match="no such folder"):
        FilesSource(tmp_path / "missing", SIZE)
    (tmp_path / "empty").mkdir()
    with pytest.raises(SourceError, match="no stereo pairs"):
        FilesSource(tmp_path / "empty", SIZE)
    # a size asked for that no pair has: each pair skipped, then none can be read
    _write_pairs(tmp_path / "big", 2, (100, 128))
    src = FilesSource(tmp_path / "big", SIZE)
    src.open()
    with pytest.raises(FrameError, match=r"000\.png vs the source's frames: sizes differ"):
        src.read(*_bufs(), 1.0)
    with pytest.raises(SourceError, match=r"no pair can be read .*001\.png") as info:
        src.read(*_bufs(), 1.0)
    assert not isinstance(info.value, FrameError) and src.skipped == 2
    _write_pairs(tmp_path / "bad", 1)
    (tmp_path / "bad" / "left" / "000.png").write_bytes(b"not a png")
    with pytest.raises(SourceError, match=r"no readable image .*000\.png"):
        FilesSource(tmp_path / "bad")  # the folder's size: none to take


def test_files_source_takes_the_folders_size_and_skips_bad_pairs(tmp_path: Path) -> None:
    """No size: the first readable pair's. An undecodable image and a pair of another size
    are skipped (FrameError, counted), the pairs around them delivered with their index."""
    lefts = _write_pairs(tmp_path / "p", 5, (50, 70))
    (tmp_path / "p" / "left" / "000.png").write_bytes(b"junk")  # the size comes from 001
    _write_pairs(tmp_path / "o", 1, (40, 70))
    (tmp_path / "o" / "right" / "000.png").replace(tmp_path / "p" / "right" / "003.png")
    src = FilesSource(tmp_path / "p", frames=2)
    assert src.size == (50, 70) and src.calibration.size == (50, 70)
    src.open()
    left, right = np.zeros((50, 70), np.uint8), np.zeros((50, 70), np.uint8)
    got = []
    for _ in range(10):
        try:
            info = src.read(left, right, 1.0)
        except FrameError as exc:
            got.append(exc.reason.split(":")[0])
            continue
        except EndOfStream:
            break
        assert info is not None and np.array_equal(left, lefts[info.index])
        got.append(info.index)
    assert got == ["pair 0", 1, 2] and src.skipped == 1  # frames=2: two delivered
    src = FilesSource(tmp_path / "p", loop=True)
    src.open()
    got = []
    for _ in range(7):
        try:
            got.append(src.read(left, right, 1.0).index)  # type: ignore[union-attr]
        except FrameError:
            got.append(-1)
    assert got == [-1, 1, 2, -1, 4, -1, 6] and src.skipped == 3  # the index keeps counting


def test_opencv_source_side_by_side_video(tmp_path: Path) -> None:
    """A real cv2.VideoCapture on a side-by-side MJPG file: halves split, end reported."""
    path = tmp_path / "sbs.avi"
    h, w = SIZE
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (2 * w, h))
    assert vw.isOpened()
    for i in range(5):
        frame = np.zeros((h, 2 * w, 3), np.uint8)
        frame[:, :w] = 40 + 20 * i  # left half
        frame[:, w:] = 200
        vw.write(frame)
    vw.release()
    src = OpenCVSource(str(path), "", SIZE, **{**OPENCV, "fps": 30.0})
    src.open()
    try:
        left, right = _bufs()
        got = []
        while True:
            try:
                info = src.read(left, right, 2.0)
            except EndOfStream:
                break
            if info is not None:
                got.append((int(np.median(left)), int(np.median(right))))
        assert 3 <= len(got) <= 5
        assert all(abs(r - 200) <= 3 for _, r in got)
        assert got[0][0] < got[-1][0]  # frames in order
    finally:
        src.close()


def test_opencv_source_missing_device() -> None:
    src = OpenCVSource("/dev/video-nonexistent", "", SIZE, **OPENCV)
    with pytest.raises(SourceError, match="cannot open"):
        src.open()


def _sbs_video(path: Path, frames: int, size: tuple[int, int] = SIZE) -> np.ndarray:
    """A side-by-side MJPG file of ``frames`` copies of one colourful BGR frame."""
    h, w = size
    rng = np.random.default_rng(7)
    frame = np.zeros((h, 2 * w, 3), np.uint8)
    frame[:, :w] = (
        rng.integers(0, 256, (h // 8, w // 8, 3), dtype=np.uint8).repeat(8, 0).repeat(8, 1)
    )
    frame[:, :w, 2] = 220  # a red cast: R, G and B differ
    frame[:, w:] = 90
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (2 * w, h))
    assert vw.isOpened()
    for _ in range(frames):
        vw.write(frame)
    vw.release()
    return frame


def _read_until(src: OpenCVSource, deadline_s: float = 30.0) -> FrameInfo:
    """The next frame (a live source may return None while it waits)."""
    deadline = time.monotonic() + deadline_s
    left, right = _bufs()
    while time.monotonic() < deadline:
        info = src.read(left, right, 1.0)
        if info is not None:
            return info
    raise AssertionError("no frame within the deadline")


def test_opencv_colour_is_the_bgr_frame_and_grey_is_unchanged(tmp_path: Path) -> None:
    """The colour buffer is the decoded BGR left half in RGB; the grey is exactly today's
    cv2.cvtColor(BGR2GRAY) of the same decoded frame (MJPG decodes deterministically)."""
    path = tmp_path / "sbs.avi"
    _sbs_video(path, 3)
    ref = cv2.VideoCapture(str(path))
    ok, decoded = ref.read()
    ref.release()
    assert ok
    w = SIZE[1]
    src = OpenCVSource(str(path), "", SIZE, **{**OPENCV, "fps": 30.0})
    src.open()
    try:
        left, right = _bufs()
        colour = np.zeros((*SIZE, 3), np.uint8)
        deadline = time.monotonic() + 30.0
        info = None
        while info is None and time.monotonic() < deadline:
            info = src.read(left, right, 1.0, colour=colour)
        assert info is not None and info.colour
        half = np.ascontiguousarray(decoded[:, :w])
        np.testing.assert_array_equal(left, cv2.cvtColor(half, cv2.COLOR_BGR2GRAY))
        np.testing.assert_array_equal(colour, half[:, :, ::-1])
        assert abs(int(np.median(colour[:, :, 0])) - 220) <= 8  # red is channel 0
        with pytest.raises(ValueError, match="colour buffer"):
            src.read(left, right, 1.0, colour=np.zeros((*SIZE, 4), np.uint8))
    finally:
        src.close()


def test_opencv_camera_comes_back_after_a_loss(tmp_path: Path) -> None:
    """A camera (playback=False) over a real cv2.VideoCapture: it stops delivering (the
    file's end), cannot be reopened while it is gone (renamed away), then comes back."""
    path = tmp_path / "cam.avi"
    _sbs_video(path, 4)
    src = OpenCVSource(
        str(path), "", SIZE, **{**OPENCV, "fps": 20.0, "stall_s": 5.0}, playback=False
    )
    assert (
        not src.playback and OpenCVSource(str(path), "", SIZE, **OPENCV).playback
    )  # auto: a file plays
    src.open()
    try:
        _read_until(src)
        left, right = _bufs()
        deadline = time.monotonic() + 30.0
        with pytest.raises(SourceError, match="stopped delivering") as lost:
            while time.monotonic() < deadline:
                src.read(left, right, 1.0)
        assert str(path) in str(lost.value) and src.losses == 1
        with pytest.raises(SourceError, match="stopped delivering"):  # until reopened
            src.read(left, right, 0.1)
        assert src.losses == 1  # one loss, however often it is read

        path.rename(tmp_path / "away.avi")  # unplugged
        src.close()
        with pytest.raises(SourceError, match="cannot open") as failed:
            src.open()
        assert str(path) in str(failed.value)
        with pytest.raises(SourceError, match="cannot open"):  # read repeats why
            src.read(left, right, 0.1)
        assert src.reopens == 0

        (tmp_path / "away.avi").rename(path)  # plugged back in
        src.close()
        src.open()
        assert src.reopens == 1
        info = _read_until(src)
        assert info.colour and left.dtype == np.uint8
    finally:
        src.close()
    assert not any(t.name.startswith("cam") and t.is_alive() for t in threading.enumerate())


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs named pipes (POSIX)")
def test_opencv_stall_is_a_loss_and_a_stuck_read_is_left_alone(tmp_path: Path) -> None:
    """A real cv2.VideoCapture over a named pipe whose writer stops writing but keeps it open
    (a camera that hangs): after stall_s the camera is lost (SourceError), close() does not
    release the capture under the read that is stuck in it, and that read's thread ends on
    its own once the device lets go."""
    video = tmp_path / "v.avi"
    _sbs_video(video, 10)
    data = video.read_bytes()
    fifo = tmp_path / "cam.fifo"
    os.mkfifo(fifo)
    hold = threading.Event()

    def writer() -> None:
        with open(fifo, "wb") as f:
            f.write(data[: len(data) * 6 // 10])  # the header and a few frames, then nothing
            f.flush()
            hold.wait(60.0)

    w = threading.Thread(target=writer, daemon=True)
    w.start()
    src = OpenCVSource(str(fifo), "", SIZE, **{**OPENCV, "fps": 20.0, "stall_s": 1.0})
    assert not src.playback  # not a regular file: a camera
    try:
        src.open()
        _read_until(src)
        left, right = _bufs()
        deadline = time.monotonic() + 30.0
        with pytest.raises(SourceError, match=r"no frame for over 1\.0 s") as lost:
            while time.monotonic() < deadline:
                src.read(left, right, 0.5)
        assert str(fifo) in str(lost.value) and src.losses == 1
        stuck = [t for t in threading.enumerate() if t.name == "cam0"]
        src.close()  # the grab thread is inside cap.read(): joined with a timeout, left
        assert stuck and stuck[0].is_alive()
    finally:
        hold.set()
        w.join(10.0)
        src.close()
    stuck[0].join(30.0)  # the writer let go: the read returns, the thread releases and ends
    assert not stuck[0].is_alive()


def test_files_source_colour_and_grey(tmp_path: Path) -> None:
    """Colour PNGs: ``colour`` is the RGB left image and the grey is its RGB2GRAY, as before;
    grey PNGs are mono (the grey in every channel)."""
    rng = np.random.default_rng(4)
    rgb = rng.integers(0, 256, (*SIZE, 3), dtype=np.uint8)
    (tmp_path / "c" / "left").mkdir(parents=True)
    (tmp_path / "c" / "right").mkdir()
    cv2.imwrite(str(tmp_path / "c" / "left" / "0.png"), rgb[:, :, ::-1])  # OpenCV writes BGR
    cv2.imwrite(str(tmp_path / "c" / "right" / "0.png"), rgb[:, :, ::-1])
    src = FilesSource(tmp_path / "c", SIZE)
    src.open()
    left, right = _bufs()
    colour = np.zeros((*SIZE, 3), np.uint8)
    info = src.read(left, right, 1.0, colour=colour)
    assert info is not None and info.colour
    np.testing.assert_array_equal(colour, rgb)
    np.testing.assert_array_equal(left, cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY))
    lefts = _write_pairs(tmp_path / "g", 1)
    src = FilesSource(tmp_path / "g", SIZE)
    src.open()
    info = src.read(left, right, 1.0, colour=colour)
    assert info is not None and not info.colour
    assert all(np.array_equal(colour[:, :, c], lefts[0]) for c in range(3))
    sim = SimSource(SIZE, realtime=False, frames=1, process=False)
    sim.open()
    info = sim.read(left, right, 1.0, colour=colour)
    assert info is not None and not info.colour  # the sim rig stays mono
    assert all(np.array_equal(colour[:, :, c], left) for c in range(3))
