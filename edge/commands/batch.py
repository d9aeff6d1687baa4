"""``auv-edge batch``: many recordings through the replay path on Ray (edge.fleet).

    auv-edge batch INPUTS... -o OUTDIR [--set KEY=VALUE ...] [--address auto|ray://host:port]
                   [--workers N] [--range-frames N] [--measure] [--quiet]

INPUTS are recordings or folders of them. Each recording's frames are cut at MCAP chunk
boundaries into ranges, replayed by Ray workers (one pipeline each, ``--set`` as in
``auv-edge replay``) and merged into ``OUTDIR/<recording>.mcap``; ``OUTDIR/manifest.json``
makes a re-run skip what is done, ``OUTDIR/summary.csv`` and ``OUTDIR/report.html`` hold the
per-recording table. Without ``--address`` a local Ray instance is started with
``--workers`` workers (default: the CPUs over ``stereo.threads``). Needs the ``fleet`` extra
(``pip install 'auv-edge[fleet]'``). ``--measure``: each output measured as ``auv-edge
measure`` does (``OUTDIR/<recording>-measure.csv`` and ``-measure-targets.csv``), the
fleet's per-target table in ``OUTDIR/measure-summary.csv`` and the report. Exit 0 when
every range is done, 2 on bad input or a range that failed for good (the manifest keeps
what was done).
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path
from typing import Any

from edge.core.errors import ConfigError
from edge.core.overrides import parse_overrides


def register(sub: argparse._SubParsersAction) -> None:
    b = sub.add_parser("batch", help="reprocess many recordings on Ray (resumable)")
    b.add_argument("inputs", nargs="+", type=Path, help="recordings or folders of them")
    b.add_argument("-o", "--output", type=Path, required=True, help="output folder")
    b.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override")
    b.add_argument("--address", help="a Ray cluster: auto | ray://host:10001 (default: local)")
    b.add_argument("--workers", type=int, help="workers (default: CPUs / stereo.threads)")
    b.add_argument(
        "--range-frames", type=int, default=16,
        help="frames per range at least (whole MCAP chunks; default 16)",
    )  # fmt: skip
    b.add_argument(
        "--measure", action="store_true",
        help="measure each output's target (auv-edge measure's CSVs, a fleet summary)",
    )  # fmt: skip
    b.add_argument("--quiet", action="store_true", help="no progress line")
    b.set_defaults(handler=cmd_batch)


class _Progress:
    """ranges and frames done, frames/s across the cluster: the progress line on stderr
    (edge.commands.progress), at every range."""

    def __init__(self, quiet: bool) -> None:
        from edge.commands.progress import ProgressLine
        from edge.fleet.job import Rate

        self.rate = Rate()
        self.line = ProgressLine(quiet=quiet)

    def __call__(self, ranges_done: int, ranges: int, frames_done: int, frames: int) -> None:
        fps = self.rate(frames_done)
        frac = frames_done / frames if frames else 1.0
        text = f"ranges {ranges_done}/{ranges}  frames {frames_done}/{frames}  {fps:.2f} frames/s"
        self.line.update(frac, " " + text)  # two spaces after the percentage, as always


def cmd_batch(args: argparse.Namespace) -> int:
    from edge.fleet.job import MEASURE_SUMMARY, run_batch
    from edge.fleet.ray_exec import RayExecutor
    from edge.log.report import write_batch_report

    if args.workers is not None and args.workers < 1:
        raise ConfigError("--workers", f"must be >= 1, got {args.workers}")
    if args.range_frames < 1:
        raise ConfigError("--range-frames", f"must be >= 1, got {args.range_frames}")
    overrides = parse_overrides(args.set)

    def executor(plans: list[Any]) -> RayExecutor:
        threads = max(p.threads for p in plans)
        workers = args.workers or max(1, (os.cpu_count() or 1) // threads)
        return RayExecutor(workers, threads, args.address)

    t0 = time.monotonic()
    progress = _Progress(args.quiet)
    rows = run_batch(
        args.inputs, args.output, overrides, executor,
        min_frames=args.range_frames, progress=progress, measure=args.measure,
    )  # fmt: skip
    progress.line.close()
    measured = None
    if args.measure:
        measured = _read_csv(Path(args.output) / MEASURE_SUMMARY)
    report = write_batch_report(rows, args.output, measured)
    frames = sum(int(r["frames"]) for r in rows)
    for r in rows:
        print(
            f"{r['recording']:<24} {r['frames']:>6} frames  reproduced {r['reproduced'] or '-'}  "
            f"valid {r['valid_ratio']}  target median {r['target_median_m'] or '-'} m"
        )
    print(f"{frames} frames in {len(rows)} recordings, {time.monotonic() - t0:.1f} s")
    print(f"summary    {Path(args.output) / 'summary.csv'}")
    if measured is not None:
        for r in measured:
            ln = f"{float(r['length_m']):.3f} m" if r["length_m"] else "no unflagged frame"
            print(f"{r['recording']:<24} target {r['target_id']:>3}  "
                  f"{r['n_used']}/{r['n_frames']} frames  length {ln}")  # fmt: skip
        print(f"measured   {Path(args.output) / MEASURE_SUMMARY}")
    print(f"report     {report}")
    return 0


def _read_csv(path: Path) -> list[dict[str, str]]:
    import csv

    with open(path, newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


__all__ = ["cmd_batch", "register"]
