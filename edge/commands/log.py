"""``auv-edge recover | export | report | info``: working with recordings (edge.log).

    auv-edge recover IN.mcap -o OUT.mcap     rewrite a truncated recording with its index
    auv-edge export IN --ply DIR             one binary PLY per frame with a point cloud
    auv-edge export IN --mesh DIR [--fuse N] one coloured Poisson mesh (PLY) per frame, from
                                             it and the N - 1 frames before it ([mesh] extra)
    auv-edge report IN -o DIR [--mesh] [--no-measure | --rematch] [--set KEY=VALUE]
                                             DIR/report.html, self-contained (--mesh: a mesh
                                             thumbnail per sampled frame, [mesh] extra); the
                                             target's measurement (auv-edge measure's: its
                                             length plot, the per-target table, the axis on
                                             the left thumbnails) unless --no-measure
    auv-edge info IN [--stream]              files, topics, message counts, duration

``IN`` is a file or a folder of rotated files (export, report, info). A truncated file is an
error for export and report (run recover first) and is read in stream mode by info.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from edge.core.errors import TruncatedRecordingError


def register(sub: argparse._SubParsersAction) -> None:
    r = sub.add_parser("recover", help="rewrite a truncated recording with its index")
    r.add_argument("input", type=Path, help="truncated .mcap")
    r.add_argument("-o", "--output", type=Path, required=True, help="new indexed .mcap")
    r.set_defaults(handler=_cmd_recover)

    e = sub.add_parser("export", help="write the point clouds (or meshes) of a recording as PLY")
    e.add_argument("input", type=Path, help=".mcap file or folder of rotated files")
    e.add_argument("--ply", type=Path, help="output folder for the point clouds")
    e.add_argument("--mesh", type=Path, help="output folder for Poisson meshes (needs [mesh])")
    e.add_argument(
        "--fuse", type=int, default=1, metavar="N",
        help="mesh each frame with the N - 1 before it, merged through /tf (default 1)",
    )  # fmt: skip
    e.add_argument(
        "--voxel-mm", type=float, default=1.5,
        help="finest Poisson cell (mm): sets the octree depth from the cloud's size",
    )  # fmt: skip
    e.add_argument("--stream", action="store_true", help="read a truncated file as it is")
    e.set_defaults(handler=_cmd_export)

    p = sub.add_parser("report", help="write a self-contained HTML report of a recording")
    p.add_argument("input", type=Path, help=".mcap file or folder of rotated files")
    p.add_argument("-o", "--output", type=Path, required=True, help="output folder")
    p.add_argument("--stream", action="store_true", help="read a truncated file as it is")
    p.add_argument(
        "--mesh", action="store_true", help="a mesh thumbnail per sampled frame (needs [mesh])"
    )
    p.add_argument(
        "--no-measure", action="store_true",
        help="no target measurement (it reruns the segmenter on every frame)",
    )  # fmt: skip
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override for the measurement (as auv-edge measure)")  # fmt: skip
    p.add_argument(
        "--rematch", action="store_true",
        help="measure on the disparity computed again over the whole frame (as measure)",
    )  # fmt: skip
    p.set_defaults(handler=_cmd_report)

    i = sub.add_parser("info", help="summarize a recording: files, topics, counts, duration")
    i.add_argument("input", type=Path, help=".mcap file or folder of rotated files")
    i.add_argument("--stream", action="store_true", help="scan the data instead of the index")
    i.set_defaults(handler=_cmd_info)


def _cmd_recover(args: argparse.Namespace) -> int:
    from edge.log.recover import recover

    print(recover(args.input, args.output).summary())
    return 0


def _cmd_export(args: argparse.Namespace) -> int:
    from edge.core.errors import ConfigError
    from edge.log.export import export_ply
    from edge.log.reader import open_recording

    if args.ply is None and args.mesh is None:
        raise ConfigError("export", "give --ply DIR, --mesh DIR or both")
    if args.fuse < 1:
        raise ConfigError("export --fuse", f"must be >= 1, got {args.fuse}")
    if not args.voxel_mm > 0:
        raise ConfigError("export --voxel-mm", f"must be > 0, got {args.voxel_mm}")
    recording = open_recording(args.input, stream=args.stream)
    if args.ply is not None:
        paths = export_ply(recording, args.ply)
        print(f"wrote {len(paths)} PLY files to {args.ply}")
    if args.mesh is not None:
        from edge.mesh.export import export_meshes
        from edge.mesh.poisson import MeshParams

        params = MeshParams(voxel_m=args.voxel_mm / 1000.0)
        paths = export_meshes(recording, args.mesh, fuse=args.fuse, params=params)
        print(f"wrote {len(paths)} mesh PLY files to {args.mesh} (fuse {args.fuse})")
    return 0


def _cmd_report(args: argparse.Namespace) -> int:
    from edge.log.reader import open_recording
    from edge.log.report import write_report

    thumb = None
    if args.mesh:
        from edge.mesh.poisson import check_available, mesh_points
        from edge.mesh.thumbnail import render_thumbnail

        check_available()

        def thumb(frame: Any) -> Any:
            if frame.points is None:
                return None
            mesh = mesh_points(frame.points, frame.colours)
            return None if mesh is None else render_thumbnail(mesh)

    rec = open_recording(args.input, stream=args.stream)
    view = None if args.no_measure else _measurement(rec, args)
    print(f"wrote {write_report(rec, args.output, mesh_thumbnail=thumb, measurement=view)}")
    return 0


def _measurement(rec: Any, args: argparse.Namespace) -> Any:
    """The report's MeasurementView: auv-edge measure's measurement of ``rec``, or one that
    says why there is none (the recording lacks what it needs, or it failed)."""
    import sys

    from edge.core.errors import EdgeError
    from edge.core.overrides import parse_overrides
    from edge.log.report import MeasurementView
    from edge.runtime.measure import measure_recording, measurement_view, missing_topics

    missing = missing_topics(rec.message_counts(), args.rematch)
    if missing:
        return MeasurementView(missing=f"the recording has no {', '.join(missing)} (a "
                               "target's size needs the disparity, the rectified calibration "
                               "and the left image)")  # fmt: skip
    try:
        result = measure_recording(
            rec, parse_overrides(args.set), rematch=args.rematch,
            say=lambda t: print(f"{args.input}: {t}", file=sys.stderr),
        )  # fmt: skip
    except EdgeError as exc:
        print(f"{args.input}: not measured: {exc}", file=sys.stderr)
        return MeasurementView(missing=str(exc))
    return measurement_view(result)


def _cmd_info(args: argparse.Namespace) -> int:
    from edge.log.reader import inspect_file, recording_paths

    total = 0
    for path in recording_paths(args.input):
        try:
            info = inspect_file(path, stream=args.stream)
        except TruncatedRecordingError:
            info = inspect_file(path, stream=True)
        state = "indexed" if info.indexed else f"TRUNCATED ({info.stopped}); run auv-edge recover"
        dur = (info.end_ns - info.start_ns) / 1e9 if info.end_ns else 0.0
        print(f"{path}: {info.size_bytes / 1e6:.1f} MB, {dur:.2f} s, {state}")
        for topic, (schema, n) in sorted(info.topics.items()):
            print(f"  {topic:28s} {schema:28s} {n:8d}")
            total += n
    print(f"total {total} messages")
    return 0
