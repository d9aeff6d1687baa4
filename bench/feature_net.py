"""The feature net's cost per 640x480 view: ORT graph levels, intra-op threads, int8 QDQ.

For each net given (``--models``) one process builds, once, a session per variant:

- fp32 at ORT's graph optimisation levels BASIC, EXTENDED and ALL (the runtime's), each on
  every ``--threads`` count (intra-op; inter-op 1, sequential, spinning off, no memory
  pattern: ``edge.infer.session.make_session``'s settings but the level);
- int8 static QDQ made here from the fp32 model (``quant_pre_process``, then
  ``quantize_static``: Conv and Relu, per-channel int8 weights, uint8 activations, MinMax
  calibration on ``--calib-frames`` frames of ``SimRig((480, 640), seed=7)``, both views),
  all four convolutions quantised ("int8") or the last one kept in float ("int8-lastfp");
  the local normalisation and the final L2 normalisation stay float either way; level ALL
  (which folds the QDQ pairs into integer kernels).

Every session computes one view (a rendered frame of a different seed, grey / 255, float32
(1, 1, 480, 640)) into an output bound once (IO binding, as ``edge.infer.features`` does).
Variants run round-robin, ``--warmup`` rounds untimed, then ``--rounds`` timed; the table
gives the median ms per view, its ratio to the same net's fp32 ALL row at the most threads
(the runtime's setting), to the first net's, and the per-pixel cosine of the features to that
fp32 row's (median and 1st percentile).

    PYTHONPATH=. .venv/bin/python bench/feature_net.py [--models mcnet11_trans2 mcnet11c16_trans]
"""

from __future__ import annotations

import argparse
import resource
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

import numpy as np  # noqa: E402
import onnxruntime as ort  # noqa: E402

from bench._common import load_average, machine, md_table, write_json  # noqa: E402
from edge.formats.images import to_grey  # noqa: E402
from edge.infer.session import load_model  # noqa: E402
from edge.pipeline import DEFAULT_CNN  # noqa: E402
from edge.sim.rig import SimRig  # noqa: E402

H, W = 480, 640
LEVELS = {
    "BASIC": ort.GraphOptimizationLevel.ORT_ENABLE_BASIC,
    "EXTENDED": ort.GraphOptimizationLevel.ORT_ENABLE_EXTENDED,
    "ALL": ort.GraphOptimizationLevel.ORT_ENABLE_ALL,
}


def view(rig: SimRig, index: int) -> list[np.ndarray]:
    """Both views of a rendered frame as the net's input: grey / 255, float32 (1, 1, H, W)."""
    f = rig.frame(index)
    return [
        (to_grey(v)[None, None] / np.float32(255)).astype(np.float32) for v in (f.left, f.right)
    ]


def quantise(src: Path, out_dir: Path, calib: list[np.ndarray]) -> dict[str, Path]:
    """int8 QDQ copies of ``src``: every Conv ("int8"), and all but the last ("int8-lastfp")."""
    import onnx
    from onnxruntime.quantization import (
        CalibrationDataReader,
        CalibrationMethod,
        QuantFormat,
        QuantType,
        quantize_static,
    )
    from onnxruntime.quantization.shape_inference import quant_pre_process

    class Reader(CalibrationDataReader):  # type: ignore[misc]
        def __init__(self) -> None:
            self.it = iter(calib)

        def get_next(self) -> dict[str, np.ndarray] | None:
            x = next(self.it, None)
            return None if x is None else {"image": x}

    pre = out_dir / f"{src.stem}_pre.onnx"
    quant_pre_process(str(src), str(pre), skip_symbolic_shape=True)
    convs = [n.name for n in onnx.load(str(pre)).graph.node if n.op_type == "Conv"]
    out = {}
    for tag, exclude in (("int8", []), ("int8-lastfp", convs[-1:])):
        path = out_dir / f"{src.stem}_{tag}.onnx"
        quantize_static(
            str(pre), str(path), Reader(), quant_format=QuantFormat.QDQ,
            op_types_to_quantize=["Conv", "Relu"], nodes_to_exclude=exclude, per_channel=True,
            activation_type=QuantType.QUInt8, weight_type=QuantType.QInt8,
            calibrate_method=CalibrationMethod.MinMax,  # its augmented graph keeps only min/max
        )  # fmt: skip
        out[tag] = path
    return out


def session(path: Path, level: str, threads: int) -> ort.InferenceSession:
    so = ort.SessionOptions()
    so.intra_op_num_threads = threads
    so.inter_op_num_threads = 1
    so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    so.graph_optimization_level = LEVELS[level]
    so.log_severity_level = 3
    so.enable_mem_pattern = False
    so.add_session_config_entry("session.intra_op.allow_spinning", "0")
    so.add_session_config_entry("session.inter_op.allow_spinning", "0")
    return ort.InferenceSession(str(path), so, providers=["CPUExecutionProvider"])


