"""run_batch: a job over many recordings (plan -> skip done -> execute -> merge -> summary).

Inputs are recordings (a file) or folders of them (each run in a folder: its rotated files);
each run's output is ``OUTDIR/<run>.mcap``. With ``measure`` each merged output is measured
(edge.runtime.measure, as ``auv-edge measure``): ``OUTDIR/<run>-measure.csv`` and
``OUTDIR/<run>-measure-targets.csv`` beside it, and the fleet's per-target summary,
``OUTDIR/measure-summary.csv`` (:data:`MEASURE_SUMMARY_FIELDS`: the recording, then the
targets CSV's columns). The executor is anything with ``run(tasks,
on_result)`` used as a context manager (edge.fleet.ray_exec.RayExecutor); the driver alone
writes the manifest, after every range, so an interrupted job resumes where it stopped.
"""

from __future__ import annotations

import csv
import io
import shutil
import statistics
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from edge.core.errors import ConfigError, FleetError
from edge.fleet.manifest import Manifest
from edge.fleet.plan import Range, config_digest, scan_run
from edge.fleet.work import RangeResult, RangeTask
from firmware_interface.common.files import write_text_atomic

SUMMARY_FIELDS = (
    "recording", "frames", "ranges", "reproduced", "identical", "valid_ratio",
    "target_frames", "target_min_m", "target_median_m", "target_max_m", "output",
)  # fmt: skip


MEASURE_SUMMARY = "measure-summary.csv"


def measure_summary_fields() -> tuple[str, ...]:
    """The fleet's measurement summary columns: ``recording``, then the per-target CSV's."""
    from edge.measure.table import TARGET_COLUMNS

    return ("recording", *TARGET_COLUMNS)


@dataclass(frozen=True, slots=True)
class RunPlan:
    """One recording of the job: its files, ranges, config digest and threads per worker."""

    name: str
    files: tuple[Path, ...]
    ranges: tuple[Range, ...]
    config_digest: str
    threads: int
    changed: tuple[str, ...] = ()  # the --set keys: "reproduced" is then not asked


def find_runs(inputs: Sequence[Path]) -> list[tuple[str, list[Path]]]:
    """(name, files) of every run in ``inputs``; ConfigError when two share a name."""
    from edge.log.reader import run_groups

    runs: dict[str, list[Path]] = {}
    for item in inputs:
        for files in run_groups(Path(item)):
            name = files[0].stem
            if name in runs:
                raise ConfigError(
                    "INPUTS", f"two recordings named {name!r} ({runs[name][0]}, {files[0]}): "
                    "outputs are named by recording; rename one or run them apart",
                )  # fmt: skip
            runs[name] = files
    if not runs:
        raise ConfigError("INPUTS", "no recordings given")
    return list(runs.items())


def frames_stand_alone(counts: dict[str, int], cfg: Any) -> bool:
    """Whether a recording (its topic ``counts``) can be cut into ranges replayed apart: each
    frame carries its hint (``/stereo/hint``, what it took from the frames before), or, in a
    recording made before hints, nothing carries from frame to frame under ``cfg`` (no depth
    bands of a calibration set, no target window whose band follows the frames before)."""
    from edge.log.schemas import LEFT_IMAGE, STEREO_HINT

    frames = counts.get(LEFT_IMAGE, 0)
    if frames and counts.get(STEREO_HINT, 0) == frames:
        return True
    return not cfg.calibration.file and not (cfg.stereo.segment and cfg.stereo.window)


def plan_job(
    inputs: Sequence[Path],
    outdir: Path,
    overrides: dict[str, Any],
    min_frames: int,
    strips: int | None = None,
) -> list[RunPlan]:
    """Every run's ranges and config digest (which covers ``strips``: the disparity depends
    on the SGM strips)."""
    from edge import __version__
    from edge.camera.mcap_source import McapSource
    from edge.core.config import to_dict
    from edge.runtime.replay import replay_config

    plans = []
    changed = tuple(sorted(overrides))
    for name, files in find_runs(inputs):
        src = McapSource(files)
        try:
            cfg = replay_config(src, files[0], outdir / f"{name}.mcap", overrides)
            alone = frames_stand_alone(src.recording.message_counts(), cfg)
        finally:
            src.close()
        ranges = scan_run(name, files, min_frames, splittable=alone)
        digest = config_digest(to_dict(cfg), f"{__version__} strips={strips}")
        plans.append(
            RunPlan(name, tuple(files), tuple(ranges), digest, cfg.stereo.threads, changed)
        )
    return plans


