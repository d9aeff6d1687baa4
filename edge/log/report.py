"""``write_report``: one self-contained HTML page about a recording (inline SVG, base64 PNG).

Plots over time (seconds from the first message): frame rate (from frame stamps, and the
``fps`` field of /health when present), latency per stage (``latency_ms`` of /health), target
range (``target_range_m``) and valid disparity ratio (``valid_ratio``), then a strip of
disparity thumbnails. A field absent from every /health message is shown as "no data".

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
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from edge.log.reader import Recording
from edge.log.records import RecordedFrame
from edge.log.schemas import DISPARITY, HEALTH, LEFT_IMAGE, LEFT_RESTORED, POINTS

MeshThumbnail = Callable[[RecordedFrame], "np.ndarray | None"]

_COLOURS = ("#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2")
Series = dict[str, tuple[Sequence[float], Sequence[float]]]


def _fmt(v: float) -> str:
    return f"{v:.3g}"


def svg_plot(title: str, unit: str, series: Series, width: int = 720, height: int = 220) -> str:
    """A line plot as an inline ``<svg>``: ``series`` maps a name to (t_s, values)."""
    pts = {k: (np.asarray(t, float), np.asarray(y, float)) for k, (t, y) in series.items()}
    pts = {k: (t[np.isfinite(y)], y[np.isfinite(y)]) for k, (t, y) in pts.items()}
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
    for i, (name, (t, y)) in enumerate(pts.items()):
        c = _COLOURS[i % len(_COLOURS)]
        xy = " ".join(f"{a:.1f},{b:.1f}" for a, b in zip(sx(t), sy(y), strict=True))
        parts.append(f"<polyline fill='none' stroke='{c}' stroke-width='1.5' points='{xy}'/>")
        lx = ml + 8 + 110 * i
        parts.append(f"<text x='{lx}' y='{mt + ph + 26}' fill='{c}'>{html.escape(name)}</text>")
    parts.append("</svg>")
    return head + "".join(parts)


def _thumbnail(disp: np.ndarray, width: int = 200) -> str:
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


def write_batch_report(rows: Sequence[dict[str, object]], out_dir: Path | str) -> Path:
    """Write ``<out_dir>/report.html`` with :func:`batch_section`; returns its path."""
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
) -> Path:
    """Write ``<out_dir>/report.html`` (one file, no external resources) and return its path.
    ``mesh_thumbnail(frame)``: an RGB picture of the frame's mesh, or None (frames sampled as
    the disparity thumbnails are, decoded with their left, restored and points)."""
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
    for i, fr in enumerate(recording.frames(topics={DISPARITY})):
        if i in pick and fr.disparity is not None:
            b64 = _thumbnail(fr.disparity)
            cap = f"seq {fr.seq}, t = {(fr.stamp_ns - t0) / 1e9:.2f} s"
            thumbs.append(
                f"<figure><img alt='disparity {html.escape(cap)}' "
                f"src='data:image/png;base64,{b64}'/><figcaption>{html.escape(cap)}</figcaption>"
                "</figure>"
            )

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
.nodata{{color:#888}} .warn{{color:#b00}}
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
<h3>Disparity</h3>
{"".join(thumbs) or "<p class='nodata'>no disparity recorded</p>"}
{_texture_section(recording, t0, thumbnails, mesh_thumbnail)}
</body></html>
"""
    path = out / "report.html"
    path.write_text(page, encoding="utf-8")
    return path
