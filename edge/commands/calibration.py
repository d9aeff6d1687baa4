"""``auv-edge sim boards`` and ``auv-edge calibrate``: depth-dependent underwater calibration.

    auv-edge sim boards -o DIR [--distances 0.5,0.6,0.7] [--port-mm 30] [--glass-mm 10]
                        [--water fresh|salt] [--poses 8] [--size 640x480] [--baseline-m 0.1]
    auv-edge calibrate DIR -o CALIB.toml [--report REPORT_DIR] [--min-pairs 4]

``sim boards`` renders stereo chessboard pairs through the flat-port model (projector off)
in the layout ``calibrate`` reads (edge.sim.boards: DIR/boards.json, DIR/d0.50/left_000.png,
right_000.png, ...). ``calibrate`` writes one TOML calibration set with a ``[[band]]`` per
distance folder (edge.geometry.calibration) and, with ``--report``, REPORT_DIR/report.html:
a self-contained page with inline SVG plots (reprojection error per band and per pair, and
the coverage of the board detections over the left image).
"""

from __future__ import annotations

import argparse
import html
import math
from pathlib import Path
from typing import TYPE_CHECKING

from edge.core.config import CameraConfig
from edge.core.errors import ConfigError

if TYPE_CHECKING:
    from edge.geometry.calibrate import CalibrationResult

_CAM = CameraConfig()  # the boards are rendered for the runtime's camera by default
_COLOURS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2")


def _distances(text: str) -> list[float]:
    try:
        vals = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected metres like 0.5,0.6,0.7, got {text!r}"
        ) from None
    if not vals or any(not (0.1 <= v <= 20) for v in vals) or len(set(vals)) != len(vals):
        raise argparse.ArgumentTypeError(f"distances must be distinct, in 0.1..20 m: {text!r}")
    return sorted(vals)


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT, got {text!r}") from None
    if not (64 <= w <= 4096 and 64 <= h <= 4096):
        raise argparse.ArgumentTypeError(f"size must be in 64..4096 px per side, got {text!r}")
    return w, h


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg,unused-ignore]
    """Add ``sim boards`` and ``calibrate`` to the ``auv-edge`` sub-parsers ``sub``.

    ``sim`` may already exist (another module's ``sim`` commands): ``boards`` joins it then.
    """
    sim = sub.choices.get("sim") if sub.choices else None
    if sim is None:
        sim = sub.add_parser("sim", help="synthetic data for tests and trying the tools")
        sim_sub = sim.add_subparsers(dest="sim_command", required=True, parser_class=type(sim))
    else:
        sim_sub = next(a for a in sim._actions if isinstance(a, argparse._SubParsersAction))
    b = sim_sub.add_parser("boards", help="render stereo chessboard pairs through a flat port")
    b.add_argument("-o", "--output", type=Path, required=True, help="output folder")
    b.add_argument("--distances", type=_distances, default=[0.5, 0.6, 0.7], help="metres")
    b.add_argument("--port-mm", type=float, default=30.0, help="centre to inner port face (mm)")
    b.add_argument("--glass-mm", type=float, default=10.0, help="port thickness (mm)")
    b.add_argument("--water", choices=("fresh", "salt"), default="fresh")
    b.add_argument("--poses", type=int, default=8, help="board poses per distance")
    b.add_argument("--size", type=_size, default=(_CAM.width, _CAM.height), help="WIDTHxHEIGHT")
    b.add_argument("--baseline-m", type=float, default=_CAM.sim.baseline_m,
                   help="camera baseline (m)")  # fmt: skip
    b.add_argument(
        "--board", choices=("chessboard", "charuco"), default="chessboard",
        help="9x6 inner corners, 30 mm squares (charuco: 22 mm DICT_4X4_50 markers)",
    )  # fmt: skip
    b.add_argument("--seed", type=int, default=0)
    b.add_argument("--rays", type=int, choices=(1, 2, 3, 4), default=4,
                   help="antialiasing: N x N rays per pixel")  # fmt: skip
    b.set_defaults(handler=cmd_sim_boards)

    c = sub.add_parser("calibrate", help="stereo calibration per distance band -> TOML")
    c.add_argument("folder", type=Path, help="boards.json + d<metres>/left_NNN, right_NNN")
    c.add_argument("-o", "--output", type=Path, required=True, help="calibration set (.toml)")
    c.add_argument("--report", type=Path, help="folder for report.html")
    c.add_argument("--min-pairs", type=int, default=4, help="fewest usable pairs per band")
    c.set_defaults(handler=cmd_calibrate)


