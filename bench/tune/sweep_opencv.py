"""Tune OpenCV StereoSGBM ("hh" and "sgbm") on clean or bubbly scenes; write opencv_params.json.

One setting per mode: the one with the lowest mean bad-2.0 over all scenes (unweighted mean of
per-scene fractions; no per-scene oracle). The grid is too big to search exhaustively for
MODE_HH, so this is a greedy coordinate descent: from a documented-recipe start point, try every
value of one parameter (the others fixed), keep the best, go on to the next parameter, and
repeat for up to ``--rounds`` rounds (stopping early after a round that changed nothing: the
setting is then a fixed point and further rounds would repeat it). Every (mode, setting) is
evaluated once and cached.

With ``--bubbles`` the objective is the mean over scenes of the mean bad-2.0 over the 8 bubble
conditions, with exactly the overlays of ``evaluate(..., bubbles=True)`` (same
``condition_seed``, ``--seed`` 0 by default, and ``overlay_bubbles`` on the scene's images
before they are made grey). The search starts from the clean winner of each mode and the results
go to the file's ``"bubbles"`` section, which ``best_params(mode, bubbles=True)`` reads.

Scenes are scored in ``--workers`` spawned processes with one OpenCV thread each (results do
not depend on the worker count). The JSON is merged (other modes kept) and replaced atomically
under a directory lock, so sweeps of different modes may run at the same time.

    .venv/bin/python -m bench.tune.sweep_opencv [--data-dir ../shared/data/stereo] [--modes hh sgbm]
    .venv/bin/python -m bench.tune.sweep_opencv --bubbles --rounds 2   # after the clean sweep
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import fcntl
import json
import multiprocessing
import os
import platform
import shlex
import sys
import time
from collections.abc import Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from edge.eval.baselines import (
    PARAMS_FILE,
    Mode,
    OpenCVParams,
    best_params,
    opencv_disparity,
)
from edge.eval.datasets import find_scenes, load_scene, scene_name
from edge.eval.metrics import score
from edge.eval.runner import bubbled_pairs
from edge.formats.images import to_grey
from firmware_interface.common.files import atomic_text

REPO = Path(__file__).resolve().parents[2]

START = OpenCVParams(
    block_size=5,
    p1_scale=8,
    p2_scale=32,
    uniqueness_ratio=10,
    speckle_window=100,
    speckle_range=2,
    disp12_max_diff=1,
    pre_filter_cap=63,
    pad_left=True,
)
# One axis per entry; coupled parameters move together.
AXES: list[tuple[str, list[dict[str, Any]]]] = [
    ("block_size", [{"block_size": b} for b in (1, 3, 5, 7, 9, 11)]),
    (
        "p1_scale/p2_scale",
        [
            {"p1_scale": a, "p2_scale": b}
            for a, b in ((2, 8), (4, 16), (8, 32), (8, 64), (16, 64), (32, 128))
        ],
    ),
    ("uniqueness_ratio", [{"uniqueness_ratio": u} for u in (0, 5, 10, 15)]),
    (
        "speckle_window/range",
        [
            {"speckle_window": w, "speckle_range": r}
            for w, r in ((0, 0), (50, 1), (100, 2), (200, 2))
        ],
    ),
    # StereoSGBM maps disp12MaxDiff <= 0 to 1 (unlike StereoBM, -1 does not switch the
    # left-right check off), so large values stand in for "off".
    ("disp12_max_diff", [{"disp12_max_diff": d} for d in (-1, 1, 2, 4, 8, 1000)]),
    # OpenCV uses max(preFilterCap, 15) | 1, so 15 is the smallest effective value.
    ("pre_filter_cap", [{"pre_filter_cap": c} for c in (15, 31, 63)]),
    ("pad_left", [{"pad_left": p} for p in (True, False)]),
]
# Bubble sweep only: bubbles may favour larger windows / stronger smoothing, so the grid edges
# of those two axes are pushed out (the clean grid above is left as it was).
BUBBLE_EXTRA: dict[str, list[dict[str, Any]]] = {
    "block_size": [{"block_size": b} for b in (13, 15)],
    "p1_scale/p2_scale": [{"p1_scale": a, "p2_scale": b} for a, b in ((16, 128), (32, 256))],
}


def axes(bubbles: bool) -> list[tuple[str, list[dict[str, Any]]]]:
    """AXES, with BUBBLE_EXTRA appended to its axes when ``bubbles``."""
    if not bubbles:
        return AXES
    return [(name, values + BUBBLE_EXTRA.get(name, [])) for name, values in AXES]


# --- worker side -------------------------------------------------------------------------

Pair = tuple[np.ndarray, np.ndarray]  # grey left, grey right
# per scene: (name, pairs, gt, max_disp); pairs = [clean] or one per bubble condition
_SCENES: list[tuple[str, list[Pair], np.ndarray, int]] = []
ScoreRow = tuple[float, float, float, float, tuple[float, ...]]


def condition_names() -> list[str]:
    from edge.sim.bubbles import PAPER_CONDITIONS

    return [str(c.name) for c in PAPER_CONDITIONS]


def _init_worker(paths: list[str], bubbles: bool = False, seed: int = 0) -> None:
    cv2.setNumThreads(1)
    for p in paths:
        sc = load_scene(p)
        if not bubbles:
            pairs = [(to_grey(sc.left), to_grey(sc.right))]
        else:  # exactly as edge.eval.runner.evaluate(..., bubbles=True)
            pairs = [
                (to_grey(lb), to_grey(rb)) for _c, _s, lb, rb, _v, _d in bubbled_pairs(sc, seed)
            ]
        _SCENES.append((sc.name, pairs, sc.gt, sc.max_disp))


def _score_one(mode: Mode, params: dict[str, Any], i: int) -> ScoreRow:
    """-> (bad_1, bad_2, density, seconds, per-condition bad_2) of scene ``i``: the means over
    its conditions (one, clean, without bubbles), matcher seconds summed over them."""
    _name, pairs, gt, max_disp = _SCENES[i]
    p = OpenCVParams(**params)
    rows = []
    for gl, gr in pairs:
        t0 = time.perf_counter()
        disp = opencv_disparity(gl, gr, max_disp, mode, p)
        dt = time.perf_counter() - t0
        s = score(disp, gt)
        rows.append((s.bad_1, s.bad_2, s.density, dt))
    a = np.array(rows, dtype=np.float64)
    per_cond = tuple(float(v) for v in a[:, 1]) if len(pairs) > 1 else ()
    return (
        float(a[:, 0].mean()),
        float(a[:, 1].mean()),
        float(a[:, 2].mean()),
        a[:, 3].sum(),
        per_cond,
    )


# --- search ------------------------------------------------------------------------------


@dataclasses.dataclass
class Result:
    params: OpenCVParams
    per_scene_bad_2: list[float]
    mean_bad_1: float
    mean_bad_2: float
    mean_density: float
    seconds: float  # summed matcher time over scenes (and conditions)
    per_condition_bad_2: list[float]  # mean over scenes per bubble condition; [] when clean


class Sweep:
    def __init__(self, pool: ProcessPoolExecutor, names: list[str], mode: Mode) -> None:
        self.pool, self.names, self.mode = pool, names, mode
        self.cache: dict[OpenCVParams, Result] = {}

    def evaluate(self, cands: Sequence[OpenCVParams]) -> list[Result]:
        """Score all not-yet-cached candidates on all scenes in one parallel batch."""
        todo = [c for c in dict.fromkeys(cands) if c not in self.cache]
        jobs = [(c, i) for c in todo for i in range(len(self.names))]
        out = self.pool.map(
            _score_one,
            [self.mode] * len(jobs),
            [c.to_json() for c, _ in jobs],
            [i for _, i in jobs],
            chunksize=1,
        )
        rows: dict[OpenCVParams, list[ScoreRow]] = {c: [] for c in todo}
        for (c, _), r in zip(jobs, out, strict=True):
            rows[c].append(r)
        for c, rs in rows.items():
            a = np.array([r[:4] for r in rs], dtype=np.float64)
            per_cond = np.array([r[4] for r in rs], dtype=np.float64)  # (scenes, conditions)
            self.cache[c] = Result(
                c,
                a[:, 1].tolist(),
                a[:, 0].mean(),
                a[:, 1].mean(),
                a[:, 2].mean(),
                a[:, 3].sum(),
                per_cond.mean(axis=0).tolist() if per_cond.size else [],
            )
        return [self.cache[c] for c in cands]


def coordinate_descent(
    sweep: Sweep,
    rounds: int,
    log: Any,
    start: OpenCVParams = START,
    grid: list[tuple[str, list[dict[str, Any]]]] = AXES,
) -> tuple[Result, list[dict[str, Any]]]:
    """Up to ``rounds`` rounds over ``grid`` from ``start``; stops after a round without
    change."""
    current = sweep.evaluate([start])[0]
    log(f"{sweep.mode} start {_short(start)}: bad2 {100 * current.mean_bad_2:.3f}%")
    trace: list[dict[str, Any]] = []
    for rnd in range(1, rounds + 1):
        round_start = current.params
        for axis, values in grid:
            cands = [dataclasses.replace(current.params, **v) for v in values]
            t0 = time.perf_counter()
            results = sweep.evaluate(cands)
            # strict improvement only: ties keep the current setting
            best = min(results, key=lambda r: (r.mean_bad_2, r.params != current.params))
            tried = [
                {**v, "mean_bad_2": round(r.mean_bad_2, 6)}
                for v, r in zip(values, results, strict=True)
            ]
            chose = values[results.index(best)]
            trace.append({"round": rnd, "axis": axis, "tried": tried, "chose": chose})
            changed = best.params != current.params
            current = best
            log(
                f"{sweep.mode} round {rnd} {axis:<22} -> {chose} "
                f"bad2 {100 * best.mean_bad_2:.3f}%{' (changed)' if changed else ''} "
                f"[{time.perf_counter() - t0:.1f}s, {len(sweep.cache)} settings evaluated]"
            )
        if current.params == round_start:
            if rnd < rounds:
                log(f"{sweep.mode} round {rnd} changed nothing: converged, skipping the rest")
            break
    return current, trace


def _short(p: OpenCVParams) -> str:
    return " ".join(f"{k}={v}" for k, v in p.to_json().items())


# --- output ------------------------------------------------------------------------------


@contextlib.contextmanager
def _dir_lock(folder: Path) -> Iterator[None]:
    fd = os.open(folder, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        fcntl.flock(fd, fcntl.LOCK_UN)
        os.close(fd)


def write_json(
    out: Path, common: dict[str, Any], modes: dict[str, Any], section: str | None = None
) -> None:
    """Merge ``modes`` into ``out`` (keeping other modes) and replace it atomically.

    ``section=None``: ``common`` and ``modes`` go to the top level (clean sweep); else into
    ``doc[section]`` (e.g. ``"bubbles"``), leaving the top level alone."""
    with _dir_lock(out.parent):
        doc: dict[str, Any] = {}
        if out.is_file():
            with contextlib.suppress(ValueError):
                doc = json.loads(out.read_text(encoding="utf-8"))
        if section is None:
            merged = {**doc.get("modes", {}), **modes}
            doc = {**doc, **common, "modes": merged}
        else:
            sub = doc.get(section, {})
            merged = {**sub.get("modes", {}), **modes}
            doc = {**doc, section: {**sub, **common, "modes": merged}}
        with atomic_text(out) as f:
            json.dump(doc, f, indent=1)
            f.write("\n")


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data-dir", type=Path, default=REPO.parent / "shared" / "data" / "stereo")
    ap.add_argument("--modes", nargs="+", choices=["hh", "sgbm"], default=["hh", "sgbm"])
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--out", type=Path, default=PARAMS_FILE)
    ap.add_argument("--limit", type=int, default=None, help="first N scenes only (smoke test)")
    ap.add_argument(
        "--bubbles",
        action="store_true",
        help="tune under the 8 bubble overlays of evaluate(bubbles=True), starting from the "
        'clean winners; writes the "bubbles" section',
    )
    ap.add_argument("--seed", type=int, default=0, help="bubble run seed (as evaluate's seed)")
    args = ap.parse_args(argv)

    def log(msg: str) -> None:
        print(f"{time.strftime('%H:%M:%S')} {msg}", flush=True)

    paths = [str(p) for p in find_scenes(args.data_dir)][: args.limit]
    names = [scene_name(p) for p in paths]
    log(
        f"{len(paths)} scenes in {args.data_dir}, {args.workers} workers, opencv {cv2.__version__}"
        + (f", bubbles (seed {args.seed})" if args.bubbles else "")
    )
    images = (
        "mean over the 8 bubble conditions of edge.sim.bubbles.PAPER_CONDITIONS (overlays as in "
        f"evaluate(bubbles=True, seed={args.seed}), scored against the clean GT)"
        if args.bubbles
        else "clean images"
    )
    start_text = "the clean winner of each mode" if args.bubbles else "START (documented recipe)"
    common = {
        "objective": "mean over scenes of bad-2.0 (|d - gt| > 2 px or invalid, GT-valid pixels), "
        f"{images}, grey input, minDisparity 0, numDisparities = scene max_disp",
        "search": f"coordinate descent from {start_text}, up to {args.rounds} rounds (stop after "
        "a round without change), axes in order: "
        + ", ".join(f"{a} {[tuple(v.values()) for v in vs]}" for a, vs in axes(args.bubbles)),
        "date": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "opencv_version": cv2.__version__,
        "numpy_version": np.__version__,
        "python": platform.python_version(),
        "command": shlex.join([Path(sys.executable).name, *sys.argv]),
        "data_dir": str(Path(args.data_dir).resolve()),
        "n_scenes": len(paths),
        "scenes": names,
    }
    if args.bubbles:
        common |= {"seed": args.seed, "conditions": condition_names()}
    modes: dict[str, Any] = {}
    with ProcessPoolExecutor(
        args.workers,
        mp_context=multiprocessing.get_context("spawn"),
        initializer=_init_worker,
        initargs=(paths, args.bubbles, args.seed),
    ) as pool:
        for mode in args.modes:
            t0 = time.perf_counter()
            sweep = Sweep(pool, names, mode)
            start = best_params(mode, args.out) if args.bubbles else START
            best, trace = coordinate_descent(sweep, args.rounds, log, start, axes(args.bubbles))
            wall = time.perf_counter() - t0
            ranked = sorted(sweep.cache.values(), key=lambda r: r.mean_bad_2)
            modes[mode] = {
                "params": best.params.to_json(),
                "mean_bad_2": round(best.mean_bad_2, 6),
                "mean_bad_1": round(best.mean_bad_1, 6),
                "mean_density": round(best.mean_density, 6),
                "per_scene_bad_2": {
                    n: round(v, 6) for n, v in zip(names, best.per_scene_bad_2, strict=True)
                },
                "start": {
                    "params": start.to_json(),
                    "mean_bad_2": round(sweep.cache[start].mean_bad_2, 6),
                },
                "runner_up": [
                    {"params": r.params.to_json(), "mean_bad_2": round(r.mean_bad_2, 6)}
                    for r in ranked[1:4]
                ],
                "n_settings_evaluated": len(sweep.cache),
                "matcher_seconds_per_pass": round(best.seconds, 3),
                "wall_seconds": round(wall, 1),
                "trace": trace,
            }
            log(
                f"{mode} best {_short(best.params)}: bad2 {100 * best.mean_bad_2:.3f}% "
                f"({len(sweep.cache)} settings, {wall:.0f}s)"
            )
            if args.bubbles:
                cond = dict(zip(condition_names(), best.per_condition_bad_2, strict=True))
                modes[mode]["per_condition_bad_2"] = {k: round(v, 6) for k, v in cond.items()}
                modes[mode]["start"]["per_condition_bad_2"] = {
                    k: round(v, 6)
                    for k, v in zip(cond, sweep.cache[start].per_condition_bad_2, strict=True)
                }
            write_json(args.out, common, {mode: modes[mode]}, "bubbles" if args.bubbles else None)
    log(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
