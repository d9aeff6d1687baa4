"""Depth-dependent vs single calibration behind a flat port: 3-D RMSE of reconstructions.

The rig (edge.geometry.refraction): two parallel pinholes (default 1280x960, f = 800 px in
air: 77 degrees horizontal field in air, ~57 in water), baseline 0.10 m, each behind a flat
acrylic port (default 100 mm from the centre of projection -- cameras set back in a housing
or outside a tank wall, as in the paper's evaluation rig -- 10 mm thick), fresh water.

1. Boards: an 8x6 chessboard (15 mm squares: a small board spans little depth when tilted and
   reaches further into the image corners) at 0.50, 0.60, 0.70 m, ``--poses`` poses each
   (edge.sim.boards.sample_poses: tilted 24..40 degrees about x and y, centres stratified
   over the corners, edges and centre of the field), rendered through the port with 3x3 rays
   per pixel and 1 grey level of noise, detected and calibrated by edge.geometry.calibrate
   (radial k1, k2; no tangential terms, k3 fixed: calibrate.DEFAULT_FLAGS).
   Renders are cached (``--cache``, keyed by every rendering parameter).
   * bands: one calibration per distance (the paper's depth-dependent method), the band
     picked per scene by BandSelector fed the target's median depth;
   * single@D: the calibration made at distance D alone, used at every distance;
   * pooled: one calibration from all boards of all distances.
2. Scenes: five fish-like ellipsoids (edge.sim.flatport_scene.targets_scene: 0.17 x 0.09 x
   0.08 m, textured with the project's random-dot pattern) across the field (centre and four
   quadrants), their fronts at each test distance, rendered through the same port (``--rays``
   x ``--rays`` rays per pixel, 1 grey level of noise); exact 3-D points known per ray.
3. Each calibration rectifies (BandRectifier, fixed-point maps). Disparities:
   * matched: StereoMatcher (census + SGM, default params, one disparity range for every
     scene and calibration, from the rig's depth range), invalid pixels dropped;
   * ideal: the exact right-image position of the true point, through the calibration's
     own rectification (undistortPoints) -- calibration error alone, no matching error.
   Points: cv2 Q reprojection, rotated back by R1^T into the calibrated left camera frame.
4. Frame. A central calibration puts its camera centre where the paraxial rays meet, not at
   the physical centre (~(n_water - 1) x port distance behind it), so each calibration's frame
   is registered to the rig frame once, by the rigid transform that maps its own estimated
   board corners (stereoCalibrate's poses) onto the true ones (Kabsch over all corners of the
   boards it used) -- as a hand-eye step would; never per scene. RMSE = sqrt(mean |X -
   X_true|^2) over target pixels at least 3 px inside the silhouettes, in mm.

Headline: bands vs the best single-distance calibration (single@0.60 here: the middle of the
working range, the least flattering single baseline), RMS over all scenes 0.50 .. 0.70 m.

    .venv/bin/python -m bench.calibration [--port-mm 100] [--json bench/results/calibration.json]

``--cal-distances 0.50,0.55,0.60,0.65,0.70`` calibrates denser bands (boards at the extra
distances are a second render, seed + 1); the baselines (single@0.50/0.60/0.70, pooled over
the boards at 0.50/0.60/0.70) stay the same calibrations, and a band outside those distances
is evaluated only on the scenes the selector gives it.
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from bench._common import machine, md_table
from edge.core.config import StereoConfig
from edge.geometry.calibrate import DEFAULT_FLAGS, BandResult, calibrate_folder
from edge.geometry.calibration import Band, CalibrationSet
from edge.geometry.rectify import BandRectifier, BandSelector, band_maps
from edge.geometry.refraction import FlatPort, FlatPortRig
from edge.sim.boards import BOARDS_JSON, ChessBoard, distance_folder, write_board_set
from edge.sim.flatport_scene import Scene, render_pair, targets_scene
from edge.stereo import SGMParams, StereoMatcher
from edge.stereo.postprocess import MedianFilter

REPO = Path(__file__).resolve().parents[1]

CAL_DISTANCES = (0.50, 0.60, 0.70)
BOARD = ChessBoard(8, 6, 0.015)
TEST_DISTANCES = (0.50, 0.55, 0.60, 0.65, 0.70)
KINDS = ("matched_mm", "matched_nomedian_mm", "ideal_mm")
BOARD_RAYS = 3
CACHE_VERSION = 2  # bump when the board renderer or the pose generator changes


def kabsch(src: np.ndarray, dst: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rigid (A, b) minimising |A src + b - dst|^2 over (N, 3) point pairs."""
    ms, md = src.mean(0), dst.mean(0)
    u, _, vt = np.linalg.svd((src - ms).T @ (dst - md))
    s = np.diag([1.0, 1.0, np.sign(np.linalg.det(vt.T @ u.T))])
    a = vt.T @ s @ u.T
    return a, md - a @ ms


