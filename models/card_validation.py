"""Write validation figures from an accuracy run into the model cards.

    .venv/bin/python -m bench.accuracy --validation --methods ours ours-cnn:msnet1 \\
        ours-cnn:msnet1_trans ours-cnn:msnet2 ours-cnn:msnet3 ours-cnn:msnet3_trans opencv-hh \\
        --json bench/results/ablation.json
    .venv/bin/python -m models.card_validation bench/results/ablation.json

Each ``ours-cnn:NAME`` run of the results file sets ``validation.<clean|bubbles>`` of
``models/NAME.json``: mean bad-2.0 / bad-1.0 / density / MAE of CNN cost + SGM (fill on)
over the validation scenes, per scene, the census + SGM and OpenCV MODE_HH figures of the
same run beside it, and the command. Only the card changes; the ONNX file and its sha256
stay as they are.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

MODELS = Path(__file__).resolve().parent


def _summary(run: dict[str, Any]) -> dict[str, Any]:
    m = run["mean"]
    return {
        "bad_2": m["bad_2"],
        "bad_1": m["bad_1"],
        "density": m["density"],
        "mean_abs_err": m["mean_abs_err"],
        "per_scene_bad_2": {r["name"]: r["bad_2"] for r in run["scenes"]},
    }


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1:
        print(__doc__)
        return 2
    doc = json.loads(Path(args[0]).read_text(encoding="utf-8"))
    by_kind: dict[str, dict[str, dict[str, Any]]] = {}
    for run in doc["runs"]:
        kind = "bubbles" if run["bubbles"] else "clean"
        by_kind.setdefault(kind, {})[run["method"]] = run
    for kind, runs in by_kind.items():
        refs = {k: _summary(runs[k])["bad_2"] for k in ("ours", "opencv-hh") if k in runs}
        for method, run in runs.items():
            if not method.startswith("ours-cnn:"):
                continue
            card_path = MODELS / f"{method.split(':', 1)[1]}.json"
            card = json.loads(card_path.read_text(encoding="utf-8"))
            card.setdefault("validation", {})[kind] = {
                **_summary(run),
                "census_sgm_bad_2": refs.get("ours"),
                "opencv_hh_bad_2": refs.get("opencv-hh"),
                "scenes": [r["name"] for r in run["scenes"]],
                "command": run.get("command"),
                "metric": "bad-2.0 over GT-valid pixels, invalid counts as bad; fill on",
            }
            card_path.write_text(json.dumps(card, indent=1) + "\n", encoding="utf-8")
            print(f"{card_path.name}: {kind} bad-2 {100 * run['mean']['bad_2']:.2f}%")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
