"""``auv-edge measure IN.mcap [-o OUT.csv]``: the target's length and size in a recording.

    auv-edge measure IN [-o OUT.csv] [--set measure.KEY=VALUE] [--rematch] [--quiet]

Writes OUT.csv (one row per frame and target: edge.measure.table.FRAME_COLUMNS) and beside it
OUT-targets.csv (one row per target: its unflagged frames combined, the 95 % interval),
and prints the per-target table. Default OUT: IN's name with ``-measure.csv``.

What it reads: each frame's disparity and rectified calibration (/stereo/disparity, the
/stereo/*/calibration records), the run's config (/run/config: its ``[measure]`` and the
segmenter it ran; a recording made before ``[measure]`` existed takes the defaults), and the
left image. A recording holds no target mask: the segmenter (``stereo.seg_model``) is run
again on the recorded left image (rectified with the frame's band when the run had a
calibration set), and the command says so. A recording without disparity, calibration or
left images cannot be measured: the command says what is missing and exits 2.

``--rematch``: the recorded disparity of a segmented run exists only inside the
segmenter's mask, which is coarse (a rendered frame's IoU about 0.4): the target's ends are
cut off. With --rematch the disparity is computed again from the recorded pair over the
whole frame (the run's ``[stereo]`` with ``segment = false``), which the measurement
needs (BENCHMARKS.md, issue 28). Slower: a second or so per frame.

A recording made with ``measure.live = true``: its disparity is the one the runtime measured
(the U-Net's mask grown, edge.pipeline ``MEASURE_GROW``: within 2 % on the rig, no
--rematch needed), and /stereo/measurement holds only each target's axis and label, so the
command recomputes from the recorded disparity, which gives the recorded values (the ids
are this command's tracker's: the live scene numbers the targets of each frame 1..).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from edge.runtime.measure import targets_path


def register(sub: argparse._SubParsersAction) -> None:
    m = sub.add_parser("measure", help="the target's length and size per frame and per target")
    m.add_argument("input", type=Path, help=".mcap file or folder of rotated files")
    m.add_argument("-o", "--output", type=Path, help="per-frame CSV (default IN-measure.csv)")
    m.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override")
    m.add_argument(
        "--rematch", action="store_true",
        help="compute the disparity again over the whole frame (segment off)",
    )  # fmt: skip
    m.add_argument("--stream", action="store_true", help="read a truncated file as it is")
    m.add_argument("--quiet", action="store_true", help="no per-target table")
    m.set_defaults(handler=cmd_measure)


def default_output(path: Path) -> Path:
    """IN.mcap -> IN-measure.csv (a folder: <folder>-measure.csv beside it)."""
    return path.with_name(path.stem + "-measure.csv")


def cmd_measure(args: argparse.Namespace) -> int:
    from edge.core.overrides import parse_overrides
    from edge.log.reader import open_recording
    from edge.runtime.measure import measure_recording, write_measurement

    rec = open_recording(args.input, stream=args.stream)
    result = measure_recording(
        rec, parse_overrides(args.set), rematch=args.rematch,
        say=lambda text: print(f"{args.input}: {text}", file=sys.stderr),
    )  # fmt: skip
    output, tpath = write_measurement(result, args.output or default_output(args.input))
    rows = result.rows()
    if not args.quiet:
        used = sum(r["used"] == "1" for r in rows)
        print(f"{len(result.frames)} frames, {len(rows)} measurements ({used} unflagged), "
              f"{len(result.summaries)} targets")  # fmt: skip
        for s in result.summaries:
            ln = s.length
            ci = "no unflagged frame" if s.n_used == 0 else (
                f"{ln.value:.3f} m [{ln.lo:.3f}, {ln.hi:.3f}] 95 %"
            )  # fmt: skip
            print(f"  target {s.target_id}: {s.n_used}/{s.n_frames} frames, length {ci}")
    print(f"wrote {output} and {tpath}")
    return 0


__all__ = ["cmd_measure", "default_output", "register", "targets_path"]