def frame_alignment(res: BandResult, gt_poses: dict[str, list]) -> tuple[np.ndarray, np.ndarray]:
    """(A, b): calibrated left camera frame -> rig frame, from the boards the calibration used."""
    objp = BOARD.object_points().astype(np.float64)
    # a pooled band uses all folders in order; map its pair indices back to folders
    folders = [res.name] if res.name in gt_poses else list(gt_poses)
    flat = [(f, i) for f in folders for i in range(len(gt_poses[f]))]
    src, dst = [], []
    for k, idx in enumerate(res.used):
        f, i = flat[idx]
        rm, _ = cv2.Rodrigues(res.rvecs[k])
        src.append(objp @ rm.T + res.tvecs[k])
        g = gt_poses[f][i]
        dst.append(objp @ np.array(g["R"]).T + np.array(g["t"]))
    return kabsch(np.concatenate(src), np.concatenate(dst))


def _render_boards(
    rig: FlatPortRig, args: argparse.Namespace, distances: tuple[float, ...], seed: int
) -> tuple[Path, dict[str, Any]]:
    """Board images at ``distances`` (rendered once per parameter set into the cache)."""
    key = json.dumps(
        [CACHE_VERSION, rig.width, rig.height, rig.left.fx, rig.baseline_m, args.port_mm,
         args.glass_mm, args.poses, seed, BOARD.cols, BOARD.rows, BOARD.square_m,
         BOARD_RAYS, distances]
    )  # fmt: skip
    folder = args.cache / ("boards-" + hashlib.sha1(key.encode()).hexdigest()[:12])
    doc_path = folder / BOARDS_JSON
    if doc_path.is_file():
        return folder, json.loads(doc_path.read_text())
    tmp = folder.with_name(folder.name + ".partial")
    doc = write_board_set(
        tmp, rig, distances, board=BOARD, poses=args.poses, seed=seed, ss=BOARD_RAYS
    )
    tmp.rename(folder)
    return folder, doc


def board_set(rig: FlatPortRig, args: argparse.Namespace) -> tuple[Path, dict[str, Any]]:
    """The board images at ``args.cal_distances`` and their boards.json.

    The boards at the default distances (CAL_DISTANCES) are always the same render, so
    single@0.50/0.60/0.70 and pooled are the same calibrations whatever ``--cal-distances``
    adds; other distances are rendered as a second set (seed + 1, its own poses and noise)
    and the two are joined in a folder of symlinks with a merged boards.json.
    """
    base, base_doc = _render_boards(rig, args, CAL_DISTANCES, args.seed)
    wanted = tuple(sorted(args.cal_distances))
    if wanted == CAL_DISTANCES:
        return base, base_doc
    extra = tuple(d for d in wanted if d not in CAL_DISTANCES)
    parts = [(base, base_doc)]
    if extra:
        parts.append(_render_boards(rig, args, extra, args.seed + 1))
    names = {distance_folder(d) for d in wanted}
    if len(names) != len(wanted):
        raise SystemExit(f"--cal-distances {wanted}: two distances share a folder (0.01 m grid)")
    tag = hashlib.sha1(json.dumps([str(f) for f, _ in parts] + sorted(names)).encode())
    folder = args.cache / ("join-" + tag.hexdigest()[:12])
    folder.mkdir(exist_ok=True)
    poses: dict[str, list] = {}
    for src, doc in parts:
        for name, plist in doc["sim"]["poses"].items():
            if name in names:
                link = folder / name
                if not link.exists():
                    link.symlink_to(src / name, target_is_directory=True)
                poses[name] = plist
    doc = {**base_doc, "sim": {**base_doc["sim"], "poses": dict(sorted(poses.items()))}}
    (folder / BOARDS_JSON).write_text(json.dumps(doc, indent=1) + "\n")
    return folder, doc


