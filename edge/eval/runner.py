"""Run a disparity method over a data directory and tabulate the scores.

Methods come from ``METHODS`` (name -> factory). Every method receives grey uint8 (H, W)
images and the scene's ``max_disp`` and returns float32 (H, W) disparity in px, NaN invalid.
With ``bubbles=True`` each scene is run under the 8 bubble conditions of ``edge.sim.bubbles``
and scored against the clean GT; methods listed in ``BUBBLE_METHODS`` (the OpenCV baselines,
with their bubble-tuned settings) are then built from that factory instead.
"""

from __future__ import annotations

import hashlib
import math
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import asdict, dataclass, field, replace
from datetime import datetime, timezone
from functools import partial
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from edge.core.errors import ConfigError, InputError
from edge.eval.baselines import Mode, opencv_disparity, tuned_params
from edge.eval.datasets import Scene, find_scenes, load_scene, scene_name
from edge.eval.metrics import bad_fraction, bubble_match_share, score
from edge.formats.images import to_grey

DisparityFn = Callable[[np.ndarray, np.ndarray], np.ndarray]
"""(left grey uint8 (H, W), right grey uint8 (H, W)) -> float32 (H, W) px, NaN invalid."""


@dataclass(frozen=True)
class Method:
    """A runnable method: its settings (for the report) and a per-shape builder.

    ``build((H, W), max_disp)`` may allocate a workspace; the returned function is timed.
    ``warmup``: run the first scene once untimed (JIT compilation). ``fill``: the function
    returns the checked, unfilled map; the runner scores it (``*_raw``, ``bad_2_valid``) and
    then fills a copy with ``fill_invalid`` (the matcher's own last steps, timed: runs longer
    than ``fill_max_run`` px left invalid when > 0, then the ``fill_median`` x ``fill_median``
    median when > 0) for the main scores, so one run gives both.
    """

    settings: dict[str, Any]
    build: Callable[[tuple[int, int], int], DisparityFn]
    warmup: bool = False
    fill: bool = False
    fill_max_run: int = 0
    fill_median: int = 0


def _opencv(mode: Mode, bubbles: bool = False) -> Method:
    params, source = tuned_params(mode, bubbles=bubbles)

    def build(shape: tuple[int, int], max_disp: int) -> DisparityFn:
        return lambda left, right: opencv_disparity(left, right, max_disp, mode, params)

    # params_tuned_on: "clean", "bubbles" or "default" (no sweep result in opencv_params.json)
    settings = {
        "mode": mode,
        **params.to_json(),
        "params_tuned_on": source,
        "opencv": cv2.__version__,
    }
    return Method(settings=settings, build=build)


def _ours(median: int = 0, penalties: str = "uniform") -> Method:
    from edge.pipeline import default_params
    from edge.stereo import StereoMatcher

    # dense output, as the metric counts invalid pixels as bad (OpenCV's best is dense too);
    # the runner fills, so the map before the fill is scored too
    params = replace(default_params("census", penalties), median=median)

    def build(shape: tuple[int, int], max_disp: int) -> DisparityFn:
        return StereoMatcher(shape=shape, max_disp=max_disp, paths=8, params=params).compute

    settings = {"paths": 8, **asdict(params), "fill": True}
    return Method(
        settings, build, warmup=True, fill=True,
        fill_max_run=params.fill_max_run, fill_median=params.fill_median,
    )  # fmt: skip


def _ours_learned(
    model: str | None = None, cost: str = "cnn", penalties: str = "uniform"
) -> Method:
    from edge.infer.session import load_model
    from edge.pipeline import DEFAULT_CNN, FUSED_COST, StereoPipeline, default_params

    name = model or DEFAULT_CNN
    mf = load_model(name)  # fails here, before any scene, if the file is missing or corrupt
    params = default_params(cost, penalties)  # filled by the runner (Method.fill)

    def build(shape: tuple[int, int], max_disp: int) -> DisparityFn:
        return StereoPipeline(shape, max_disp, cost=cost, model=mf, params=params).process

    settings = {"paths": 8, "cost": cost, "model": mf.path.name, "sha256": mf.sha256}
    if cost == "fused":
        settings["fused"] = asdict(FUSED_COST)
    settings = {**settings, **asdict(params), "fill": True}
    return Method(
        settings, build, warmup=True, fill=True,
        fill_max_run=params.fill_max_run, fill_median=params.fill_median,
    )  # fmt: skip


