"""``write_report``: one self-contained HTML page about a recording (inline SVG, base64 PNG).

Plots over time (seconds from the first message): frame rate (from frame stamps, and the
``fps`` field of /health when present), latency per stage (``latency_ms`` of /health), target
range (``target_range_m``) and valid disparity ratio (``valid_ratio``), then a strip of
sampled frames, each its left image beside its disparity. A field absent from every /health
message is shown as "no data"; a line is broken where a value is missing (a frame without a
target has no range: no point, and no line across it).

The target's measurement (issue 28; the caller measures, the report only draws a
:class:`MeasurementView`, which knows nothing of how): a plot of each target's length over
time (per-frame values with their one-sigma bars, hollow when flagged, and the per-target
estimate with its 95 % interval as a band), a table per target, and the measured axis drawn
on the left thumbnails (its end points and the length as text). Without a measurement the
section says why (the recording lacks what a measurement needs).

``batch_section(rows)`` is the fleet job's table (one row per recording: frames, reproduced
bit for bit, valid ratio, target range statistics; edge.fleet.job), ``write_batch_report``
the job's page holding it.

Texture recovery (issue 17): for sampled frames, the left image before and after restoration
(when the recording has /stereo/left/image_restored) and a thumbnail of the frame's mesh
(when the caller passes ``mesh_thumbnail``, a function of the frame: the report itself knows
nothing of meshing).
"""

from __future__ import annotations

import base64
import html
import json
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from edge.log.reader import Recording
from edge.log.records import RecordedFrame
from edge.log.schemas import DISPARITY, HEALTH, LEFT_IMAGE, LEFT_RESTORED, POINTS, STEREO_HINT

MeshThumbnail = Callable[[RecordedFrame], "np.ndarray | None"]

_COLOURS = ("#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2")
Series = dict[str, tuple[Sequence[float], Sequence[float]]]
THUMB_WIDTH = 320  # px, the sampled frames' thumbnails (two to a row)


@dataclass(frozen=True, slots=True)
class AxisMark:
    """One target's measured axis on one frame: its end points (x, y) in the left image's
    pixels (the disparity's frame), the text drawn beside it, flagged or counted."""

    target_id: int
    a_px: tuple[float, float]
    b_px: tuple[float, float]
    text: str
    flagged: bool


@dataclass(frozen=True, slots=True)
class LengthPoint:
    """One frame's length of one target (m, its one sigma), ``t_s`` from the start; ``used``:
    unflagged, so counted in the target's estimate."""

    target_id: int
    t_s: float
    length_m: float
    sigma_m: float
    used: bool


@dataclass(frozen=True, slots=True)
class LengthEstimate:
    """One target's combined length (m) and 95 % interval over [first_s, last_s] (NaN: no
    unflagged frame)."""

    target_id: int
    value_m: float
    lo_m: float
    hi_m: float
    first_s: float
    last_s: float


@dataclass(slots=True)
class MeasurementView:
    """What the report draws of a measurement (built by the caller: edge.runtime.measure).

    ``points`` and ``estimates``: the length plot; ``table``: one row per target (column
    name -> text, in order); ``axes``: each measured frame's axes by its seq; ``left``: the
    left image of a frame in the disparity's frame (rectified with its band; None: the image
    as recorded); ``notes``: how it was measured; ``missing``: non-empty when the recording
    could not be measured (then the rest is empty), saying why."""

    points: list[LengthPoint] = field(default_factory=list)
    estimates: list[LengthEstimate] = field(default_factory=list)
    table: list[dict[str, str]] = field(default_factory=list)
    axes: dict[int, list[AxisMark]] = field(default_factory=dict)
    left: Callable[[RecordedFrame], np.ndarray] | None = None
    notes: list[str] = field(default_factory=list)
    missing: str = ""


def _fmt(v: float) -> str:
    return f"{v:.3g}"


