"""The ragged (tSGM) kernel against today's full-band kernel: ns per pixel-disparity.

    .venv/bin/python bench/ragged_speed.py [--size 640x480] [--disp 128] [--rounds 5]

The Adirondack pair resized (``bench._common.load_pair``), census cost, uniform penalties,
8 paths, the matcher's threads (2 on the rig). Matchers are built once and called
round-robin (``--rounds`` timed rounds after one untimed), and each reports the median
of its rounds. Variants: today's kernel over the full band D; the ragged kernel with every
range the full band (w = D); w = 9 everywhere; w random in 5..13; each range centred on
the full-band result (the fine level's case: a range around a surface), clipped into the
band. Timed: the SGM kernel alone (``sgm_strips`` / ``ragged_strips``, costs and WTA
included; the census transform, the range layout and the checks are not), and the whole
``compute`` with the default checks. ns per pixel-disparity = kernel time / (H W w_mean),
of the median round; the fastest round's ratio beside it (the least disturbed by other
load on a shared machine).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

import numba  # noqa: E402
import numpy as np  # noqa: E402

from bench._common import load_average, load_pair, machine, md_table  # noqa: E402
from edge.stereo import RangeBudget, SGMParams, StereoMatcher  # noqa: E402
from edge.stereo import matcher as matcher_module  # noqa: E402


class KernelClock:
    """Wraps the two kernels as the matcher module calls them and records their time."""

    def __init__(self) -> None:
        self.last = 0.0
        for mod, name in ((matcher_module, "sgm_strips"), (matcher_module, "ragged_strips")):
            fn = getattr(mod, name)
            setattr(mod, name, self._wrap(fn))

    def _wrap(self, fn):  # type: ignore[no-untyped-def]
        def timed(*args):  # type: ignore[no-untyped-def]
            t = time.perf_counter()
            fn(*args)
            self.last = time.perf_counter() - t

        return timed


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--size", default="640x480")
    ap.add_argument("--disp", type=int, default=128)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--max-width", type=int, default=33)
    ap.add_argument("--mean-width", type=int, default=12)
    args = ap.parse_args(argv)
    W, H = (int(v) for v in args.size.split("x"))
    D = args.disp
    left, right = load_pair(W, H)
    clock = KernelClock()
    params = SGMParams()
    today = StereoMatcher((H, W), D, params=params, workspace_mb=1024)
    guide = np.nan_to_num(today.compute(left, right), nan=D / 4)
    centre = np.rint(guide).astype(np.int32)
    rng = np.random.default_rng(0)
    widths = {
        "w = 9": np.full((H, W), 9, np.int32),
        "w = 5..13": rng.integers(5, 14, (H, W)).astype(np.int32),
    }
    variants: dict[str, tuple[StereoMatcher, tuple[np.ndarray, np.ndarray] | None, float]] = {
        f"today, D = {D}": (today, None, float(D)),
        f"ragged, w = D = {D}": (
            StereoMatcher((H, W), D, params=params, workspace_mb=1024, ranges=RangeBudget(D, D)),
            (np.zeros((H, W), np.int32), np.full((H, W), D - 1, np.int32)),
            float(D),
        ),
    }
    budget = RangeBudget(args.max_width, args.mean_width)
    for name, w in widths.items():
        lo = np.clip(centre - w // 2, 0, D - w).astype(np.int32)
        hi = (lo + w - 1).astype(np.int32)
        m = StereoMatcher((H, W), D, params=params, ranges=budget)
        variants[f"ragged, {name}"] = (m, (lo, hi), float(w.mean()))
    times: dict[str, list[tuple[float, float]]] = {k: [] for k in variants}
    for r in range(args.rounds + 1):
        for name, (m, rg, _) in variants.items():
            t = time.perf_counter()
            m.compute(left, right, disp_range=rg)
            total = time.perf_counter() - t
            if r:
                times[name].append((clock.last, total))
    rows = []
    base = base_min = None
    for name, (m, _, wm) in variants.items():
        k = float(np.median([a for a, _ in times[name]]))
        kmin = min(a for a, _ in times[name])
        c = float(np.median([b for _, b in times[name]]))
        ns = k / (H * W * wm) * 1e9
        base = base or ns
        ns_min = kmin / (H * W * wm) * 1e9
        base_min = base_min or ns_min
        rows.append([name, f"{wm:.1f}", f"{k * 1e3:.1f}", f"{ns:.2f}", f"{ns / base:.2f}",
                     f"{kmin * 1e3:.1f}", f"{ns_min / base_min:.2f}",
                     f"{c * 1e3:.1f}", f"{m.workspace_bytes / 2**20:.1f}"])  # fmt: skip
    print(f"{W}x{H}, D = {D}, {numba.get_num_threads()} threads, medians of {args.rounds} "
          f"interleaved rounds; load {load_average()}; {machine()['cpu']}")  # fmt: skip
    print(md_table(["variant", "mean w", "kernel ms", "ns / pixel-disp", "vs today",
                    "fastest ms", "fastest vs today",
                    "compute ms", "workspace MB"], rows))  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