def target_depth(rig: FlatPortRig, scene: Scene) -> float:
    """Median depth z (m) of the scene points seen by the left camera's pixel centres (what
    the runtime's target-region median estimates)."""
    gx, gy = np.meshgrid(
        np.arange(0, rig.width, 2, dtype=np.float64), np.arange(0, rig.height, 2, dtype=np.float64)
    )
    o, d = rig.left.backproject(np.stack([gx.ravel(), gy.ravel()], 1))
    z = scene.points(o, d)[:, 2]
    return float(np.median(z[np.isfinite(z)]))


def evaluate(
    rig: FlatPortRig,
    scene: Scene,
    imgs: tuple[np.ndarray, np.ndarray],
    band: Band,
    rect: BandRectifier,
    align: tuple[np.ndarray, np.ndarray],
    plain: StereoMatcher,
    median: MedianFilter | None,
) -> dict[str, float]:
    """RMSE (mm) of the matched and ideal reconstructions of one scene with one calibration.

    ``plain`` matches once without the median; ``median`` (the runtime's post-filter, the
    last step StereoMatcher would run with fill off) is applied to that same map, so the
    runtime matcher's result and the no-median one come from one matching."""
    w, h = rig.width, rig.height
    (lx, ly), _ = band_maps(band, (w, h), fixed_point=False)
    raw = np.stack([lx, ly], -1).reshape(-1, 2).astype(np.float64)
    o, d = rig.left.backproject(raw)
    truth = scene.points(o, d).reshape(h, w, 3)
    hit = np.isfinite(truth[..., 2]).astype(np.uint8)
    inside = (raw[:, 0] >= 0) & (raw[:, 0] <= w - 1) & (raw[:, 1] >= 0) & (raw[:, 1] <= h - 1)
    mask = cv2.erode(hit, np.ones((7, 7), np.uint8)).astype(bool) & inside.reshape(h, w)
    ys, xs = np.nonzero(mask)
    p_true = truth[ys, xs]
    # ideal correspondences: the true point in the right raw image, then rectified
    q_r = rig.right.project(p_true)
    ok_r = (q_r[:, 0] >= 0) & (q_r[:, 0] <= w - 1) & (q_r[:, 1] >= 0) & (q_r[:, 1] <= h - 1)
    rr = cv2.undistortPoints(q_r.reshape(-1, 1, 2), band.K2, band.D2, R=band.R2, P=band.P2)
    d_ideal = xs - rr.reshape(-1, 2)[:, 0]
    # only points both cameras see
    xs, ys, p_true, d_ideal = xs[ok_r], ys[ok_r], p_true[ok_r], d_ideal[ok_r]
    a, b = align

    def points(x: np.ndarray, y: np.ndarray, disp: np.ndarray) -> np.ndarray:
        hom = np.stack([x, y, disp, np.ones_like(disp)], 1) @ band.Q.T
        x_cam = (hom[:, :3] / hom[:, 3:]) @ band.R1  # R1^T x, row-wise
        return x_cam @ a.T + b

    def rmse(pts: np.ndarray, ref: np.ndarray) -> float:
        return float(1e3 * np.sqrt(np.mean(np.sum((pts - ref) ** 2, axis=1))))

    out: dict[str, float] = {"ideal_mm": rmse(points(xs, ys, d_ideal), p_true)}
    rl, rrimg = np.empty_like(imgs[0]), np.empty_like(imgs[1])
    rect.rectify(imgs[0], imgs[1], 0, rl, rrimg)
    raw_map = plain.compute(rl, rrimg)
    raw_full = raw_map[ys, xs].copy()
    disp = (median(raw_map) if median is not None else raw_map)[ys, xs]
    valid = np.isfinite(disp)
    out["matched_mm"] = rmse(points(xs[valid], ys[valid], disp[valid].astype(np.float64)),
                             p_true[valid])  # fmt: skip
    out["density"] = float(valid.mean())
    # without the median filter: how much of the error is matching noise
    ok = np.isfinite(raw_full)
    out["matched_nomedian_mm"] = rmse(points(xs[ok], ys[ok], raw_full[ok].astype(np.float64)),
                                      p_true[ok])  # fmt: skip
    return out


