"""A recording measured offline (issue 28): the one function ``auv-edge measure``, ``auv-edge
report`` and ``auv-edge batch --measure`` call.

    missing = missing_topics(rec.message_counts(), rematch=False)   # [] when measurable
    result = measure_recording(rec, overrides, rematch=False)       # RecordingMeasurement
    frames_csv, targets_csv = write_measurement(result, OUT.csv)

What it reads: each frame's disparity and rectified calibration (/stereo/disparity, the
/stereo/*/calibration records), the run's config (/run/config: its ``[measure]`` and the
segmenter it ran; a recording made before ``[measure]`` existed takes the defaults), and the
left image. A recording holds no target mask: the segmenter (``stereo.seg_model``) is run
again on the recorded left image (rectified with the frame's band when the run had a
calibration set). ``rematch``: the disparity computed again from the recorded pair over the
whole frame (``[stereo]`` with ``segment = false``; edge.commands.measure says why).
"""

from __future__ import annotations

import csv
import dataclasses
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from edge.core.config import Config, from_recorded, with_overrides
from edge.core.errors import InputError
from edge.log.reader import Recording
from edge.log.schemas import (
    DISPARITY,
    LEFT_CALIBRATION,
    LEFT_IMAGE,
    MEASUREMENT,
    RIGHT_IMAGE,
    STEREO_HINT,
)
from edge.measure.frame import FrameMeasurement, MeasureCamera, measure_frame
from edge.measure.table import FRAME_COLUMNS, TARGET_COLUMNS, frame_row, target_row
from edge.measure.track import TargetSummary, TargetTracker, summarise

if TYPE_CHECKING:
    from edge.log.report import MeasurementView


def missing_topics(counts: dict[str, int], rematch: bool = False) -> list[str]:
    """The topics a measurement needs that a recording (its topic ``counts``) lacks."""
    missing = [t for t in (LEFT_IMAGE, LEFT_CALIBRATION) if not counts.get(t)]
    need = RIGHT_IMAGE if rematch else DISPARITY
    if not counts.get(need):
        missing.append(need)
    return missing


def _grey(img: np.ndarray) -> np.ndarray:
    if img.ndim == 2:
        return np.ascontiguousarray(img)
    from edge.stereo.postprocess import to_grey_into

    out = np.empty(img.shape[:2], np.uint8)
    to_grey_into(np.ascontiguousarray(img), out)
    return out


class Rectify:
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


@dataclass(frozen=True, slots=True)
class MeasuredFrame:
    """One frame that was measured: its targets as (target id, measurement), maybe none;
    ``band`` the depth band its left image was rectified with (the disparity's frame)."""

    seq: int
    stamp_ns: int
    band: int
    targets: tuple[tuple[int, FrameMeasurement], ...]


@dataclass(slots=True)
class RecordingMeasurement:
    """A recording's measurement: every measured frame (in order), the per-target summaries,
    the recording's start (the CSVs' time origin) and the rectification of its left images
    (``rectify.left(image, frame.band)``: the image in the disparity's frame)."""

    start_ns: int
    frames: list[MeasuredFrame] = field(default_factory=list)
    summaries: list[TargetSummary] = field(default_factory=list)
    rectify: Rectify | None = None
    notes: list[str] = field(default_factory=list)  # what was done that a reader should know

    def rows(self) -> list[dict[str, Any]]:
        """The per-frame CSV rows (edge.measure.table.FRAME_COLUMNS)."""
        return [
            frame_row(f.seq, f.stamp_ns, self.start_ns, tid, m)
            for f in self.frames
            for tid, m in f.targets
        ]

    def target_rows(self) -> list[dict[str, Any]]:
        """The per-target CSV rows (edge.measure.table.TARGET_COLUMNS)."""
        return [target_row(s, self.start_ns) for s in self.summaries]