def svg_plot(title: str, unit: str, series: Series, width: int = 720, height: int = 220) -> str:
    """A line plot as an inline ``<svg>``: ``series`` maps a name to (t_s, values)."""
    raw = {k: (np.asarray(t, float), np.asarray(y, float)) for k, (t, y) in series.items()}
    pts = {k: (t[np.isfinite(y)], y[np.isfinite(y)]) for k, (t, y) in raw.items()}
    pts = {k: v for k, v in pts.items() if v[0].size}
    head = f"<h3>{html.escape(title)}</h3>"
    if not pts:
        return head + "<p class='nodata'>no data</p>"
    ml, mr, mt, mb = 56, 12, 10, 30
    t_all = np.concatenate([t for t, _ in pts.values()])
    y_all = np.concatenate([y for _, y in pts.values()])
    t0, t1 = float(t_all.min()), float(t_all.max())
    y0, y1 = min(0.0, float(y_all.min())), float(y_all.max())
    t1 = t1 if t1 > t0 else t0 + 1.0
    y1 = y1 if y1 > y0 else y0 + 1.0
    pw, ph = width - ml - mr, height - mt - mb

    def sx(t: np.ndarray) -> np.ndarray:
        return ml + (t - t0) / (t1 - t0) * pw

    def sy(y: np.ndarray) -> np.ndarray:
        return mt + ph - (y - y0) / (y1 - y0) * ph

    parts = [
        f"<svg xmlns='http://www.w3.org/2000/svg' width='{width}' height='{height}' "
        f"role='img' aria-label='{html.escape(title)}'>",
        f"<rect x='{ml}' y='{mt}' width='{pw}' height='{ph}' fill='none' stroke='#999'/>",
    ]
    for frac in (0.0, 0.5, 1.0):
        yv, tv = y0 + frac * (y1 - y0), t0 + frac * (t1 - t0)
        yy = float(sy(np.array(yv)))
        xx = float(sx(np.array(tv)))
        parts.append(f"<text x='{ml - 4}' y='{yy + 4:.1f}' text-anchor='end'>{_fmt(yv)}</text>")
        parts.append(
            f"<text x='{xx:.1f}' y='{height - 12}' text-anchor='middle'>{_fmt(tv)} s</text>"
        )
    parts.append(f"<text x='4' y='{mt + 10}'>{html.escape(unit)}</text>")
    for i, name in enumerate(pts):
        c = _COLOURS[i % len(_COLOURS)]
        for t, y in _runs(*raw[name]):  # a missing value breaks the line
            if t.size == 1:
                parts.append(f"<circle cx='{float(sx(t)[0]):.1f}' cy='{float(sy(y)[0]):.1f}' "
                             f"r='2' fill='{c}'/>")  # fmt: skip
                continue
            xy = " ".join(f"{a:.1f},{b:.1f}" for a, b in zip(sx(t), sy(y), strict=True))
            parts.append(f"<polyline fill='none' stroke='{c}' stroke-width='1.5' points='{xy}'/>")
        lx = ml + 8 + 110 * i
        parts.append(f"<text x='{lx}' y='{mt + ph + 26}' fill='{c}'>{html.escape(name)}</text>")
    parts.append("</svg>")
    return head + "".join(parts)