def cmd_sim_boards(args: argparse.Namespace) -> int:
    """Render the board set; prints one line per distance."""
    from edge.geometry.refraction import WATER_PRESETS, FlatPort, FlatPortRig
    from edge.sim.boards import CharucoBoard, ChessBoard, write_board_set

    if not (0 <= args.port_mm <= 500 and 0 <= args.glass_mm <= 100):
        raise ConfigError("--port-mm/--glass-mm", "need 0..500 mm and 0..100 mm")
    if not 1 <= args.poses <= 200:
        raise ConfigError("--poses", f"must be in 1..200, got {args.poses}")
    if not 0.01 <= args.baseline_m <= 2:
        raise ConfigError("--baseline-m", f"must be in 0.01..2 m, got {args.baseline_m}")
    port = FlatPort(
        port_distance_m=args.port_mm / 1e3,
        thickness_m=args.glass_mm / 1e3,
        n_water=WATER_PRESETS[args.water],
    )
    w, h = args.size
    rig = FlatPortRig.parallel(w, h, baseline_m=args.baseline_m, port=port)
    # 9x6 inner corners, 30 mm: fits the view at >= 0.4 m (focal 0.625 W: same field at any size)
    board: ChessBoard = (
        CharucoBoard(9, 6, 0.03, 0.022, "DICT_4X4_50")
        if args.board == "charuco"
        else ChessBoard(9, 6, 0.03)
    )
    if min(args.distances) <= port.outer_z_m + 0.1:
        raise ConfigError("--distances", f"must exceed the port ({port.outer_z_m:.3f} m) by 0.1 m")
    try:
        write_board_set(
            args.output, rig, args.distances, board=board, poses=args.poses, seed=args.seed,
            ss=args.rays,
        )  # fmt: skip
    except ValueError as exc:
        raise ConfigError("--distances/--size", str(exc)) from exc
    print(
        f"{args.output}: {args.poses} stereo pairs at each of "
        f"{', '.join(f'{d:.2f}' for d in args.distances)} m, {w}x{h}, {board.describe()}, "
        f"port {args.port_mm:g} mm + {args.glass_mm:g} mm glass, {args.water} water"
    )
    return 0


def cmd_calibrate(args: argparse.Namespace) -> int:
    """Calibrate every band, write the TOML (and the report); prints one line per band."""
    from edge.geometry.calibrate import calibrate_folder
    from edge.geometry.calibration import write_calibration

    if args.min_pairs < 3:
        raise ConfigError("--min-pairs", f"must be >= 3, got {args.min_pairs}")
    result = calibrate_folder(args.folder, min_pairs=args.min_pairs, progress=print)
    write_calibration(args.output, result.calibration)
    print(f"wrote {args.output} ({len(result.bands)} bands)")
    if args.report:
        args.report.mkdir(parents=True, exist_ok=True)
        page = args.report / "report.html"
        page.write_text(render_report(result), encoding="utf-8")
        print(f"wrote {page}")
    return 0


# ------------------------------------------------------------------ report (inline SVG)