def single(band: Band, size: tuple[int, int]) -> CalibrationSet:
    """A one-band set from ``band``, valid at every depth."""
    b = dataclasses.replace(band, min_depth_m=0.0, max_depth_m=float("inf"))
    return CalibrationSet(size, (b,))


def rms(values: list[float]) -> float:
    return float(np.sqrt(np.mean(np.square(values))))


def run(args: argparse.Namespace) -> dict[str, Any]:
    w, h = args.size
    port = FlatPort(port_distance_m=args.port_mm / 1e3, thickness_m=args.glass_mm / 1e3)
    f_air = args.focal_px or 0.625 * w
    rig = FlatPortRig.parallel(w, h, focal_px=f_air, baseline_m=0.10, port=port)
    t0 = time.perf_counter()
    folder, doc = board_set(rig, args)
    t_render = time.perf_counter() - t0
    gt = doc["sim"]["poses"]
    bands = calibrate_folder(folder, flags=args.flags)
    # pooled: always the boards at CAL_DISTANCES (the same baseline whatever the bands are)
    base, base_doc = _render_boards(rig, args, CAL_DISTANCES, args.seed)
    pooled = calibrate_folder(base, flags=args.flags, pooled=True)
    t_cal = time.perf_counter() - t0 - t_render
    # every distinct calibration: each band alone (= single@D) and the pooled one
    results = {f"single@{r.band.distance_m:.2f}": r for r in bands.bands}
    results["pooled"] = pooled.bands[0]
    cals = {n: single(r.band, bands.calibration.image_size) for n, r in results.items()}
    aligns = {n: frame_alignment(r, base_doc["sim"]["poses"] if n == "pooled" else gt)
              for n, r in results.items()}  # fmt: skip
    # the baselines evaluated on every scene: single@CAL_DISTANCES and pooled; a band outside
    # CAL_DISTANCES is evaluated only on the scenes it is selected for
    baselines = [n for n in [*(f"single@{d:.2f}" for d in CAL_DISTANCES), "pooled"] if n in cals]
    rects = {n: BandRectifier(c) for n, c in cals.items()}
    # one disparity search range for all: the rig's depths 0.40 .. 0.90 m, widest calibration
    fb = [c.bands[0].rectified_focal_px * c.bands[0].baseline_m for c in cals.values()]
    lo = int(min(fb) / 0.90) // 2 * 2
    hi = int(np.ceil(max(fb) / 0.40))
    # the runtime's census matcher = StereoMatcher(SGMParams()) then its MedianFilter
    plain = StereoMatcher((h, w), hi, lo, params=SGMParams())
    median = MedianFilter((h, w), args.median) if args.median else None
    rows: list[dict[str, Any]] = []
    for dist in args.distances:
        scene = targets_scene(dist, rig)
        imgs = render_pair(rig, scene, ss=args.rays, seed=round(dist * 1000))
        depth = target_depth(rig, scene)
        sel = BandSelector(bands.calibration, window=5, margin_m=0.01)
        for _ in range(5):  # the target's median GT depth stands in for the runtime's estimate
            bi = sel.update(depth)
        used = f"single@{bands.calibration.bands[bi].distance_m:.2f}"
        row: dict[str, Any] = {"distance_m": dist, "target_depth_m": depth, "band": used[7:]}
        for name in dict.fromkeys([*baselines, used]):
            row[name] = evaluate(rig, scene, imgs, cals[name].bands[0], rects[name],
                                 aligns[name], plain, median)  # fmt: skip
        row["bands"] = row[used]
        if used not in baselines:
            del row[used]
        rows.append(row)
        print(
            f"{dist:.3f} m (median {depth:.3f}) band {used[7:]}: "
            + ", ".join(
                f"{n} {row[n]['matched_mm']:.2f}/{row[n]['ideal_mm']:.2f}"
                for n in ["bands", *baselines]
            ),
            file=sys.stderr,
            flush=True,
        )
    names = ["bands", *baselines]
    summary = {n: {k: rms([r[n][k] for r in rows]) for k in KINDS} for n in names}
    singles = [n for n in baselines if n.startswith("single@")]
    ratios: dict[str, dict[str, float]] = {}
    best: dict[str, str] = {}
    for k in KINDS:
        e = {n: summary[n][k] for n in names}
        best[k] = min([*singles, "pooled"], key=lambda n: e[n])
        ratios[k] = {f"bands / {n}": e["bands"] / e[n] for n in [*singles, "pooled"]}
        ratios[k]["bands / mean of single@D"] = e["bands"] / float(np.mean([e[n] for n in singles]))
        ratios[k]["bands / best single"] = e["bands"] / e[best[k]]
    n_water = port.n_water
    calib = [
        {"calibration": n, "distance_m": r.band.distance_m, "n_pairs": r.band.n_pairs,
         "reprojection_error_px": r.band.reprojection_error_px,
         "fx_px": float(r.band.K1[0, 0]), "fy_px": float(r.band.K1[1, 1]),
         "k1": float(r.band.D1[0]), "baseline_m": r.band.baseline_m}
        for n, r in results.items()
    ]  # fmt: skip
    return {
        "bench": "calibration",
        "rig": {
            "size": [w, h],
            "focal_px_air": f_air,
            "paraxial_focal_px_water": n_water * f_air,
            "baseline_m": 0.10,
            "port_mm": args.port_mm,
            "glass_mm": args.glass_mm,
            "n_water": n_water,
            "n_glass": port.n_glass,
        },
        "cal_distances_m": [b.distance_m for b in bands.calibration.bands],
        "baselines": baselines,
        "board": BOARD.describe(),
        "poses_per_distance": args.poses,
        "median": args.median,
        "scene_rays_per_pixel": args.rays**2,
        "render_boards_s": t_render,
        "calibration_s": t_cal,
        "calibrations": calib,
        "rows": rows,
        "summary_rms_over_scenes": summary,
        "ratios": ratios,
        "best_single": best,
        "total_s": time.perf_counter() - t0,
        "machine": machine(),
    }


