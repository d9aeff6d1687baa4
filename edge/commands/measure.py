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
import csv
import dataclasses
import sys
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from edge.core.config import Config, from_recorded, with_overrides
from edge.core.errors import InputError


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


def _write_csv(path: Path, columns: Sequence[str], rows: Iterable[dict[str, Any]]) -> None:
    """A header and ``rows`` to ``path`` (a path the user names: written in place, as the
    other commands' outputs, so ``-o /dev/stdout`` works)."""
    with open(path, "w", newline="", encoding="utf-8") as f:
        w = csv.DictWriter(f, columns)
        w.writeheader()
        w.writerows(rows)


def targets_path(output: Path) -> Path:
    """OUT.csv -> OUT-targets.csv, the per-target summary beside the per-frame table."""
    return output.with_name(output.stem + "-targets.csv")


def _grey(img: np.ndarray) -> np.ndarray:
    if img.ndim == 2:
        return np.ascontiguousarray(img)
    from edge.stereo.postprocess import to_grey_into

    out = np.empty(img.shape[:2], np.uint8)
    to_grey_into(np.ascontiguousarray(img), out)
    return out


class _Rectify:
    """The run's calibration set, if it had one: the left (and right) view rectified with the
    frame's band (its recorded hint's depth_band), and that band's stated error (px)."""

    def __init__(self, cfg: Config) -> None:
        self.rectifier: Any = None
        self.errors: list[float] = []
        if not cfg.calibration.file:
            return
        from edge.geometry.calibration import read_calibration
        from edge.geometry.rectify import BandRectifier

        if not Path(cfg.calibration.file).is_file():
            raise InputError(
                f"the recording was rectified with {cfg.calibration.file}, which is not here: "
                "the left image cannot be rectified for the segmenter (give it with "
                "--set calibration.file=PATH)"
            )
        calset = read_calibration(cfg.calibration.file)
        self.rectifier = BandRectifier(calset)
        self.errors = [b.reprojection_error_px for b in calset.bands]

    def band(self, hint: dict[str, Any] | None) -> int:
        b = (hint or {}).get("depth_band")
        return int(b) if isinstance(b, int) and 0 <= b < len(self.errors) else 0

    def left(self, img: np.ndarray, band: int) -> np.ndarray:
        if self.rectifier is None:
            return img
        out = np.empty_like(img)
        self.rectifier.rectify_left(np.ascontiguousarray(img), band, out)
        return out

    def pair(self, left: np.ndarray, right: np.ndarray, band: int) -> tuple[np.ndarray, np.ndarray]:
        if self.rectifier is None:
            return left, right
        ol, orr = np.empty_like(left), np.empty_like(right)
        self.rectifier.rectify(
            np.ascontiguousarray(left), np.ascontiguousarray(right), band, ol, orr
        )
        return ol, orr

    def sigma_px(self, band: int) -> float:
        return self.errors[band] if self.errors else 0.0