def measure_recording(
    rec: Recording,
    overrides: dict[str, Any] | None = None,
    *,
    rematch: bool = False,
    say: Callable[[str], None] = lambda _: None,
) -> RecordingMeasurement:
    """Measure every frame of ``rec`` (module docstring) under its recorded config with
    ``overrides`` (dotted keys, as ``--set``); ``say`` gets the notes for a reader (stderr).
    InputError when the recording lacks what a measurement needs (:func:`missing_topics`)."""
    counts = rec.message_counts()
    missing = missing_topics(counts, rematch)
    if missing:
        raise InputError(
            f"{rec.paths[0] if rec.paths else 'recording'}: cannot measure, the recording has "
            f"no {', '.join(missing)} (a target's size needs the disparity, the rectified "
            "calibration and the left image)"
        )
    recorded = rec.config
    cfg = from_recorded(recorded) if recorded is not None else Config()
    cfg = with_overrides(cfg, overrides or {})
    rect = Rectify(cfg)
    from edge.infer import SessionConfig, load_model
    from edge.infer.segment import Segmenter

    model = load_model(cfg.stereo.seg_model)
    out = RecordingMeasurement(rec.start_ns, rectify=rect)

    def note(text: str) -> None:
        out.notes.append(text)
        say(text)

    note(
        f"no target mask is recorded; recomputing it with the segmenter "
        f"({cfg.stereo.seg_model}) on the recorded left image"
        + (" (rectified with the frame's band)" if rect.rectifier is not None else "")
    )
    if counts.get(MEASUREMENT) and not rematch:
        note(
            "recorded with measure.live; measuring its disparity again gives the "
            f"{MEASUREMENT} values"
        )
    pipe = None
    seg = None
    tracker = TargetTracker(cfg.measure)
    found_rows: list[tuple[int, int, FrameMeasurement]] = []
    topics = {LEFT_IMAGE, LEFT_CALIBRATION, STEREO_HINT}
    topics |= {RIGHT_IMAGE} if rematch else {DISPARITY}
    for fr in rec.frames(topics):
        if fr.left is None or fr.calibration is None:
            continue
        band = rect.band(fr.hint)
        if rematch:
            if fr.right is None:
                continue
            left, right = rect.pair(fr.left, fr.right, band)
            if pipe is None:
                from edge.runtime.compose import build_pipeline

                st = dataclasses.replace(cfg.stereo, segment=False)
                pipe = build_pipeline(st, left.shape[:2])
                note("--rematch: the disparity over the whole frame, stereo.segment = false")
            grey = _grey(left)
            disp = pipe.process(grey, _grey(right))
        else:
            if fr.disparity is None:
                continue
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
        found = measure_frame(disp, mask, cam, cfg.measure)
        ids = tracker.add_frame(fr.stamp_ns, found)
        out.frames.append(
            MeasuredFrame(fr.seq, fr.stamp_ns, band, tuple(zip(ids, found, strict=True)))
        )
        found_rows.extend((tid, fr.stamp_ns, m) for tid, m in zip(ids, found, strict=True))
    out.summaries = summarise(found_rows)
    return out


def measurement_view(result: RecordingMeasurement) -> MeasurementView:
    """What ``auv-edge report`` draws of ``result`` (edge.log.report.MeasurementView): the
    length plot's points and bands, the per-target table, each frame's axes on the left
    image rectified as the disparity was (its band)."""
    from edge.log.report import AxisMark, LengthEstimate, LengthPoint, MeasurementView
    from edge.measure.scene import label

    t0 = result.start_ns
    view = MeasurementView(notes=list(result.notes))
    flags: dict[int, dict[str, int]] = {}
    for f in result.frames:
        t = (f.stamp_ns - t0) / 1e9
        marks = []
        for tid, m in f.targets:
            view.points.append(LengthPoint(tid, t, m.length_m, m.sigma_length_m, m.ok))
            a, b = m.ends_px[0], m.ends_px[1]
            marks.append(AxisMark(tid, (float(a[0]), float(a[1])), (float(b[0]), float(b[1])),
                                  label(m, tid), not m.ok))  # fmt: skip
            for fl in m.flags:
                flags.setdefault(tid, {}).setdefault(fl, 0)
                flags[tid][fl] += 1
        if marks:
            view.axes[f.seq] = marks
    for s in result.summaries:
        ln, ht = s.length, s.height
        first, last = (s.first_ns - t0) / 1e9, (s.last_ns - t0) / 1e9
        view.estimates.append(LengthEstimate(s.target_id, ln.value, ln.lo, ln.hi, first, last))
        why = ", ".join(f"{k} {n}" for k, n in sorted(flags.get(s.target_id, {}).items()))
        none = s.n_used == 0
        view.table.append({
            "target": str(s.target_id),
            "seen (s)": f"{first:.2f} - {last:.2f}",
            "frames used": f"{s.n_used} of {s.n_frames}",
            "frames flagged (why)": f"{s.n_frames - s.n_used}" + (f" ({why})" if why else ""),
            "length (m)": "-" if none else f"{ln.value:.3f} +- {ln.se:.3f}",
            "95 % interval (m)": "-" if none else f"{ln.lo:.3f} - {ln.hi:.3f}",
            "height (m)": "-" if none else f"{ht.value:.3f} +- {ht.se:.3f}",
            "range (m)": "-" if none else f"{s.range_m:.3f}",
        })  # fmt: skip
    rect = result.rectify
    if rect is not None and rect.rectifier is not None:
        view.left = lambda fr: rect.left(np.asarray(fr.left), rect.band(fr.hint))
    return view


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


def write_measurement(result: RecordingMeasurement, output: Path) -> tuple[Path, Path]:
    """The per-frame CSV at ``output`` and the per-target one beside it (:func:`targets_path`)."""
    output.parent.mkdir(parents=True, exist_ok=True)
    _write_csv(output, FRAME_COLUMNS, result.rows())
    tpath = targets_path(output)
    _write_csv(tpath, TARGET_COLUMNS, result.target_rows())
    return output, tpath


__all__ = [
    "MeasuredFrame", "RecordingMeasurement", "Rectify", "measure_recording",
    "measurement_view", "missing_topics", "targets_path", "write_measurement",
]  # fmt: skip