def render(doc: dict[str, Any]) -> str:
    """Markdown: RMSE (mm) per distance for each calibration, ratios, calibration facts."""
    names = ["bands", *doc["baselines"]]
    head = ["target front m", "median depth m", "band", *names]
    body = []
    for r in doc["rows"]:
        body.append(
            [f"{r['distance_m']:.3f}", f"{r['target_depth_m']:.3f}", r["band"]]
            + [f"{r[n]['matched_mm']:.2f} / {r[n]['ideal_mm']:.2f}" for n in names]
        )
    s = doc["summary_rms_over_scenes"]
    body.append(
        ["**all (RMS)**", "", ""]
        + [f"**{s[n]['matched_mm']:.2f} / {s[n]['ideal_mm']:.2f}**" for n in names]
    )
    body.append(
        ["all (RMS), matched without the median", "", ""]
        + [f"{s[n]['matched_nomedian_mm']:.2f}" for n in names]
    )
    t1 = md_table(head, body, "lll" + "r" * (len(head) - 3))
    rat, best = doc["ratios"], doc["best_single"]
    label = {"bands / best single": "bands / best single ("
             + ", ".join(f"{k[:-3]}: {best[k]}" for k in KINDS) + ")"}  # fmt: skip
    t2 = md_table(
        [
            "ratio of RMS 3-D error",
            f"matched ({doc['median']}x{doc['median']} median)",
            "matched, no median",
            "ideal",
        ],
        [[label.get(k, k), *(f"{rat[kind][k]:.2f}" for kind in KINDS)] for k in rat["ideal_mm"]],
        "lrrr",
    )
    rig = doc["rig"]
    t3 = md_table(
        ["calibration", "distance m", "pairs", "reprojection error px", "fx px", "k1", "|T| m"],
        [
            [c["calibration"], f"{c['distance_m']:.2f}", str(c["n_pairs"]),
             f"{c['reprojection_error_px']:.3f}", f"{c['fx_px']:.1f}", f"{c['k1']:.3f}",
             f"{c['baseline_m']:.4f}"]
            for c in doc["calibrations"]
        ],
        "lrrrrrr",
    )  # fmt: skip
    note = (
        f"3-D RMSE in mm, matched (StereoMatcher) / ideal correspondences. Rig "
        f"{rig['size'][0]}x{rig['size'][1]}, f = {rig['focal_px_air']:.0f} px in air "
        f"(paraxial in water n f = {rig['paraxial_focal_px_water']:.1f} px), baseline 0.10 m, "
        f"port {rig['port_mm']:.0f} mm + {rig['glass_mm']:.0f} mm acrylic, fresh water; "
        f"bands at {', '.join(f'{d:.2f}' for d in doc['cal_distances_m'])} m; "
        f"{doc['board']}, {doc['poses_per_distance']} poses per distance; total "
        f"{doc['total_s']:.0f} s (boards {doc['render_boards_s']:.0f} s, calibration "
        f"{doc['calibration_s']:.0f} s)."
    )
    return f"{note}\n\n{t1}\n\n{t2}\n\n{t3}"