def _svg_errors(result: CalibrationResult) -> str:
    """Bars: each band's stereo RMS error; dots: each pair's error."""
    bands = result.bands
    top = max(
        max(float(b.per_view_error_px.max(initial=0)), b.band.reprojection_error_px) for b in bands
    )
    top = max(top * 1.15, 1e-3)
    w, h, left, bottom = 520, 260, 50, 40
    bw = (w - left - 20) / len(bands)
    parts = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" font-size="11">']
    y0 = h - bottom

    def y(v: float) -> float:
        return y0 - (h - bottom - 15) * v / top

    for k in range(5):
        v = top * k / 4
        parts.append(
            f'<line x1="{left}" x2="{w - 10}" y1="{y(v):.1f}" y2="{y(v):.1f}" stroke="#ddd"/>'
        )
        parts.append(f'<text x="{left - 5}" y="{y(v) + 4:.1f}" text-anchor="end">{v:.3f}</text>')
    for i, b in enumerate(bands):
        x = left + i * bw + bw * 0.2
        e = b.band.reprojection_error_px
        col = _COLOURS[i % len(_COLOURS)]
        parts.append(f'<rect x="{x:.1f}" y="{y(e):.1f}" width="{bw * 0.6:.1f}" '
                     f'height="{y0 - y(e):.1f}" fill="{col}" opacity="0.6"/>')  # fmt: skip
        for j, pv in enumerate(b.per_view_error_px):
            px = x + bw * 0.6 * (j + 0.5) / len(b.per_view_error_px)
            parts.append(f'<circle cx="{px:.1f}" cy="{y(float(pv)):.1f}" r="2.5" fill="#000"/>')
        parts.append(f'<text x="{x + bw * 0.3:.1f}" y="{y0 + 15}" text-anchor="middle">'
                     f'{html.escape(b.name)}</text>')  # fmt: skip
    parts.append(f'<text x="{left}" y="{h - 5}">RMS reprojection error (px): bar = band '
                 '(stereoCalibrate), dots = pairs</text>')  # fmt: skip
    parts.append("</svg>")
    return "\n".join(parts)


def _svg_coverage(result: CalibrationResult) -> str:
    """Detected corners of every used left image over the image frame, one colour a band."""
    import numpy as np

    iw, ih = result.calibration.image_size
    scale = 480 / max(iw, ih)
    w, h = iw * scale, ih * scale
    parts = [
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{w + 140:.0f}" height="{h + 10:.0f}" '
        'font-size="11">',
        f'<rect x="0.5" y="0.5" width="{w:.1f}" height="{h:.1f}" fill="#fafafa" stroke="#333"/>',
    ]
    for i, b in enumerate(result.bands):
        col = _COLOURS[i % len(_COLOURS)]
        pts = b.corners_left.reshape(-1, 2)
        pts = pts[np.isfinite(pts).all(axis=1)]  # ChArUco: corners not seen are NaN
        step = max(1, math.ceil(len(pts) / 1500))  # keep the page small
        for x, yy in pts[::step]:
            parts.append(
                f'<circle cx="{x * scale:.1f}" cy="{yy * scale:.1f}" r="1.2" fill="{col}"/>'
            )
        parts.append(
            f'<rect x="{w + 12:.0f}" y="{12 + 18 * i}" width="10" height="10" fill="{col}"/>'
        )
        parts.append(f'<text x="{w + 28:.0f}" y="{21 + 18 * i}">{html.escape(b.name)} '
                     f'({len(b.used)} pairs)</text>')  # fmt: skip
    parts.append("</svg>")
    return "\n".join(parts)


def render_report(result: CalibrationResult) -> str:
    """Self-contained HTML page (no external files or scripts) of a CalibrationResult."""
    rows = []
    for b in result.bands:
        k = b.band.K1
        rows.append(
            f"<tr><td>{html.escape(b.name)}</td><td>{b.band.min_depth_m:.3f} – "
            f"{b.band.max_depth_m:.3f}</td><td>{len(b.used)} / {b.n_pairs}</td>"
            f"<td>{b.band.reprojection_error_px:.4f}</td><td>{k[0, 0]:.2f}</td>"
            f"<td>{b.band.baseline_m * 1e3:.2f}</td></tr>"
        )
    iw, ih = result.calibration.image_size
    return f"""<!DOCTYPE html>
<html><head><meta charset="utf-8"><title>auv-edge calibration report</title>
<style>body{{font-family:sans-serif;margin:2em}} table{{border-collapse:collapse}}
td,th{{border:1px solid #bbb;padding:3px 8px;text-align:right}}</style></head><body>
<h1>Calibration report</h1>
<p>{html.escape(result.calibration.board)}; images {iw}x{ih} px;
{len(result.bands)} distance bands (nearest-distance rule).</p>
<table><tr><th>band</th><th>depth range (m)</th><th>pairs used</th>
<th>reprojection error (px)</th><th>f<sub>x</sub> left (px)</th><th>baseline (mm)</th></tr>
{"".join(rows)}</table>
<h2>Reprojection error per band</h2>
{_svg_errors(result)}
<h2>Coverage of the board detections (left image)</h2>
{_svg_coverage(result)}
</body></html>
"""
