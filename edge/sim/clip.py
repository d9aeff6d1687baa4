"""A pre-rendered clip of the simulated rig: render once, play many times.

    clip = Clip.open_or_render(rig, frames=60)        # folder: ~/.cache/auv-edge/sim
    left, right = clip.pair(i % clip.frames); z = clip.depth_m[i % clip.frames]

Rendering a 640x480 frame takes ~125 ms of one core, which on a 2-core computer is half a
core taken from the pipeline the demo and the benchmark are there to show. A clip holds
frames 0..N-1 of a rig exactly as :meth:`SimRig.frame` renders them (frame i is a pure
function of the rig's parameters and i), in one uncompressed ``.npy`` of shape (N, 2, H, W)
uint8, mapped read-only (the page cache holds it, not the heap). The target depths are not
stored: :meth:`SimRig.pose` is closed-form, so they are computed again when a clip is opened.

The file is named by a key over everything a frame depends on: the rig's parameters, the
source of ``edge.sim`` (an edit renders a new clip) and the background photo's name and
size. It is written to a temporary name and renamed when complete, so an interrupted render
leaves no clip that looks whole; a file that does not load as the expected array is rendered
again.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from firmware_interface.common.files import atomic_path

if TYPE_CHECKING:
    from edge.sim.rig import SimRig


def default_folder() -> Path:
    root = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return root / "auv-edge" / "sim"


def clip_key(rig: SimRig, params: dict[str, Any], frames: int) -> str:
    """A hex digest of what the clip's frames depend on (module docstring)."""
    h = hashlib.sha256()
    h.update(json.dumps({"size": rig.size, "frames": frames, **params}, sort_keys=True,
                        default=str).encode())  # fmt: skip
    for src in sorted(Path(__file__).resolve().parent.glob("*.py")):
        h.update(src.name.encode())
        h.update(src.read_bytes())
    photo = Path(str(rig.background))  # the one background photo the rig drew
    size = photo.stat().st_size if photo.is_file() else -1
    h.update(f"{photo.name}:{size}".encode())
    return h.hexdigest()[:20]


class Clip:
    """Frames 0..frames-1 of a rig: ``pair(i)`` -> (left, right) uint8 (H, W) read-only views,
    ``depth_m[i]`` the target's base depth (m) at frame i."""

    def __init__(self, images: np.ndarray, depth_m: np.ndarray, path: Path) -> None:
        self.images = images
        self.depth_m = depth_m
        self.path = path
        self.frames = int(images.shape[0])

    def pair(self, index: int) -> tuple[np.ndarray, np.ndarray]:
        return self.images[index, 0], self.images[index, 1]

    @classmethod
    def open_or_render(
        cls,
        rig: SimRig,
        frames: int,
        params: dict[str, Any] | None = None,
        folder: str | Path | None = None,
    ) -> Clip:
        """The cached clip of ``rig``'s first ``frames`` frames, rendered now if absent.
        ``params``: the rig's constructor arguments (part of the key)."""
        if frames < 1:
            raise ValueError(f"frames must be >= 1, got {frames}")
        root = Path(folder) if folder is not None else default_folder()
        key = clip_key(rig, params or {}, frames)
        path = root / f"clip-{key}.npy"
        h, w = rig.size
        depth = np.array([rig.pose(i)[2] for i in range(frames)], np.float64)
        clip = cls._load(path, (frames, 2, h, w), depth)
        if clip is not None:
            return clip
        root.mkdir(parents=True, exist_ok=True)
        with atomic_path(path) as tmp:  # two runs rendering the same clip: the last one wins
            images = np.lib.format.open_memmap(tmp, "w+", np.uint8, (frames, 2, h, w))
            for i in range(frames):
                f = rig.frame(i)
                images[i, 0] = f.left  # the rig renders grey (H, W)
                images[i, 1] = f.right
            images.flush()
            del images
        loaded = cls._load(path, (frames, 2, h, w), depth)
        if loaded is None:
            raise OSError(f"{path}: the clip just written does not load")
        return loaded

    @classmethod
    def _load(cls, path: Path, shape: tuple[int, ...], depth_m: np.ndarray) -> Clip | None:
        try:
            images = np.load(path, mmap_mode="r")
        except (OSError, ValueError):
            return None
        if images.shape != shape or images.dtype != np.uint8:
            return None
        return cls(images, depth_m, path)


__all__ = ["Clip", "clip_key", "default_folder"]
