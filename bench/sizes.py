"""Known sizes beyond the plain rig (issue 28 item 4): through the flat port, the calibration
boards, and real pairs with ground truth.

    .venv/bin/python -m bench.sizes flatport [--distances 0.5 1.0 1.5 2.0] [--poses 8]
        [--places 3] [--cache DIR] [--json OUT]
    .venv/bin/python -m bench.sizes gt [--scenes middlebury2014/Adirondack ...] [--json OUT]

``flatport``: the flat-port rig of ``auv-edge sim boards`` (edge.geometry.refraction: two
parallel pinholes 640x480, f = 400 px in air, baseline 0.10 m, each behind a 30 mm + 10 mm
acrylic port in fresh water). Calibrated as the vehicle is: one band per distance
(``--distances``), each from ``--poses`` chessboard pairs rendered at that distance
(edge.sim.boards, 9x6 inner corners, squares 0.05 x the distance so the board fills the
same share of the view at every distance; 2x2 rays per pixel), by
edge.geometry.calibrate (the ``auv-edge calibrate`` code), the bands joined by the
nearest-distance rule. At each distance two targets are rendered through the port
(edge.sim.flatport_scene, 2x2 rays, 1 grey level of noise):

* a fish: an ellipsoid of semi-axes (0.225, 0.05, 0.05) x the distance (0.45 of the distance
  long: 0.42 of the view's width) in front of a textured wall at 1.6 x the distance, its
  tip at the distance, at three places in the view (the centre, and right of it above and
  below: refraction grows off the axis); true length: the visible tips, 2 a sqrt(1 - (c / Z)^2)
  (Z the centre's depth; within 0.1 % of 2 a);
* the calibration board itself, turned 20 degrees about the vertical and 10 about the
  horizontal, its nearest corner at the distance; measured: its middle row of squares (10
  squares, 0.5 x the distance long; a row, not the whole board: the extent along an axis of
  a rectangle picks up its corners as soon as the axis is a few degrees off its side).

Each pair is rectified with a calibration, matched with the default config's stereo over the
whole frame (``stereo.segment = false``, as bench.measure "whole"), and measured with the
default ``[measure]`` (edge.measure.frame) with the rectified camera of that calibration
(P1's focal length and centre, |T|, its reprojection RMS as sigma_cal). The fish's seed is
its true silhouette (the rays that hit it; the silhouette measured is the disparity's, as
always); the board's mask is the row's true outline, measured as it is (``refine`` off). Each
target is measured with the band its distance selects ("bands") and with each band's
calibration alone at every distance ("single@D": no depth bands, one calibration made at
D). Renders and calibrations are cached under ``--cache``.

``gt``: real pairs with GT (Middlebury 2014 quarter size; calib.txt gives f, baseline,
doffs): the object is the fixed rule of edge.eval.sizes (the largest region where the GT
disparity is continuous, not touching the border, 1-25 % of the frame, in front of the
median), measured with the same mask from the GT and from the default stereo (whole frame),
by edge.eval.sizes.measure_pair. Reported: both lengths, their difference, and that
difference in the stated sigma of ours (and whether the 95 % interval, +- 1.96 sigma,
holds the GT's length).
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import math
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from bench._common import DATA_DIR, machine, md_table
from edge.core.config import Config
from edge.geometry.calibrate import calibrate_folder
from edge.geometry.calibration import Band, CalibrationSet, band_edges
from edge.geometry.rectify import BandRectifier, band_maps
from edge.geometry.refraction import FlatPort, FlatPortRig
from edge.measure.frame import FrameMeasurement, MeasureCamera, measure_frame

SIZE = (480, 640)  # (H, W)
FOCAL_AIR_PX = 400.0
BASELINE_M = 0.10
PORT = FlatPort(port_distance_m=0.03, thickness_m=0.01)
FISH_SEMI = (0.225, 0.05, 0.05)  # x the distance
FISH_PLACES = ((0.0, 0.0), (0.3, -0.35), (0.3, 0.35))  # fractions of the half view (right
# of the centre: further left the right view misses the fish at 0.5 m, x - d < 0)
WALL = 1.6  # the wall behind the fish at this x the distance
BOARD_SQUARE = 0.05  # x the distance
BOARD_POSE_DEG = (10.0, 20.0, 0.0)  # about x, y, z
CACHE_VERSION = 2  # bump when a render changes


def flatport_rig() -> FlatPortRig:
    h, w = SIZE
    return FlatPortRig.parallel(w, h, focal_px=FOCAL_AIR_PX, baseline_m=BASELINE_M, port=PORT)


def _board(distance_m: float):  # -> edge.sim.boards.ChessBoard
    from edge.sim.boards import ChessBoard

    return ChessBoard(9, 6, round(BOARD_SQUARE * distance_m, 6))


def calibrate_bands(
    rig: FlatPortRig, distances: list[float], poses: int, cache: Path
) -> tuple[CalibrationSet, list[str]]:
    """One band per distance from its own board set (cached), joined by band_edges."""
    from edge.sim.boards import write_board_set

    bands: list[Band] = []
    notes = []
    for dist, (lo, hi) in zip(distances, band_edges(distances), strict=True):
        key = json.dumps([CACHE_VERSION, SIZE, FOCAL_AIR_PX, BASELINE_M, PORT.port_distance_m,
                          PORT.thickness_m, poses, dist])  # fmt: skip
        folder = cache / ("fpboards-" + hashlib.sha1(key.encode()).hexdigest()[:12])
        if not (folder / "boards.json").is_file():
            tmp = folder.with_name(folder.name + ".partial")
            write_board_set(tmp, rig, [dist], board=_board(dist), poses=poses, seed=7, ss=2)
            tmp.rename(folder)
        res = calibrate_folder(folder)
        (br,) = res.bands
        bands.append(dataclasses.replace(br.band, min_depth_m=lo, max_depth_m=hi))
        notes.append(
            f"d{dist:.2f}: {br.band.n_pairs}/{br.n_pairs} pairs, reprojection "
            f"{br.band.reprojection_error_px:.3f} px, f {br.band.rectified_focal_px:.1f} px, "
            f"|T| {br.band.baseline_m:.4f} m"
        )
    return CalibrationSet((SIZE[1], SIZE[0]), tuple(bands)), notes


def _render(cache: Path, name: str, fn) -> tuple[np.ndarray, np.ndarray]:  # type: ignore[no-untyped-def]
    path = cache / f"{name}.npz"
    if path.is_file():
        z = np.load(path)
        return z["left"], z["right"]
    left, right = fn()
    np.savez_compressed(path, left=left, right=right)
    return left, right


def fish_scene(rig: FlatPortRig, distance_m: float, place: tuple[float, float]):  # type: ignore[no-untyped-def]
    """(scene with the wall, the fish alone, true length m)."""
    from edge.sim.flatport_scene import Ellipsoid, Plane, Scene

    a, b, c = (s * distance_m for s in FISH_SEMI)
    half = np.array([rig.width / rig.left.fx, rig.height / rig.left.fy]) / 2 / PORT.n_water
    xy = np.array(place) * half * distance_m + [rig.baseline_m / 2, 0.0]
    fish = Ellipsoid(np.array([xy[0], xy[1], distance_m + c]), np.array([a, b, c]))
    wall = Plane(np.eye(3), np.array([0.0, 0.0, WALL * distance_m]), 20.0)
    texel = 0.003 * distance_m
    true = 2 * a * math.sqrt(1.0 - (c / (distance_m + c)) ** 2)
    return Scene((fish, wall), texel_m=texel, seed=3), Scene((fish,), texel_m=texel), true


def _rectified_hits(rig: FlatPortRig, band: Band, hit_fn) -> np.ndarray:  # type: ignore[no-untyped-def]
    """bool (H, W): the rectified left pixels whose ray hits (hit_fn(o, d) -> bool (N,))."""
    h, w = SIZE
    (lx, ly), _ = band_maps(band, (w, h), fixed_point=False)
    raw = np.stack([lx, ly], -1).reshape(-1, 2).astype(np.float64)
    o, d = rig.left.backproject(raw)
    inside = (raw[:, 0] >= 0) & (raw[:, 0] <= w - 1) & (raw[:, 1] >= 0) & (raw[:, 1] <= h - 1)
    return (hit_fn(o, d) & inside).reshape(h, w)


def ideal_disparity(rig: FlatPortRig, band: Band, points_fn) -> np.ndarray:  # type: ignore[no-untyped-def]
    """float32 (H, W): the exact disparity of every rectified left pixel through ``band``'s
    rectification (the true point it sees, projected through the port into the right raw
    image, rectified by the band: no matching error, the calibration's alone); NaN where
    the ray hits nothing or the right view misses the point."""
    import cv2

    h, w = SIZE
    (lx, ly), _ = band_maps(band, (w, h), fixed_point=False)
    raw = np.stack([lx, ly], -1).reshape(-1, 2).astype(np.float64)
    o, d = rig.left.backproject(raw)
    pts = points_fn(o, d)
    out = np.full(h * w, np.nan, np.float32)
    ok = np.isfinite(pts[:, 2])
    q = rig.right.project(pts[ok])
    rr = cv2.undistortPoints(q.reshape(-1, 1, 2), band.K2, band.D2, R=band.R2, P=band.P2)
    xs = np.tile(np.arange(w, dtype=np.float64), h)[ok]
    inside = (q[:, 0] >= 0) & (q[:, 0] <= w - 1) & (q[:, 1] >= 0) & (q[:, 1] <= h - 1)
    disp = np.where(inside, xs - rr.reshape(-1, 2)[:, 0], np.nan)
    out[ok] = disp
    return out.reshape(h, w)


def _camera(band: Band) -> MeasureCamera:
    p = band.P1
    return MeasureCamera(float(p[0, 0]), float(p[0, 2]), float(p[1, 2]), band.baseline_m,
                         band.reprojection_error_px)  # fmt: skip


def _matched(pipe, rect: BandRectifier, band_i: int, imgs) -> np.ndarray:  # type: ignore[no-untyped-def]
    """The default stereo's disparity of the pair rectified by band ``band_i``."""
    left, right = imgs
    rl, rr = np.empty_like(left), np.empty_like(right)
    rect.rectify(left, right, band_i, rl, rr)
    pipe.reset_feedback()
    return pipe.process(rl, rr)


def _summary(m: FrameMeasurement | None, true: float) -> dict[str, Any] | None:
    if m is None:
        return None
    return {"length_m": m.length_m, "sigma_m": m.sigma_length_m,
            "err_pct": 100 * (m.length_m / true - 1), "flags": list(m.flags),
            "range_m": m.range_m}  # fmt: skip


def run_flatport(args: argparse.Namespace) -> dict[str, Any]:
    from edge.runtime.compose import build_pipeline
    from edge.sim.boards import _rot, render_board
    from edge.sim.flatport_scene import render_pair

    t0 = time.perf_counter()
    cache = args.cache
    cache.mkdir(parents=True, exist_ok=True)
    rig = flatport_rig()
    cal, notes = calibrate_bands(rig, list(args.distances), args.poses, cache)
    for n in notes:
        print(n, file=sys.stderr, flush=True)
    cfg = Config()
    pipe = build_pipeline(dataclasses.replace(cfg.stereo, segment=False), SIZE)
    singles = {f"single@{b.distance_m:.2f}": i for i, b in enumerate(cal.bands)}
    rect = BandRectifier(cal)
    rows: list[dict[str, Any]] = []
    no_refine = dataclasses.replace(cfg.measure, refine=False)
    for dist in args.distances:
        band_i = cal.band_for_depth(dist)
        targets = []
        for k, place in enumerate(FISH_PLACES[: args.places]):
            scene, fish_only, true = fish_scene(rig, dist, place)
            imgs = _render(cache, f"fish-v{CACHE_VERSION}-{dist:.2f}-{k}",
                           lambda s=scene, k=k: render_pair(rig, s, ss=2, seed=k))  # fmt: skip
            targets.append(("fish", k, imgs, true,
                            lambda o, d, f=fish_only: np.isfinite(f.points(o, d)[:, 2]),
                            cfg.measure, scene.points))  # fmt: skip
        board = _board(dist)
        R = _rot(*np.deg2rad(BOARD_POSE_DEG))
        t = np.array([rig.baseline_m / 2, 0.0, dist]) - R @ board.centre_m
        t[2] += dist - float((board.outline() @ R.T + t)[:, 2].min())  # nearest corner at dist
        sq = board.square_m
        row_v = (board.rows // 2 - 1) * sq  # the middle row of squares: v in [row_v, + sq]

        def board_pair(board=board, R=R, t=t) -> tuple[np.ndarray, np.ndarray]:  # type: ignore[no-untyped-def]
            rng = np.random.default_rng(11)
            out = []
            for cam in (rig.left, rig.right):
                img = render_board(cam, (rig.width, rig.height), board, R, t, ss=2) * 255.0
                out.append(np.clip(np.rint(img + rng.normal(0, 1.0, img.shape)), 0, 255)
                           .astype(np.uint8))  # fmt: skip
            return out[0], out[1]

        def board_hit(
            o: np.ndarray, d: np.ndarray, board=board, R=R, t=t, sq=sq, row_v=row_v
        ) -> np.ndarray:  # type: ignore[no-untyped-def]
            n = R[:, 2]
            den = d @ n
            s = ((t - o) @ n) / np.where(np.abs(den) > 1e-12, den, 1e-12)
            x = o + s[:, None] * d - t
            uv = np.stack([x @ R[:, 0], x @ R[:, 1]], 1)
            on = (uv[:, 0] >= -sq) & (uv[:, 0] <= board.cols * sq)
            on &= (uv[:, 1] >= row_v) & (uv[:, 1] <= row_v + sq)
            return (s > 0) & on

        def board_points(o: np.ndarray, d: np.ndarray, board=board, R=R, t=t) -> np.ndarray:  # type: ignore[no-untyped-def]
            n = R[:, 2]
            den = d @ n
            s = ((t - o) @ n) / np.where(np.abs(den) > 1e-12, den, 1e-12)
            x = o + s[:, None] * d
            uv = np.stack([(x - t) @ R[:, 0], (x - t) @ R[:, 1]], 1)
            return np.where(((s > 0) & np.isfinite(board.value(uv)))[:, None], x, np.nan)

        true_w = (board.cols + 1) * sq  # the row: cols + 1 squares
        imgs = _render(cache, f"board-v{CACHE_VERSION}-{dist:.2f}", board_pair)
        targets.append(("board", 0, imgs, true_w, board_hit, no_refine, board_points))
        for kind, k, imgs, true, hit, mcfg, points in targets:
            row: dict[str, Any] = {"distance_m": dist, "target": kind, "place": k, "true_m": true,
                                   "band": f"{cal.bands[band_i].distance_m:.2f}"}  # fmt: skip
            for name, bi in [("bands", band_i), *singles.items()]:
                band = cal.bands[bi]
                seed = _rectified_hits(rig, band, hit).astype(np.uint8)
                cam = _camera(band)
                found = measure_frame(_matched(pipe, rect, bi, imgs), seed, cam, mcfg)
                row[name] = _summary(found[0] if found else None, true)
                ideal = measure_frame(ideal_disparity(rig, band, points), seed, cam, mcfg)
                row[name + ":ideal"] = _summary(ideal[0] if ideal else None, true)
            rows.append(row)
            b = row["bands"]
            print(f"{dist:.2f} m {kind} {k}: true {true:.4f} m, bands "
                  + ("none" if b is None else f"{b['length_m']:.4f} ({b['err_pct']:+.2f} %) "
                     f"{b['flags']}")
                  + ", " + ", ".join(f"{n} " + ("none" if row[n] is None else
                                              f"{row[n]['err_pct']:+.2f}") for n in singles),
                  file=sys.stderr, flush=True)  # fmt: skip
    return {
        "bench": "sizes.flatport", "distances_m": list(args.distances), "poses": args.poses,
        "calibration": notes, "singles": list(singles), "rows": rows,
        "total_s": time.perf_counter() - t0, "machine": machine(),
    }  # fmt: skip


def render_flatport(doc: dict[str, Any]) -> str:
    names = ["bands", *doc["singles"]]

    def cell(r: dict[str, Any], n: str) -> str:
        out = []
        for v in (r[n], r.get(n + ":ideal")):
            if v is None:
                out.append("none")
                continue
            fl = f" ({', '.join(v['flags'])})" if v["flags"] else ""
            out.append(f"{v['err_pct']:+.2f}{fl}")
        return " / ".join(out)

    body = []
    for r in doc["rows"]:
        b = r["bands"]
        ci = "–" if b is None else f"{1.96 * 100 * b['sigma_m'] / r['true_m']:.2f}"
        body.append([f"{r['distance_m']:.2f}", f"{r['target']} {r['place']}",
                     f"{r['true_m']:.4f}", r["band"], ci,
                     *(cell(r, n) for n in names)])  # fmt: skip
    head = ["distance m", "target", "true length m", "band", "bands: 95 % +- %"]
    head += [f"{n}: error % matched / ideal" for n in names]
    return md_table(head, body, "llrlr" + "r" * len(names))


def run_gt(args: argparse.Namespace) -> dict[str, Any]:
    from edge.eval.datasets import load_scene
    from edge.eval.sizes import measure_pair, object_mask, read_middlebury_calib
    from edge.runtime.compose import build_pipeline

    cfg = Config()
    rows = []
    for name in args.scenes:
        path = args.data_dir / name
        sc = load_scene(path)
        cal = read_middlebury_calib(path / "calib.txt")
        mask = object_mask(sc.gt)
        if mask is None:
            rows.append({"scene": name, "object": None})
            continue
        pipe = build_pipeline(dataclasses.replace(cfg.stereo, segment=False), sc.gt.shape)
        left, right = (np.ascontiguousarray(x[..., ::-1]) if x.ndim == 3 else x
                       for x in (sc.left, sc.right))  # fmt: skip
        ours = pipe.process(left, right).copy()
        g, o = measure_pair(sc.gt, ours, mask, cal)
        on = (mask > 0) & np.isfinite(sc.gt)
        valid = on & np.isfinite(ours)
        e = ours[valid] - sc.gt[valid]
        ys, xs = np.nonzero(mask)
        row: dict[str, Any] = {
            "scene": name,
            "object_share": float(mask.mean()),
            "box": [int(xs.min()), int(ys.min()), int(xs.max()), int(ys.max())],
            "valid_share": float(valid.sum() / max(on.sum(), 1)),
            "disp_err_median_px": float(np.median(e)),
            "disp_err_sigma_px": float(1.4826 * np.median(np.abs(e - np.median(e)))),
        }
        for tag, m in (("gt", g), ("ours", o)):
            row[tag] = None if m is None else {
                "length_m": m.length_m, "sigma_m": m.sigma_length_m, "range_m": m.range_m,
                "oblique_deg": m.oblique_deg, "flags": list(m.flags),
            }  # fmt: skip
        rows.append(row)
        print(name, json.dumps(row), file=sys.stderr, flush=True)
    return {"bench": "sizes.gt", "rows": rows, "machine": machine()}


def render_gt(doc: dict[str, Any]) -> str:
    body = []
    for r in doc["rows"]:
        g, o = r.get("gt"), r.get("ours")
        if g is None or o is None:
            what = "no object" if "object_share" not in r else "not measured"
            body.append([r["scene"], what, *["–"] * 8])
            continue
        diff = o["length_m"] - g["length_m"]
        body.append([
            r["scene"], f"{100 * r['object_share']:.1f}", f"{g['range_m']:.2f}",
            f"{g['length_m']:.4f}", f"{o['length_m']:.4f} +- {1.96 * o['sigma_m']:.4f}",
            f"{100 * diff / g['length_m']:+.2f}", f"{diff / o['sigma_m']:+.1f}",
            "yes" if abs(diff) <= 1.96 * o["sigma_m"] else "no",
            f"{g['oblique_deg']:.0f} / {o['oblique_deg']:.0f}",
            f"{r['disp_err_sigma_px']:.2f} ({100 * r['valid_share']:.0f} %)",
        ])  # fmt: skip
    head = ["scene", "object % of frame", "range m", "GT length m", "ours m (95 %)",
            "ours - GT %", "in sigmas", "95 % holds GT", "axis oblique deg GT / ours",
            "disp sigma px (valid)"]  # fmt: skip
    return md_table(head, body, "lrrrrrrlrr")


GT_SCENES = ("middlebury2014/Adirondack", "middlebury2014/Playtable", "middlebury2014/Shelves")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    sub = ap.add_subparsers(dest="what", required=True)
    fp = sub.add_parser("flatport")
    fp.add_argument("--distances", type=float, nargs="+", default=[0.5, 1.0, 1.5, 2.0])
    fp.add_argument("--poses", type=int, default=8)
    fp.add_argument("--places", type=int, choices=(1, 2, 3), default=3, help="fish per distance")
    fp.add_argument("--cache", type=Path, default=Path(tempfile.gettempdir()) / "auv-edge-sizes")
    fp.add_argument("--json", type=Path)
    gt = sub.add_parser("gt")
    gt.add_argument("--data-dir", type=Path, default=DATA_DIR)
    gt.add_argument("--scenes", nargs="+", default=list(GT_SCENES))
    gt.add_argument("--json", type=Path)
    a = ap.parse_args(argv)
    if a.what == "flatport":
        doc = run_flatport(a)
        print(render_flatport(doc))
    else:
        doc = run_gt(a)
        print(render_gt(doc))
    if a.json:
        a.json.write_text(json.dumps(doc, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