def _size(text: str) -> tuple[int, int]:
    w, h = text.lower().split("x")
    return int(w), int(h)


def main() -> int:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--size", type=_size, default=(1280, 960), help="image size WxH")
    p.add_argument("--focal-px", type=float, default=0.0, help="focal in air (0: 0.625 W)")
    p.add_argument("--poses", type=int, default=24, help="board poses per distance")
    p.add_argument("--port-mm", type=float, default=100.0, help="centre to inner port face (mm)")
    p.add_argument("--glass-mm", type=float, default=10.0, help="port thickness (mm)")
    p.add_argument("--rays", type=int, default=1, help="rays per pixel side for the scenes")
    p.add_argument(
        "--distances", type=lambda s: tuple(float(x) for x in s.split(",")),
        default=TEST_DISTANCES, help="target distances (m), comma-separated",
    )  # fmt: skip
    p.add_argument(
        "--cal-distances", type=lambda s: tuple(float(x) for x in s.split(",")),
        default=CAL_DISTANCES,
        help="board distances (m) = bands, comma-separated; single@ and pooled baselines stay "
        "at 0.50,0.60,0.70",
    )  # fmt: skip
    p.add_argument(
        "--median", type=int, default=StereoConfig().median,
        help="the matcher's median filter (default: the runtime's stereo.median)",
    )  # fmt: skip

    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--flags", type=int, default=DEFAULT_FLAGS,
        help="cv2.CALIB_* flags of every calibration (default: zero tangential, fixed k3)",
    )  # fmt: skip
    p.add_argument(
        "--cache", type=Path, default=Path(tempfile.gettempdir()) / "auv-edge-calib-bench",
        help="folder for the rendered board sets (reused when the parameters match)",
    )  # fmt: skip
    p.add_argument("--json", type=Path, help="write the full results as JSON")
    args = p.parse_args()
    cv2.setNumThreads(2)
    args.cache.mkdir(parents=True, exist_ok=True)
    doc = run(args)
    print(render(doc))
    if args.json:
        args.json.write_text(json.dumps(doc, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
