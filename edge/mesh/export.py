"""A recording's point clouds as coloured PLY meshes (``auv-edge export IN --mesh DIR``).

One mesh per frame with a point cloud (``mesh-<seq>.ply``), or with ``fuse`` = N > 1 one
mesh per frame from the clouds of it and the N - 1 frames before it, merged through the
recording's /tf (:mod:`edge.mesh.fuse`), in that frame's left-camera frame. Vertex colours
come from the points' colours (the restored texture when the recording has one).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from edge.log import codec
from edge.log.reader import Recording
from edge.log.schemas import POINTS, TF
from edge.mesh.fuse import Pose, TfBuffer, fuse_clouds
from edge.mesh.poisson import MeshParams, check_available, mesh_points, write_ply

Cloud = tuple[Pose, NDArray[np.float32], NDArray[np.uint8] | None]


def read_tf(recording: Recording) -> TfBuffer:
    """Every /tf message of the recording in one buffer."""
    buf = TfBuffer()
    for _, _, msg in recording.messages((TF,)):
        tf, stamp = codec.decode_transform(msg.data)
        buf.add(tf, stamp)
    return buf


def export_meshes(
    recording: Recording,
    out_dir: Path | str,
    *,
    fuse: int = 1,
    params: MeshParams | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> list[Path]:
    """Write ``mesh-<seq>.ply`` per frame with points (see the module docstring); frames
    whose cloud is too small for a mesh are skipped. ``progress(seq, n_vertices)`` is called
    after each file. Returns the paths written."""
    if fuse < 1:
        raise ValueError(f"fuse must be >= 1, got {fuse}")
    check_available()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    tf = read_tf(recording) if fuse > 1 else TfBuffer()
    window: deque[Cloud] = deque(maxlen=fuse)
    paths: list[Path] = []
    for frame in recording.frames(topics={POINTS}):
        if frame.points is None or not len(frame.points):
            continue
        window.append((tf.camera_pose(frame.stamp_ns), frame.points, frame.colours))
        pts, cols = fuse_clouds(list(window))
        mesh = mesh_points(pts, cols, params=params)
        if mesh is None:
            continue
        path = write_ply(mesh, out / f"mesh-{frame.seq:06d}.ply")
        paths.append(path)
        if progress is not None:
            progress(frame.seq, len(mesh.vertices))
    return paths


__all__ = ["export_meshes", "read_tf"]