def _clean_tmp(parts: Path) -> None:
    if parts.is_dir():
        for p in parts.glob("*.tmp-*"):  # what killed attempts left
            shutil.rmtree(p, ignore_errors=True)


def _entry(r: Range, digest: str, res: RangeResult) -> dict[str, Any]:
    return {
        "input_digest": r.input_digest, "config_digest": digest, "output": res.output,
        "frames": res.frames, "first": r.first, "window": r.window, **res.counts,
        "valid_ratio": res.valid_ratio, "target_range_m": res.target_range_m,
        "wall_s": round(res.wall_s, 3), "peak_rss_mb": res.peak_rss_mb, "pid": res.pid,
    }  # fmt: skip


def run_batch(
    inputs: Sequence[Path],
    outdir: Path,
    overrides: dict[str, Any],
    executor: Callable[[list[RunPlan]], Any],
    *,
    min_frames: int = 16,
    progress: Callable[[int, int, int, int], None] | None = None,
    measure: bool = False,
) -> list[dict[str, Any]]:
    """Run the job; returns the summary rows (also in ``OUTDIR/summary.csv``).
    ``executor(plans)`` makes the executor (called only when some range is not done yet);
    ``progress(ranges_done, ranges, frames_done, frames)`` after every range; ``measure``:
    each output measured (module docstring; :func:`measure_outputs`)."""
    import numba

    from edge.log.merge import merge_parts

    strips = int(numba.config.NUMBA_NUM_THREADS)  # type: ignore[attr-defined]  # as a replay here
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    manifest = Manifest(outdir / "manifest.json")
    plans = plan_job(inputs, outdir, overrides, min_frames, strips)
    by_key = {r.key: (p, r) for p in plans for r in p.ranges}
    tasks: list[RangeTask] = []
    for p in plans:
        parts = outdir / "parts" / p.name
        _clean_tmp(parts)
        for r in p.ranges:
            if manifest.done(r.key, r.input_digest, p.config_digest) is None:
                manifest.ranges.pop(r.key, None)
                shutil.rmtree(parts / f"{r.index:05d}", ignore_errors=True)  # stale output
                tasks.append(RangeTask(r, dict(overrides), str(parts), strips))
    n_ranges = len(by_key)
    n_frames = sum(r.frames for _, r in by_key.values())
    done_ranges = n_ranges - len(tasks)
    done_frames = n_frames - sum(t.range.frames for t in tasks)
    if progress is not None:
        progress(done_ranges, n_ranges, done_frames, n_frames)

    def on_result(res: RangeResult) -> None:
        nonlocal done_ranges, done_frames
        p, r = by_key[res.key]
        if res.key in manifest.ranges:  # pragma: no cover - the executor runs each task once
            raise FleetError(res.key, "answered twice")
        manifest.ranges[res.key] = _entry(r, p.config_digest, res)
        manifest.save()
        done_ranges += 1
        done_frames += res.frames
        if progress is not None:
            progress(done_ranges, n_ranges, done_frames, n_frames)

    if tasks:
        with executor(plans) as ex:
            ex.run(tasks, on_result)
    rows = [_merge(p, outdir, manifest, merge_parts) for p in plans]
    for p in plans:
        _clean_tmp(outdir / "parts" / p.name)
    _write_csv(outdir / "summary.csv", rows)
    if measure:
        measure_outputs(outdir, [outdir / str(r["output"]) for r in rows])
    return rows