def _ours_cnn(model: str | None = None) -> Method:
    return _ours_learned(model)


METHODS: dict[str, Callable[[], Method]] = {
    "opencv-hh": lambda: _opencv("hh"),
    "opencv-sgbm": lambda: _opencv("sgbm"),
    "ours": _ours,
    "ours-median": lambda: _ours(median=5),  # + the runtime's 5x5 median (stereo.median)
    "ours-cnn": _ours_cnn,  # "ours-cnn:NAME" picks models/NAME.onnx (or a path)
    # issue 15: MC-CNN's image-guided penalties, and census + CNN fused (":NAME" as above)
    "ours-guided": lambda: _ours(penalties="guided"),
    "ours-cnn-guided": lambda: _ours_learned(penalties="guided"),
    "ours-fused": lambda: _ours_learned(cost="fused"),
    "ours-fused-guided": lambda: _ours_learned(cost="fused", penalties="guided"),
}
# methods that take ":MODEL", and their (cost, penalties)
LEARNED: dict[str, tuple[str, str]] = {
    "ours-cnn": ("cnn", "uniform"),
    "ours-cnn-guided": ("cnn", "guided"),
    "ours-fused": ("fused", "uniform"),
    "ours-fused-guided": ("fused", "guided"),
}
# Factories used instead of METHODS' in bubble runs (settings tuned under the bubble overlays).
BUBBLE_METHODS: dict[str, Callable[[], Method]] = {
    "opencv-hh": lambda: _opencv("hh", bubbles=True),
    "opencv-sgbm": lambda: _opencv("sgbm", bubbles=True),
}

_METRICS = ("bad_1", "bad_2", "density", "mean_abs_err", "runtime_s")


@dataclass(frozen=True)
class Row:
    """Scores of one scene (or a mean). Fractions in 0..1, error in px, runtime in s.

    In bubble runs the scene's row is the mean over the conditions; ``coverage`` is then
    the mean bubble coverage of the left image (fraction), else None, and ``at_bubble`` the
    share of the GT-valid pixels a bubble covers that the final map matched at the bubble's
    own disparity (``edge.eval.metrics.bubble_match_share``), else None.
    """

    name: str
    bad_1: float
    bad_2: float
    density: float
    mean_abs_err: float
    runtime_s: float
    bad_2_nonocc: float | None = None
    max_disp: int | None = None
    n_gt: int | None = None
    coverage: float | None = None
    # methods that fill (Method.fill): the map before the fill, invalid counted as bad,
    # its density, and bad-2 among its valid pixels; None for the others
    bad_2_raw: float | None = None
    density_raw: float | None = None
    bad_2_valid: float | None = None
    at_bubble: float | None = None


@dataclass
class EvalReport:
    """Everything one ``evaluate`` call produced."""

    method: str
    settings: dict[str, Any]
    data_dir: str
    bubbles: bool
    seed: int
    rows: list[Row]
    mean: Row
    conditions: list[Row] = field(default_factory=list)
    cells: list[dict[str, Any]] = field(default_factory=list)
    created: str = ""

    def to_json(self) -> dict[str, Any]:
        """JSON-ready dict; NaN becomes None."""
        doc = {
            "method": self.method,
            "settings": self.settings,
            "data_dir": self.data_dir,
            "bubbles": self.bubbles,
            "seed": self.seed,
            "created": self.created,
            "scenes": [asdict(r) for r in self.rows],
            "mean": asdict(self.mean),
            "conditions": [asdict(r) for r in self.conditions],
            "cells": self.cells,
        }
        return _denan(doc)


def condition_seed(seed: int, scene: str, index: int) -> int:
    """Stable 31-bit seed for (run seed, scene name, condition index); sha256, not hash()."""
    digest = hashlib.sha256(f"{seed}\x1f{scene}\x1f{index}".encode()).digest()
    return int.from_bytes(digest[:8], "little") % (2**31)


