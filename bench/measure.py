"""The target's measured length against its known length on the simulated rig (issue 28).

    .venv/bin/python -m bench.measure [--targets 6] [--frames 6] \
        [--pipeline whole|default] [--ranges 0.55 0.75 0.95] [--tilts 0 20] [--json OUT]

Per cell (range, tilt of the fish's axis to the image plane, bubbles off / on): ``--targets``
fish (SimRig seeds 1000 + i; total length drawn uniformly in 0.3-0.5 of the view's width at
that range, so 190-320 px long), each rendered for ``--frames`` frames 1 s apart (the rig's
Lissajous path: the fish swims across the view, its depth swinging +- 0.05 m about the range;
it is cut by the edge at times), through the default config's pipeline, and measured with
the default ``[measure]`` (edge.measure). ``--pipeline default``: the config as it is
(segmented: the disparity only inside the U-Net's mask); ``whole``: ``stereo.segment =
false`` (the disparity over the whole frame) and the U-Net run beside it for the seeds, as
``auv-edge measure --rematch`` does. The truth is the rendered fish's total length in each
frame (``SimRig.true_length_m``: its axis's end points back-projected at the rendered depth).

``--live``: the default pipeline as ``measure.live = true`` builds it (the U-Net's mask grown
by ``edge.pipeline.MEASURE_GROW``, searched over the full range); ``--grow G``: that with
the share G instead.

Reported per cell: targets with at least one unflagged frame; the median over those of the
absolute error of the target's estimate (edge.measure.track.combine over its unflagged
frames) against its mean true length over the same frames; the share of targets whose 95 %
interval holds that length; the share of measured frames flagged; frames where nothing was
found; and the disparity's robust sigma on the target (1.4826 MAD of disp - GT over the
true mask, where valid), the figure behind ``measure.sigma_d_px``. Pooled per bubbles
setting: the share of the fish's true pixels with a disparity, and the median time of the
stereo (its ``timings.total``) plus the measurement per frame (ms; on a loaded machine).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import numpy as np

from edge.core.config import Config
from edge.measure.frame import MeasureCamera, measure_frame
from edge.measure.track import combine
from edge.sim.rig import SimRig

SIZE = (480, 640)


def run_cell(
    pipe, seg, rng_m: float, tilt: float, bubbles: bool, targets: int, frames: int, cfg: Config
) -> dict:
    h, w = SIZE
    errs, cover, n_flag, n_meas, n_none, dres = [], [], 0, 0, 0, []
    seen, times = [], []  # the fish's pixels with a disparity; the stereo's seconds a frame
    for t in range(targets):
        seed = 1000 + t
        view = rng_m * w / (0.9 * w)
        length = float(np.random.default_rng(seed).uniform(0.3, 0.5)) * view
        rig = SimRig(
            SIZE, seed=seed, bubbles=bubbles, depth_range_m=(rng_m - 0.05, rng_m + 0.05),
            target_length_m=length, target_tilt_deg=tilt,
        )  # fmt: skip
        cam = MeasureCamera(rig.focal_px, (w - 1) / 2, (h - 1) / 2, rig.baseline_m)
        used, truth = [], []
        pipe.reset_feedback()
        for k in range(frames):
            i = 2 * k  # 2 fps: 1 s apart
            fr = rig.frame(i)
            disp = pipe.process(fr.left, fr.right)
            times.append(pipe.timings.total)
            seen.append(float(np.isfinite(disp[fr.mask > 0]).mean()))
            grey = fr.left if fr.left.ndim == 2 else None
            mask = (
                pipe.last_mask if seg is None else seg(grey if grey is not None else _grey(fr.left))
            )
            on = (fr.mask > 0) & np.isfinite(disp)
            if on.sum() > 50:
                e = disp[on] - fr.disparity[on]
                dres.append(1.4826 * float(np.median(np.abs(e - np.median(e)))))
            t0 = time.perf_counter()
            win = pipe.last_window if seg is None else None
            box = None if win is None else (win.y0, win.y1, win.x0, win.x1)
            # as the runtime measures: over the window (the same result as the whole frame)
            found = measure_frame(disp, mask, cam, cfg.measure, window=box)
            times[-1] += time.perf_counter() - t0
            if not found:
                n_none += 1
                continue
            m = found[0]  # one fish: the largest silhouette
            n_meas += 1
            if not m.ok:
                n_flag += 1
                continue
            used.append(m)
            truth.append(rig.true_length_m(i))
        if not used:
            continue
        est = combine([m.length_m for m in used], [m.sigma_length_m for m in used])
        true = float(np.mean(truth))
        errs.append(100.0 * (est.value / true - 1.0))
        cover.append(est.lo <= true <= est.hi)
    return {
        "range_m": rng_m, "tilt_deg": tilt, "bubbles": bubbles, "targets": targets,
        "measured_targets": len(errs),
        "median_abs_err_pct": float(np.median(np.abs(errs))) if errs else float("nan"),
        "mean_err_pct": float(np.mean(errs)) if errs else float("nan"),
        "coverage": float(np.mean(cover)) if cover else float("nan"),
        "flagged_share": n_flag / n_meas if n_meas else float("nan"),
        "frames_none": n_none, "frames": targets * frames,
        "sigma_d_px": float(np.median(dres)) if dres else float("nan"),
        "errors_pct": [round(e, 2) for e in errs],
        "fish_seen": float(np.mean(seen)), "frame_ms": 1e3 * float(np.median(times)),
    }  # fmt: skip


def _grey(img: np.ndarray) -> np.ndarray:
    from edge.stereo.postprocess import to_grey_into

    out = np.empty(img.shape[:2], np.uint8)
    to_grey_into(np.ascontiguousarray(img), out)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--targets", type=int, default=6)
    ap.add_argument("--frames", type=int, default=6)
    ap.add_argument("--pipeline", choices=("whole", "default"), default="whole")
    ap.add_argument("--ranges", type=float, nargs="+", default=[0.55, 0.75, 0.95])
    ap.add_argument("--tilts", type=float, nargs="+", default=[0.0, 20.0])
    ap.add_argument("--bubbles", choices=("both", "off", "on"), default="both")
    ap.add_argument(
        "--grow", type=float, default=None,
        help="default pipeline: the mask grown by this share (default: measure.live's)",
    )  # fmt: skip
    ap.add_argument("--live", action="store_true", help="default pipeline with measure.live on")
    ap.add_argument("--json", type=Path)
    a = ap.parse_args(argv)
    from edge.runtime.compose import build_pipeline

    cfg = Config()
    seg = None
    if a.pipeline == "whole":
        from edge.infer import SessionConfig, load_model
        from edge.infer.segment import Segmenter

        pipe = build_pipeline(dataclasses.replace(cfg.stereo, segment=False), SIZE)
        seg = Segmenter(
            load_model(cfg.stereo.seg_model), SIZE, SessionConfig(threads=cfg.stereo.threads)
        )
    else:
        pipe = build_pipeline(cfg.stereo, SIZE, measured=a.live)
        if a.grow is not None:
            pipe = dataclasses.replace(pipe, target_grow=a.grow)
    bubbles = {"both": (False, True), "off": (False,), "on": (True,)}[a.bubbles]
    rows = []
    print(
        "| pipeline | range (m) | tilt (deg) | bubbles | targets measured | median abs error (%) "
        "| mean error (%) | 95 % interval holds | frames flagged | frames none | sigma_d (px) |"
    )
    print("| --- | ---: | ---: | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    for b in bubbles:
        for r in a.ranges:
            for t in a.tilts:
                row = run_cell(pipe, seg, r, t, b, a.targets, a.frames, cfg)
                row["pipeline"] = a.pipeline
                rows.append(row)
                print(f"| {a.pipeline} | {r:.2f} | {t:.0f} | {'on' if b else 'off'} | "
                      f"{row['measured_targets']}/{a.targets} | "
                      f"{row['median_abs_err_pct']:.2f} | "
                      f"{row['mean_err_pct']:+.2f} | {100 * row['coverage']:.0f} % | "
                      f"{100 * row['flagged_share']:.0f} % | "
                      f"{row['frames_none']}/{row['frames']} | "
                      f"{row['sigma_d_px']:.3f} |", flush=True)  # fmt: skip
    for b in bubbles:
        sel = [r for r in rows if r["bubbles"] == b]
        errs = [abs(e) for r in sel for e in r["errors_pct"]]
        cov = [r["coverage"] * r["measured_targets"] for r in sel]
        n = sum(r["measured_targets"] for r in sel)
        seen = np.mean([r["fish_seen"] for r in sel])
        ms = np.median([r["frame_ms"] for r in sel])
        print(f"bubbles {'on' if b else 'off'}: {n} targets measured, median abs error "
              f"{np.median(errs) if errs else float('nan'):.2f} %, interval holds "
              f"{100 * sum(cov) / max(n, 1):.0f} %; the fish's pixels with a disparity "
              f"{100 * seen:.0f} %, stereo + measurement {ms:.0f} ms a frame (median of "
              "the cells' medians)")  # fmt: skip
    if a.json:
        a.json.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
