"""Accuracy: ``evaluate()`` for ours, opencv-hh and opencv-sgbm, clean and with bubbles.

The same runs as ``auv-edge eval DATA_DIR --method M [--bubbles]``: every scene below the data
folder, unweighted means over scenes (bubble runs: of the mean over the 8 conditions of
``edge.sim.bubbles.PAPER_CONDITIONS``, seed 0, scored against the clean GT). OpenCV uses its
clean-tuned settings on clean images and its bubble-tuned ones with bubbles (``best_params``;
the report's ``params_tuned_on`` says which); ours is filled (dense), and the map before the
fill is scored too ("unfilled": invalid counted as bad, density, bad-2 among valid pixels).

    .venv/bin/python -m bench.accuracy [--data-dir ../shared/data/stereo] [--json OUT]
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from bench._common import BLIND_DIR, DATA_DIR, machine, md_table, write_json
from edge.eval.runner import evaluate

REPO = Path(__file__).resolve().parents[1]

METHODS = ("ours", "opencv-hh", "opencv-sgbm")


def _pct(v: float | None) -> str:
    return "–" if v is None or not math.isfinite(v) else f"{100 * v:.2f}"


def render(doc: dict[str, Any]) -> str:
    """Markdown tables of an accuracy.json document: means, then bubble conditions."""
    rows = []
    for r in doc["runs"]:
        m = r["mean"]
        rows.append(
            [
                r["method"],
                "bubbles" if r["bubbles"] else "clean",
                f"**{_pct(m['bad_2'])}**",
                _pct(m["bad_1"]),
                _pct(m["bad_2_nonocc"]),
                _pct(m["density"]),
                _pct(m.get("bad_2_raw")),
                _pct(m.get("density_raw")),
                _pct(m.get("bad_2_valid")),
                "–" if m["mean_abs_err"] is None else f"{m['mean_abs_err']:.3f}",
                f"{m['runtime_s']:.3f}",
                r["settings"].get("params_tuned_on", "–"),
            ]
        )
    head = ["method", "images", "bad-2 %", "bad-1 %", "bad-2 nonocc %", "density %"]
    head += ["unfilled: bad-2 %", "density %", "bad-2 of valid %", "MAE px"]
    t1 = md_table([*head, "s/pair", "OpenCV params"], rows, "llrrrrrrrrrl")
    bub = [r for r in doc["runs"] if r["bubbles"]]
    if not bub:
        return t1
    names = [c["name"] for c in bub[0]["conditions"]]
    crow = [[n, *(_pct(r["conditions"][i]["bad_2"]) for r in bub)] for i, n in enumerate(names)]
    crow.append(["**mean**", *(f"**{_pct(r['mean']['bad_2'])}**" for r in bub)])
    t2 = md_table(["bad-2 % per bubble condition", *(r["method"] for r in bub)], crow)
    return t1 + "\n\n" + t2


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data-dir", type=Path, default=DATA_DIR)
    ap.add_argument(
        "--methods", nargs="+", default=list(METHODS), help="e.g. ours ours-cnn:msnet3 opencv-hh"
    )
    ap.add_argument(
        "--images", nargs="+", choices=["clean", "bubbles"], default=["clean", "bubbles"]
    )
    ap.add_argument("--json", type=Path, default=None, help="default bench/results/accuracy.json")
    ap.add_argument("--scenes", nargs="+", default=None, help="only these (smoke test)")
    ap.add_argument(
        "--validation", action="store_true", help="only the networks' validation scenes"
    )
    ap.add_argument(
        "--blind", action="store_true",
        help=f"the blind pairs in {BLIND_DIR.relative_to(REPO)} (never trained, tuned or "
        "validated on) instead of --data-dir",
    )  # fmt: skip
    args = ap.parse_args(argv)
    if args.blind:
        args.data_dir = BLIND_DIR
    if args.validation:
        from models.stereo_data import VALIDATION

        args.scenes = list(VALIDATION)

    info = machine()
    runs = []
    t_all = time.perf_counter()
    for images in args.images:
        for method in args.methods:
            t0 = time.perf_counter()
            rep = evaluate(args.data_dir, method, bubbles=images == "bubbles", scenes=args.scenes)
            doc = rep.to_json()
            doc.pop("cells")  # per (scene, condition) rows: in `auv-edge eval --json` if needed
            doc["wall_seconds"] = round(time.perf_counter() - t0, 1)
            cmd = f".venv/bin/auv-edge eval {args.data_dir} --method {method}"
            if args.scenes:
                cmd += " --scenes " + ",".join(args.scenes)
            doc["command"] = cmd + (" --bubbles" if images == "bubbles" else "")
            runs.append(doc)
            print(
                f"{method:<12} {images:<8} bad2 {100 * rep.mean.bad_2:6.2f}% "
                f"density {100 * rep.mean.density:5.1f}% ({doc['wall_seconds']:.0f}s)",
                flush=True,
            )
    out = {
        "machine": info,
        "data_dir": str(args.data_dir.resolve()),
        "wall_seconds": round(time.perf_counter() - t_all, 1),
        "runs": runs,
    }
    path = write_json("accuracy", out, args.json)
    print()
    print(render(out))
    print(f"\nwrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