def bubbled_pairs(
    sc: Scene, seed: int = 0, count: int | None = None
) -> Iterator[tuple[Any, int, np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
    """The evaluation's bubbled copies of ``sc`` (``auv-edge eval --bubbles``): for k in
    range(``count``, default all 8), the paper's condition k over the scene, seeded by
    :func:`condition_seed` -> (condition, seed, left, right, bubble coverage, the bubble
    layer's disparity: ``edge.sim.bubbles.overlay_bubbles_with_disparity``)."""
    from edge.sim.bubbles import PAPER_CONDITIONS, overlay_bubbles_with_disparity  # lazy

    for k, cond in enumerate(PAPER_CONDITIONS[:count]):
        s = condition_seed(seed, sc.name, k)
        yield cond, s, *overlay_bubbles_with_disparity(sc.left, sc.right, cond, sc.gt_max, s)


def evaluate(
    data_dir: str | Path,
    method: str,
    *,
    bubbles: bool = False,
    scenes: Sequence[str] | None = None,
    seed: int = 0,
    progress: Callable[[str], None] | None = None,
) -> EvalReport:
    """Score ``method`` on every scene below ``data_dir`` (or only the named ``scenes``,
    names like ``"middlebury2003/cones"``). ``progress`` gets one line per scene."""
    base, _, arg = method.partition(":")
    if base not in METHODS or (arg and base not in LEARNED):
        raise ConfigError("method", f"unknown {method!r}; known: {', '.join(METHODS)}")
    paths = _select(find_scenes(data_dir), scenes, data_dir)
    factory = (BUBBLE_METHODS.get(method) if bubbles else None) or METHODS[base]
    spec = _ours_learned(arg, *LEARNED[base]) if arg else factory()
    say = progress or (lambda _msg: None)
    rows: list[Row] = []
    cells: list[tuple[str, int, Row]] = []  # (condition name, seed, row)
    warm = not spec.warmup
    for i, path in enumerate(paths):
        sc = load_scene(path)
        fn = spec.build(sc.shape, sc.max_disp)
        if not warm:
            fn(to_grey(sc.left), to_grey(sc.right))
            warm = True
        run = partial(_run, fill=spec.fill, max_run=spec.fill_max_run, median=spec.fill_median)
        if not bubbles:
            row = run(sc, fn, sc.left, sc.right, sc.name)
        else:
            per: list[Row] = []
            for cond, s, lb, rb, cov, bub in bubbled_pairs(sc, seed):
                per.append(run(sc, fn, lb, rb, sc.name, float(np.mean(cov)), bubble=bub))
                cells.append((str(cond.name), s, per[-1]))
            row = _mean_row(sc.name, per, max_disp=sc.max_disp, n_gt=per[0].n_gt)
        rows.append(row)
        say(
            f"[{i + 1}/{len(paths)}] {sc.name}: bad2 {100 * row.bad_2:.2f}% "
            f"density {100 * row.density:.1f}% {row.runtime_s:.3f}s"
        )
    names = list(dict.fromkeys(c for c, _, _ in cells))  # the conditions, in their order
    return EvalReport(
        method=method,
        settings=spec.settings,
        data_dir=str(Path(data_dir).resolve()),
        bubbles=bubbles,
        seed=seed,
        rows=rows,
        mean=_mean_row("mean", rows),
        conditions=[_mean_row(n, [r for c, _, r in cells if c == n]) for n in names],
        cells=[{"condition": c, "seed": s, **asdict(r)} for c, s, r in cells],
        created=datetime.now(timezone.utc).isoformat(timespec="seconds"),
    )


def render_table(report: EvalReport) -> str:
    """Plain-text table: one line per scene, then the mean (and per-condition means).

    Columns: bad-1/bad-2 (% of GT-valid pixels), bad-2 on non-occluded pixels, density (%),
    mean abs error (px), matcher time (s) and, in bubble runs, mean bubble opacity (%) and
    the share of bubble-covered pixels matched at the bubble's own disparity (%).
    """
    cov = report.bubbles

    def head(first: str) -> list[str]:
        h = (
            f"{first:<28} {'bad1%':>7} {'bad2%':>7} {'b2noc%':>7} {'dens%':>6} {'MAE':>6} "
            f"{'s':>7}" + (f" {'bubl%':>6} {'atbub%':>7}" if cov else "")
        )
        return [h, "-" * len(h)]

    title = f"{report.method}  ({'bubbles, mean over conditions' if cov else 'clean'})"
    lines = [title, *head("scene"), *(_fmt(r, cov) for r in report.rows)]
    lines += [lines[2], _fmt(report.mean, cov)]
    if report.conditions:
        lines += ["", *head("condition (mean over scenes)")]
        lines += [_fmt(r, cov) for r in report.conditions]
    lines.append("b2noc: bad-2 on non-occluded pixels, mean over scenes with a mask only")
    return "\n".join(lines)


def _run(
    sc: Scene,
    fn: DisparityFn,
    left: np.ndarray,
    right: np.ndarray,
    name: str,
    coverage: float | None = None,
    fill: bool = False,
    max_run: int = 0,
    median: int = 0,
    bubble: np.ndarray | None = None,
) -> Row:
    gl, gr = to_grey(left), to_grey(right)
    t0 = time.perf_counter()
    disp = fn(gl, gr)
    dt = time.perf_counter() - t0
    raw: dict[str, float | None] = {}
    if fill:
        from edge.stereo.postprocess import MedianFilter, fill_invalid

        r = score(disp, sc.gt)
        bad_v = bad_fraction(disp, sc.gt, 2.0, mask=np.isfinite(disp))  # among valid pixels
        raw = {"bad_2_raw": r.bad_2, "density_raw": r.density, "bad_2_valid": bad_v}
        t1 = time.perf_counter()
        disp = np.array(disp, np.float32)  # the matcher's buffer stays as it returned it
        fill_invalid(disp, max_run)
        if median:
            disp = MedianFilter(disp.shape, median)(disp)
        dt += time.perf_counter() - t1
    s = score(disp, sc.gt, sc.mask_nonocc)
    return Row(
        name=name,
        bad_1=s.bad_1,
        bad_2=s.bad_2,
        density=s.density,
        mean_abs_err=s.mean_abs_err,
        runtime_s=dt,
        bad_2_nonocc=s.bad_2_nonocc,
        max_disp=sc.max_disp,
        n_gt=s.n_gt,
        coverage=coverage,
        at_bubble=None if bubble is None else bubble_match_share(disp, sc.gt, bubble),
        **raw,
    )


def _mean_row(
    name: str, rows: Sequence[Row], max_disp: int | None = None, n_gt: int | None = None
) -> Row:
    """Unweighted mean over ``rows``; NaN/None entries are left out (NaN if none remain)."""

    def avg(key: str) -> float | None:
        vals = [getattr(r, key) for r in rows]
        vals = [v for v in vals if v is not None and math.isfinite(v)]
        return float(np.mean(vals)) if vals else None

    means = {k: avg(k) for k in _METRICS}
    return Row(
        name=name,
        **{k: (float("nan") if v is None else v) for k, v in means.items()},
        bad_2_nonocc=avg("bad_2_nonocc"),
        max_disp=max_disp,
        n_gt=n_gt,
        coverage=avg("coverage"),
        bad_2_raw=avg("bad_2_raw"),
        density_raw=avg("density_raw"),
        bad_2_valid=avg("bad_2_valid"),
        at_bubble=avg("at_bubble"),
    )


def _select(paths: list[Path], names: Sequence[str] | None, data_dir: str | Path) -> list[Path]:
    if not paths:
        raise InputError(f"{data_dir}: no scene folders (with meta.json) found")
    if names is None:
        return paths
    by_name = {scene_name(p): p for p in paths}
    missing = [n for n in names if n not in by_name]
    if missing:
        raise ConfigError("scenes", f"not found below {data_dir}: {', '.join(missing)}")
    return [by_name[n] for n in names]


def _fmt(r: Row, cov: bool = False) -> str:
    def pct(v: float | None) -> str:
        return "-" if v is None or not math.isfinite(v) else f"{100 * v:.2f}"

    mae = "-" if not math.isfinite(r.mean_abs_err) else f"{r.mean_abs_err:.3f}"
    line = (
        f"{r.name:<28} {pct(r.bad_1):>7} {pct(r.bad_2):>7} {pct(r.bad_2_nonocc):>7} "
        f"{pct(r.density):>6} {mae:>6} {r.runtime_s:>7.3f}"
    )
    return line + (f" {pct(r.coverage):>6} {pct(r.at_bubble):>7}" if cov else "")


def _denan(x: Any) -> Any:
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _denan(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_denan(v) for v in x]
    return x
