"""Point clouds of a recording as binary PLY files (one per frame)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from edge.log.reader import Recording
from edge.log.schemas import POINTS

PLY_DTYPE = np.dtype(
    [("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("red", "u1"), ("green", "u1"), ("blue", "u1")]
)


def ply_bytes(points: np.ndarray, colours: np.ndarray | None) -> bytes:
    """Binary little-endian PLY: x y z float (metres), red green blue uchar.

    ``points`` float32 (N, 3); ``colours`` uint8 (N, 3) RGB or None (white).
    """
    n = points.shape[0]
    v = np.empty(n, dtype=PLY_DTYPE)
    v["x"], v["y"], v["z"] = points[:, 0], points[:, 1], points[:, 2]
    if colours is None:
        v["red"] = v["green"] = v["blue"] = 255
    else:
        v["red"], v["green"], v["blue"] = colours[:, 0], colours[:, 1], colours[:, 2]
    header = (
        "ply\nformat binary_little_endian 1.0\ncomment auv-edge point cloud, metres\n"
        f"element vertex {n}\nproperty float x\nproperty float y\nproperty float z\n"
        "property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n"
    )
    return header.encode("ascii") + v.tobytes()


def export_ply(recording: Recording, out_dir: Path | str) -> list[Path]:
    """Write ``frame-<seq>.ply`` for every frame with a point cloud; returns the paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths: list[Path] = []
    for frame in recording.frames(topics={POINTS}):
        if frame.points is None:
            continue
        path = out / f"frame-{frame.seq:06d}.ply"
        path.write_bytes(ply_bytes(frame.points, frame.colours))
        paths.append(path)
    return paths