def _runs(t: np.ndarray, y: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """The runs of consecutive finite values of y (and their t)."""
    ok = np.isfinite(y)
    edges = np.flatnonzero(np.diff(np.concatenate(([0], ok.astype(np.int8), [0]))))
    return [(t[a:b], y[a:b]) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def _thumbnail(disp: np.ndarray, width: int = THUMB_WIDTH) -> str:
    import cv2

    d = np.asarray(disp, dtype=np.float32)
    valid = np.isfinite(d)
    hi = float(np.percentile(d[valid], 99)) if valid.any() else 1.0
    lo = float(d[valid].min()) if valid.any() else 0.0
    scale = 255.0 / (hi - lo) if hi > lo else 1.0
    u8 = np.clip((np.where(valid, d, lo) - lo) * scale, 0, 255).astype(np.uint8)
    rgb = cv2.applyColorMap(u8, cv2.COLORMAP_TURBO)
    rgb[~valid] = 0
    h = max(1, round(d.shape[0] * width / d.shape[1]))
    small = cv2.resize(rgb, (width, h), interpolation=cv2.INTER_AREA)
    ok, png = cv2.imencode(".png", small)
    if not ok:  # pragma: no cover - OpenCV encodes any uint8 BGR image
        return ""
    return base64.b64encode(png.tobytes()).decode("ascii")


def _png_b64(image: np.ndarray, width: int = 200) -> str:
    """uint8 grey or RGB image -> base64 PNG ``width`` px wide."""
    import cv2

    bgr = image[:, :, ::-1] if image.ndim == 3 else image
    h = max(1, round(image.shape[0] * width / image.shape[1]))
    small = cv2.resize(np.ascontiguousarray(bgr), (width, h), interpolation=cv2.INTER_AREA)
    ok, png = cv2.imencode(".png", small)
    return base64.b64encode(png.tobytes()).decode("ascii") if ok else ""


def _figure(what: str, caption: str, b64: str) -> str:
    alt = html.escape(f"{what} {caption}")
    return (f"<figure><img alt='{alt}' src='data:image/png;base64,{b64}'/>"
            f"<figcaption>{html.escape(what)}</figcaption></figure>")  # fmt: skip


def _texture_section(
    recording: Recording, t0: int, n: int, mesh_thumbnail: MeshThumbnail | None
) -> str:
    counts = recording.message_counts()
    n_restored = counts.get(LEFT_RESTORED, 0)
    if not n_restored and mesh_thumbnail is None:
        return ""
    topics = {LEFT_IMAGE, LEFT_RESTORED} | ({POINTS} if mesh_thumbnail is not None else set())
    frames = counts.get(LEFT_IMAGE, 0)
    pick = set(np.linspace(0, frames - 1, min(n, frames)).round().astype(int).tolist())
    rows: list[str] = []
    for i, fr in enumerate(recording.frames(topics=topics)):
        if i not in pick:
            continue
        cap = f"seq {fr.seq}, t = {(fr.stamp_ns - t0) / 1e9:.2f} s"
        figs = []
        if fr.restored is not None and fr.left is not None:
            figs.append(_figure("before", cap, _png_b64(fr.left)))
            figs.append(_figure("after (restored)", cap, _png_b64(fr.restored)))
        thumb = mesh_thumbnail(fr) if mesh_thumbnail is not None else None
        if thumb is not None:
            figs.append(_figure("mesh", cap, _png_b64(thumb)))
        if figs:
            rows.append(f"<div><p>{html.escape(cap)}</p>{''.join(figs)}</div>")
    body = "".join(rows) or "<p class='nodata'>no restored images or meshes</p>"
    return f"<h3>Texture recovery and meshes</h3>{body}"


def _left_thumbnail(image: np.ndarray, marks: Sequence[AxisMark], width: int = THUMB_WIDTH) -> str:
    """The left image ``width`` px wide with each mark's axis drawn: a line between its end
    points, a dot at each, its text beside the first (green counted, orange flagged)."""
    import cv2

    rgb = image if image.ndim == 3 else np.repeat(image[:, :, None], 3, axis=2)
    k = width / image.shape[1]
    h = max(1, round(image.shape[0] * k))
    small = cv2.resize(np.ascontiguousarray(rgb[:, :, ::-1]), (width, h),
                       interpolation=cv2.INTER_AREA)  # fmt: skip
    for m in marks:
        c = (0, 140, 255) if m.flagged else (60, 220, 40)  # BGR
        a = (round(m.a_px[0] * k), round(m.a_px[1] * k))
        b = (round(m.b_px[0] * k), round(m.b_px[1] * k))
        cv2.line(small, a, b, c, 1, cv2.LINE_AA)
        for p in (a, b):
            cv2.circle(small, p, 2, c, -1, cv2.LINE_AA)
        top = min(a, b, key=lambda p: p[1])
        org = (max(0, min(top[0], width - 6 * len(m.text))), max(9, top[1] - 4))
        cv2.putText(small, m.text, org, cv2.FONT_HERSHEY_SIMPLEX, 0.33, (0, 0, 0), 2,
                    cv2.LINE_AA)  # fmt: skip
        cv2.putText(small, m.text, org, cv2.FONT_HERSHEY_SIMPLEX, 0.33, c, 1, cv2.LINE_AA)
    ok, png = cv2.imencode(".png", small)
    return base64.b64encode(png.tobytes()).decode("ascii") if ok else ""


def svg_length_plot(view: MeasurementView, width: int = 720, height: int = 260) -> str:
    """Each target's length over time as an inline ``<svg>``: per-frame values with their
    one-sigma bars (filled: counted; hollow: flagged), the target's estimate as a line over
    its frames and its 95 % interval as a band."""
    head = "<h3>Target length</h3>"
    pts = [p for p in view.points if math.isfinite(p.length_m)]
    if not pts:
        return head + "<p class='nodata'>no target measured</p>"
    ml, mr, mt, mb = 56, 12, 10, 30
    t = np.array([p.t_s for p in pts])
    ys = [p.length_m - p.sigma_m for p in pts] + [p.length_m + p.sigma_m for p in pts]
    ys += [v for e in view.estimates for v in (e.lo_m, e.hi_m) if math.isfinite(v)]
    t0, t1 = float(t.min()), float(t.max())
    t1 = t1 if t1 > t0 else t0 + 1.0
    y0, y1 = min(ys), max(ys)
    pad = 0.05 * (y1 - y0) if y1 > y0 else 0.05 * max(abs(y1), 1e-3)
    y0, y1 = max(0.0, y0 - pad), y1 + pad
    pw, ph = width - ml - mr, height - mt - mb

    def sx(v: float) -> float:
        return ml + (v - t0) / (t1 - t0) * pw

    def sy(v: float) -> float:
        return mt + ph - (min(max(v, y0), y1) - y0) / (y1 - y0) * ph

    parts = [
        f"<svg xmlns='http://www.w3.org/2000/svg' width='{width}' height='{height}' "
        "role='img' aria-label='Target length' class='length-plot'>",
        f"<rect x='{ml}' y='{mt}' width='{pw}' height='{ph}' fill='none' stroke='#999'/>",
    ]
    for frac in (0.0, 0.5, 1.0):
        yv, tv = y0 + frac * (y1 - y0), t0 + frac * (t1 - t0)
        parts.append(f"<text x='{ml - 4}' y='{sy(yv) + 4:.1f}' text-anchor='end'>{yv:.3f}</text>")
        parts.append(
            f"<text x='{sx(tv):.1f}' y='{height - 12}' text-anchor='middle'>{_fmt(tv)} s</text>"
        )
    parts.append(f"<text x='4' y='{mt + 10}'>m</text>")
    ids = sorted({p.target_id for p in pts} | {e.target_id for e in view.estimates})
    colour = {tid: _COLOURS[i % len(_COLOURS)] for i, tid in enumerate(ids)}
    for e in view.estimates:
        if not math.isfinite(e.value_m):
            continue
        c = colour[e.target_id]
        xa, xb = sx(e.first_s), max(sx(e.last_s), sx(e.first_s) + 2)
        ya, yb = sy(e.hi_m), sy(e.lo_m)
        parts.append(f"<rect class='ci' data-target='{e.target_id}' x='{xa:.1f}' y='{ya:.1f}' "
                     f"width='{xb - xa:.1f}' height='{max(yb - ya, 0.5):.1f}' fill='{c}' "
                     "fill-opacity='0.15' stroke='none'/>")  # fmt: skip
        ye = sy(e.value_m)
        parts.append(f"<line class='estimate' x1='{xa:.1f}' y1='{ye:.1f}' x2='{xb:.1f}' "
                     f"y2='{ye:.1f}' stroke='{c}' stroke-width='1.5'/>")  # fmt: skip
    for p in pts:
        c = colour[p.target_id]
        x = sx(p.t_s)
        ya, yb = sy(p.length_m + p.sigma_m), sy(p.length_m - p.sigma_m)
        parts.append(f"<line class='sigma' x1='{x:.1f}' y1='{ya:.1f}' x2='{x:.1f}' "
                     f"y2='{yb:.1f}' stroke='{c}'/>")  # fmt: skip
        fill = c if p.used else "white"
        parts.append(f"<circle class='{'used' if p.used else 'flagged'}' cx='{x:.1f}' "
                     f"cy='{sy(p.length_m):.1f}' r='2.5' fill='{fill}' stroke='{c}'/>")  # fmt: skip
    for i, tid in enumerate(ids[:6]):  # the legend's room: six names, then "..."
        lx = ml + 8 + 100 * i
        name = f"target {tid}" if i < 5 or len(ids) == 6 else f"... ({len(ids)} targets)"
        parts.append(f"<text x='{lx}' y='{mt + ph + 26}' fill='{colour[tid]}'>{name}</text>")
    parts.append("</svg>")
    legend = ("<p class='legend'>dots: per-frame length with its one-sigma bar (hollow: "
              "flagged, not counted); line and band: the target's estimate and its 95 % "
              "interval</p>")  # fmt: skip
    return head + "".join(parts) + legend


def _measurement_section(view: MeasurementView | None) -> str:
    head = "<h2>Target measurement</h2>"
    if view is None:
        return head + "<p class='nodata'>not measured</p>"
    if view.missing:
        return head + f"<p class='nodata'>not measured: {html.escape(view.missing)}</p>"
    notes = "".join(f"<li>{html.escape(n)}</li>" for n in view.notes)
    out = head + (f"<ul class='notes'>{notes}</ul>" if notes else "")
    out += svg_length_plot(view)
    # a candidate with every frame flagged (a piece of the mask on the background, a fish
    # only ever cut by the edge) has no value: named on one line, not given a row
    measured = [r for r in view.table if r.get("length (m)", "-") != "-"]
    others = [r for r in view.table if r.get("length (m)", "-") == "-"]
    if measured:
        cols = list(measured[0])
        th = "".join(f"<th>{html.escape(c)}</th>" for c in cols)
        body = "".join(
            "<tr>" + "".join(f"<td>{html.escape(r.get(c, ''))}</td>" for c in cols) + "</tr>"
            for r in measured
        )
        out += f"<table class='targets'><tr>{th}</tr>{body}</table>"
    elif not others:
        out += "<p class='nodata'>no target found in any frame</p>"
    else:
        out += "<p class='nodata'>no target with an unflagged frame</p>"
    if others:
        named = "; ".join(
            f"{r.get('target', '?')}: {r.get('frames flagged (why)', '')}" for r in others
        )
        out += (
            f"<p class='candidates'>{len(others)} other candidate"
            f"{'s' if len(others) != 1 else ''}, every frame flagged (target: frames, why): "
            f"{html.escape(named)}</p>"
        )
    return out


def _health_series(rec: Recording, t0: int) -> dict[str, Series]:
    fps: list[tuple[float, float]] = []
    rng: list[tuple[float, float]] = []
    val: list[tuple[float, float]] = []
    lat: dict[str, list[tuple[float, float]]] = {}

    def num(v: object) -> float:
        return float(v) if isinstance(v, int | float) and not isinstance(v, bool) else math.nan

    for t_ns, obj in rec.json(HEALTH):
        if not isinstance(obj, dict):
            continue
        t = (t_ns - t0) / 1e9
        fps.append((t, num(obj.get("fps"))))
        rng.append((t, num(obj.get("target_range_m"))))
        val.append((t, num(obj.get("valid_ratio"))))
        stages = obj.get("latency_ms")
        if isinstance(stages, dict):
            for stage, ms in stages.items():
                lat.setdefault(str(stage), []).append((t, num(ms)))

    def s(pairs: list[tuple[float, float]]) -> tuple[list[float], list[float]]:
        return [p[0] for p in pairs], [p[1] for p in pairs]

    return {
        "fps": {"/health fps": s(fps)},
        "latency": {k: s(v) for k, v in sorted(lat.items())},
        "range": {"target range": s(rng)},
        "valid": {"valid ratio": s(val)},
    }


def batch_section(rows: Sequence[dict[str, object]]) -> str:
    """The fleet job's summary as an HTML section (``rows``: edge.fleet.job summary rows)."""
    if not rows:
        return "<h2>Fleet reprocessing</h2><p class='nodata'>no recordings</p>"
    cols = list(rows[0])
    head = "".join(f"<th>{html.escape(c)}</th>" for c in cols)
    body = "".join(
        "<tr>" + "".join(f"<td>{html.escape(str(r.get(c, '')))}</td>" for c in cols) + "</tr>"
        for r in rows
    )
    frames = sum(int(str(r.get("frames", 0)) or 0) for r in rows)
    return (
        f"<h2>Fleet reprocessing</h2><p>{len(rows)} recordings, {frames} frames</p>"
        f"<table><tr>{head}</tr>{body}</table>"
    )


def _table(rows: Sequence[Mapping[str, object]]) -> str:
    cols = list(rows[0])
    head = "".join(f"<th>{html.escape(c)}</th>" for c in cols)
    body = "".join(
        "<tr>" + "".join(f"<td>{html.escape(str(r.get(c, '')))}</td>" for c in cols) + "</tr>"
        for r in rows
    )
    return f"<table><tr>{head}</tr>{body}</table>"


def measure_batch_section(rows: Sequence[Mapping[str, object]] | None) -> str:
    """The fleet's per-target measurement table (``batch --measure``; None: not asked)."""
    if rows is None:
        return ""
    head = "<h2>Target measurement</h2>"
    if not rows:
        return head + "<p class='nodata'>no target found in any recording</p>"
    return head + f"<p>{len(rows)} targets</p>" + _table(rows)


def write_batch_report(
    rows: Sequence[dict[str, object]],
    out_dir: Path | str,
    measured: Sequence[Mapping[str, object]] | None = None,
) -> Path:
    """Write ``<out_dir>/report.html`` with :func:`batch_section` (and
    :func:`measure_batch_section` of ``measured``); returns its path."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    page = f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>auv-edge batch report</title>
<style>
body{{font-family:sans-serif;margin:1.5em;max-width:960px}}
table{{border-collapse:collapse}} td,th{{border:1px solid #ccc;padding:2px 8px}}
.nodata{{color:#888}}
</style></head><body>
<h1>auv-edge batch</h1>
{batch_section(rows)}
{measure_batch_section(measured)}
</body></html>
"""
    path = out / "report.html"
    path.write_text(page, encoding="utf-8")
    return path


def write_report(
    recording: Recording,
    out_dir: Path | str,
    thumbnails: int = 8,
    *,
    mesh_thumbnail: MeshThumbnail | None = None,
    measurement: MeasurementView | None = None,
) -> Path:
    """Write ``<out_dir>/report.html`` (one file, no external resources) and return its path.
    ``mesh_thumbnail(frame)``: an RGB picture of the frame's mesh, or None (frames sampled as
    the disparity thumbnails are, decoded with their left, restored and points).
    ``measurement``: the target's measurement to draw (None: the section says "not
    measured")."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t0 = recording.start_ns
    stamps = np.array([m.log_time for _, _, m in recording.messages((LEFT_IMAGE,))], np.int64)
    t_frames = (stamps[1:] - t0) / 1e9
    dt = np.diff(stamps) / 1e9
    frame_rate = np.where(dt > 0, 1.0 / np.where(dt > 0, dt, 1.0), np.nan)
    hs = _health_series(recording, t0)
    fps_series: Series = {"from frame stamps": (t_frames.tolist(), frame_rate.tolist())}
    fps_series.update(hs["fps"])

    n_disp = recording.message_counts().get(DISPARITY, 0)
    pick = set(np.linspace(0, n_disp - 1, min(thumbnails, n_disp)).round().astype(int).tolist())
    thumbs: list[str] = []
    axes = measurement.axes if measurement is not None else {}
    left_of = measurement.left if measurement is not None else None
    for i, fr in enumerate(recording.frames(topics={DISPARITY, LEFT_IMAGE, STEREO_HINT})):
        if i in pick and fr.disparity is not None:
            cap = f"seq {fr.seq}, t = {(fr.stamp_ns - t0) / 1e9:.2f} s"
            figs = []
            if fr.left is not None:
                left = left_of(fr) if left_of is not None else fr.left
                marks = axes.get(fr.seq, [])
                what = "left, measured axis" if marks else "left"
                figs.append(_figure(what, cap, _left_thumbnail(left, marks)))
            figs.append(_figure("disparity", cap, _thumbnail(fr.disparity)))
            thumbs.append(f"<div class='frame'><p>{html.escape(cap)}</p>{''.join(figs)}</div>")

    counts = recording.message_counts()
    schemas = recording.schema_names()
    rows = "".join(
        f"<tr><td>{html.escape(t)}</td><td>{html.escape(schemas.get(t, ''))}</td><td>{n}</td></tr>"
        for t, n in sorted(counts.items())
    )
    files = "".join(f"<li>{html.escape(str(p))}</li>" for p in recording.paths)
    cfg = recording.config
    cfg_html = (
        f"<details><summary>run config</summary><pre>{html.escape(json.dumps(cfg, indent=1))}"
        "</pre></details>"
        if cfg is not None
        else "<p>no /run/config recorded</p>"
    )
    stopped = (
        f"<p class='warn'>read in stream mode, stopped early: {html.escape(recording.stopped)}</p>"
        if recording.stopped
        else ""
    )
    page = f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>auv-edge recording report</title>
<style>
body{{font-family:sans-serif;margin:1.5em;max-width:960px}} svg text{{font-size:11px}}
table{{border-collapse:collapse}} td,th{{border:1px solid #ccc;padding:2px 8px}}
figure{{display:inline-block;margin:4px}} figcaption{{font-size:11px}}
.nodata{{color:#888}} .warn{{color:#b00}} .frame p{{margin:2px 4px;font-size:12px}}
.legend{{font-size:11px;color:#555}}
</style></head><body>
<h1>auv-edge recording</h1>
<ul>{files}</ul>
<p>duration {recording.duration_s:.2f} s, {len(stamps)} frames</p>
{stopped}
<table><tr><th>topic</th><th>schema</th><th>messages</th></tr>{rows}</table>
{cfg_html}
{svg_plot("Frame rate", "Hz", fps_series)}
{svg_plot("Stage latency", "ms", hs["latency"])}
{svg_plot("Target range", "m", hs["range"])}
{svg_plot("Valid disparity ratio", "ratio", hs["valid"])}
{_measurement_section(measurement)}
<h3>Frames: left image and disparity</h3>
{"".join(thumbs) or "<p class='nodata'>no disparity recorded</p>"}
{_texture_section(recording, t0, thumbnails, mesh_thumbnail)}
</body></html>
"""
    path = out / "report.html"
    path.write_text(page, encoding="utf-8")
    return path