def measure_outputs(outdir: Path, outputs: Sequence[Path]) -> list[dict[str, Any]]:
    """Measure each output recording under its recorded config (edge.runtime.measure: the
    function ``auv-edge measure`` calls): its two CSVs beside it, and the fleet's per-target
    rows in ``OUTDIR/measure-summary.csv`` (returned). An output that cannot be measured
    (no disparity, calibration or left image: an uncalibrated rig) has no CSVs and no rows,
    and says so on stderr; the others are measured."""
    import sys

    from edge.log.reader import open_recording
    from edge.runtime.measure import measure_recording, missing_topics, write_measurement

    rows: list[dict[str, Any]] = []
    for out in outputs:
        rec = open_recording(out)
        missing = missing_topics(rec.message_counts())
        if missing:
            print(f"{out}: not measured, it has no {', '.join(missing)}", file=sys.stderr)
            continue
        result = measure_recording(rec)
        write_measurement(result, out.with_name(out.stem + "-measure.csv"))
        rows.extend({"recording": out.stem, **r} for r in result.target_rows())
    buf = io.StringIO()
    w = csv.DictWriter(buf, measure_summary_fields(), lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    write_text_atomic(Path(outdir) / MEASURE_SUMMARY, buf.getvalue())
    return rows


def _merge(p: RunPlan, outdir: Path, manifest: Manifest, merge: Any) -> dict[str, Any]:
    entries = [manifest.ranges[r.key] for r in p.ranges]
    out = outdir / f"{p.name}.mcap"
    keys = [r.key for r in p.ranges]
    state = {"ranges": keys, "config_digest": p.config_digest,
             "inputs": [r.input_digest for r in p.ranges]}  # fmt: skip
    rec = manifest.recordings.get(p.name)
    if rec is None or {k: rec.get(k) for k in state} != state or not out.exists():
        parts = [(outdir / e["output"], int(e["first"])) for e in entries]
        frames = merge(parts, out)
        planned = sum(r.frames for r in p.ranges)
        if frames != planned:
            raise FleetError(p.name, f"merged {frames} frames, planned {planned}")
        manifest.recordings[p.name] = {**state, "output": out.name, "frames": frames}
        manifest.save()
    return _row(p, entries, out, manifest.recordings[p.name]["frames"])


def _row(p: RunPlan, entries: list[dict[str, Any]], out: Path, frames: int) -> dict[str, Any]:
    if p.changed:
        reproduced = f"n/a (--set {' '.join(p.changed)})"  # not asked: the config changed
    else:
        reproduced = ""  # the input holds no disparity
    ident = sum(int(e.get("identical", 0)) for e in entries)
    recorded = ident + sum(int(e.get("different", 0)) for e in entries)
    vr = [float(v) for e in entries for v in e.get("valid_ratio", [])]
    tr = sorted(float(v) for e in entries for v in e.get("target_range_m", []))
    return {
        "recording": p.name,
        "frames": frames,
        "ranges": len(entries),
        # bit for bit against the recorded disparity ("" when the input holds none)
        "reproduced": reproduced or ("yes" if ident == recorded else "no" if recorded else ""),
        "identical": ident,
        "valid_ratio": round(statistics.fmean(vr), 4) if vr else "",
        "target_frames": len(tr),
        "target_min_m": round(tr[0], 3) if tr else "",
        "target_median_m": round(statistics.median(tr), 3) if tr else "",
        "target_max_m": round(tr[-1], 3) if tr else "",
        "output": out.name,
    }


def _write_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    buf = io.StringIO()
    w = csv.DictWriter(buf, SUMMARY_FIELDS, lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    write_text_atomic(path, buf.getvalue())


class Rate:
    """frames/s across the cluster since the first call that had work to do."""

    def __init__(self) -> None:
        self.t0: float | None = None
        self.f0 = 0

    def __call__(self, frames_done: int) -> float:
        now = time.monotonic()
        if self.t0 is None:
            self.t0, self.f0 = now, frames_done
            return 0.0
        dt = now - self.t0
        return (frames_done - self.f0) / dt if dt > 0 else 0.0


__all__ = [
    "MEASURE_SUMMARY",
    "SUMMARY_FIELDS",
    "Rate",
    "RunPlan",
    "find_runs",
    "frames_stand_alone",
    "measure_outputs",
    "measure_summary_fields",
    "plan_job",
    "run_batch",
]