def cosine(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Per-pixel cosine of (1, F, H, W) features."""
    num = (a * b).sum(1)
    den = np.sqrt((a * a).sum(1) * (b * b).sum(1))
    return (num / np.maximum(den, 1e-12)).ravel()


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", nargs="+", default=[DEFAULT_CNN])
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--rounds", type=int, default=9)
    ap.add_argument("--warmup", type=int, default=2)
    ap.add_argument("--calib-frames", type=int, default=4, help="frames 0, 4, 8, ... of seed 7")
    ap.add_argument(
        "--json", type=Path, default=None, help="default bench/results/feature_net.json"
    )
    args = ap.parse_args(argv)
    if args.rounds < 5:
        ap.error("--rounds must be >= 5")

    load_before = load_average()
    calib_rig = SimRig((H, W), seed=7)
    calib = [x for i in range(args.calib_frames) for x in view(calib_rig, 4 * i)]
    x = view(SimRig((H, W), seed=3), 5)[0]
    top = max(args.threads)
    ref_key = f"fp32 ALL {top}t"
    variants: dict[tuple[str, str], tuple[ort.InferenceSession, ort.IOBinding, np.ndarray]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        cards = {}
        for name in args.models:
            model = load_model(name)
            cards[name] = {"file": model.path.name, "sha256": model.sha256,
                           "architecture": model.card.get("architecture", {})}  # fmt: skip
            files = {"fp32": model.path, **quantise(model.path, Path(tmp), calib)}
            for kind, path in files.items():
                levels = list(LEVELS) if kind == "fp32" else ["ALL"]
                for level in levels:
                    for th in args.threads:
                        s = session(path, level, th)
                        feat = int(model.card["architecture"]["feat"])
                        y = np.empty((1, feat, H, W), np.float32)
                        io = s.io_binding()
                        io.bind_cpu_input(s.get_inputs()[0].name, x)
                        io.bind_output(s.get_outputs()[0].name, "cpu", 0, np.float32, y.shape,
                                       y.ctypes.data)  # fmt: skip
                        variants[(name, f"{kind} {level} {th}t")] = (s, io, y)
    times: dict[tuple[str, str], list[float]] = {k: [] for k in variants}
    for r in range(args.warmup + args.rounds):
        for key, (s, io, _) in variants.items():
            t0 = time.perf_counter()
            s.run_with_iobinding(io)
            dt = time.perf_counter() - t0
            if r >= args.warmup:
                times[key].append(dt)
    med = {k: float(np.median(v)) * 1e3 for k, v in times.items()}
    first = args.models[0]
    rows = []
    for (name, var), ms in med.items():
        ref = variants[(name, ref_key)][2]
        cos = cosine(variants[(name, var)][2], ref)
        rows.append({
            "model": name, "variant": var, "median_ms": ms,
            "ms_all": [t * 1e3 for t in times[(name, var)]],
            "ratio": ms / med[(name, ref_key)], "ratio_first": ms / med[(first, ref_key)],
            "cos_median": float(np.median(cos)), "cos_p1": float(np.percentile(cos, 1)),
            "cos_min": float(cos.min()),
        })  # fmt: skip
    doc: dict[str, Any] = {
        "machine": machine(),
        "load_avg_before": [round(v, 2) for v in load_before],
        "load_avg_after": [round(v, 2) for v in load_average()],
        "size": [W, H],
        "models": cards,
        "reference": ref_key,
        "rounds": args.rounds,
        "warmup": args.warmup,
        "calib_frames": args.calib_frames,
        "ort": ort.__version__,
        "rows": rows,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    }
    path = write_json("feature_net", doc, args.json)
    print(render(doc))
    print(f"\nwrote {path}")
    return 0


def render(doc: dict[str, Any]) -> str:
    first = next(iter(doc["models"]))
    head = ["net", "variant", "ms / view", f"x {doc['reference']}", f"x {first}'s", "cos median",
            "cos p1"]  # fmt: skip
    fmt = {"median_ms": ".1f", "ratio": ".2f", "ratio_first": ".2f", "cos_median": ".4f",
           "cos_p1": ".4f"}  # fmt: skip
    rows = [
        [r["model"], r["variant"], *(format(r[k], f) for k, f in fmt.items())] for r in doc["rows"]
    ]
    lb, la = doc["load_avg_before"], doc["load_avg_after"]
    return (
        md_table(head, rows, "ll" + "r" * 5)
        + f"\n\n{W}x{H} view, medians of {doc['rounds']} interleaved rounds; ORT {doc['ort']}; "
        f"1-min load {lb[0]:.1f} before, {la[0]:.1f} after; peak RSS {doc['peak_rss_mb']:.0f} MB."
    )


if __name__ == "__main__":
    raise SystemExit(main())