def cmd_measure(args: argparse.Namespace) -> int:
    from edge.core.overrides import parse_overrides
    from edge.log.reader import open_recording
    from edge.log.schemas import (
        DISPARITY,
        LEFT_CALIBRATION,
        LEFT_IMAGE,
        MEASUREMENT,
        RIGHT_IMAGE,
        STEREO_HINT,
    )
    from edge.measure.frame import MeasureCamera, measure_frame
    from edge.measure.table import FRAME_COLUMNS, TARGET_COLUMNS, frame_row, target_row
    from edge.measure.track import TargetTracker, summarise

    rec = open_recording(args.input, stream=args.stream)
    counts = rec.message_counts()
    missing = [t for t in (LEFT_IMAGE, LEFT_CALIBRATION) if not counts.get(t)]
    if not args.rematch and not counts.get(DISPARITY):
        missing.append(DISPARITY)
    if args.rematch and not counts.get(RIGHT_IMAGE):
        missing.append(RIGHT_IMAGE)
    if missing:
        raise InputError(
            f"{args.input}: cannot measure, the recording has no {', '.join(missing)} "
            "(a target's size needs the disparity, the rectified calibration and the left image)"
        )
    recorded = rec.config
    cfg = from_recorded(recorded) if recorded is not None else Config()
    cfg = with_overrides(cfg, parse_overrides(args.set))
    mcfg = cfg.measure
    rect = _Rectify(cfg)
    output = args.output or default_output(args.input)
    say = print if not args.quiet else (lambda *a, **k: None)
    from edge.infer import SessionConfig, load_model
    from edge.infer.segment import Segmenter

    model = load_model(cfg.stereo.seg_model)
    print(
        f"{args.input}: no target mask is recorded; recomputing it with the segmenter "
        f"({cfg.stereo.seg_model}) on the recorded left image"
        + (" (rectified with the frame's band)" if rect.rectifier is not None else ""),
        file=sys.stderr,
    )
    if counts.get(MEASUREMENT) and not args.rematch:
        print(f"{args.input}: recorded with measure.live; measuring its disparity again "
              f"gives the {MEASUREMENT} values", file=sys.stderr)  # fmt: skip
    pipe = None
    seg = None
    tracker = TargetTracker(mcfg)
    rows: list[dict[str, Any]] = []
    found_rows: list[tuple[int, int, Any]] = []
    start_ns = rec.start_ns
    topics = {LEFT_IMAGE, LEFT_CALIBRATION, STEREO_HINT}
    topics |= {RIGHT_IMAGE} if args.rematch else {DISPARITY}
    n_frames = 0
    for fr in rec.frames(topics):
        if fr.left is None or fr.calibration is None:
            continue
        if not args.rematch and fr.disparity is None:
            continue
        n_frames += 1
        band = rect.band(fr.hint)
        if args.rematch:
            if fr.right is None:
                continue
            left, right = rect.pair(fr.left, fr.right, band)
            if pipe is None:
                from edge.runtime.compose import build_pipeline

                st = dataclasses.replace(cfg.stereo, segment=False)
                pipe = build_pipeline(st, left.shape[:2])
                print("--rematch: the disparity over the whole frame, stereo.segment = false",
                      file=sys.stderr)  # fmt: skip
            disp = pipe.process(_grey(left), _grey(right))
            grey = _grey(left)
        else:
            disp = np.ascontiguousarray(fr.disparity, np.float32)
            grey = _grey(rect.left(fr.left, band))
        if seg is None:
            seg = Segmenter(model, grey.shape, SessionConfig(threads=cfg.stereo.threads))
        mask = seg(grey)
        k = fr.calibration.K
        cam = MeasureCamera(
            float(k[0, 0]), float(k[0, 2]), float(k[1, 2]), float(fr.calibration.baseline_m),
            rect.sigma_px(band),
        )  # fmt: skip
        found = measure_frame(disp, mask, cam, mcfg)
        for tid, m in zip(tracker.add_frame(fr.stamp_ns, found), found, strict=True):
            rows.append(frame_row(fr.seq, fr.stamp_ns, start_ns, tid, m))
            found_rows.append((tid, fr.stamp_ns, m))
    summaries = summarise(found_rows)
    output.parent.mkdir(parents=True, exist_ok=True)
    _write_csv(output, FRAME_COLUMNS, rows)
    tpath = targets_path(output)
    _write_csv(tpath, TARGET_COLUMNS, [target_row(s, start_ns) for s in summaries])
    used = sum(r["used"] == "1" for r in rows)
    say(f"{n_frames} frames, {len(rows)} measurements ({used} unflagged), {len(summaries)} targets")
    for s in summaries:
        ln = s.length
        ci = "no unflagged frame" if s.n_used == 0 else (
            f"{ln.value:.3f} m [{ln.lo:.3f}, {ln.hi:.3f}] 95 %"
        )  # fmt: skip
        say(f"  target {s.target_id}: {s.n_used}/{s.n_frames} frames, length {ci}")
    print(f"wrote {output} and {tpath}")
    return 0
