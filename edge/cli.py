"""The ``auv-edge`` command.

    auv-edge stereo LEFT RIGHT -o OUT.pfm --max-disp N [--min-disp M] [--paths 8] [--color OUT.png]
    auv-edge eval DATA_DIR [--method ours|opencv-hh|opencv-sgbm] [--bubbles] [--json OUT]
    auv-edge demo [-o DIR]

Every expected failure (bad input, bad option) is one line on stderr and exit status 2.
A SIGINT or SIGTERM that interrupts a command (``run`` only during its set-up: once running,
it ends cleanly and exits 0) is one line too, and exit status 128 + the signal's number.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import json
import signal
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from edge import __version__
from edge.core.config import StereoConfig
from edge.core.errors import EdgeError, ShapeMismatchError

EXIT_USAGE = 2
# sub-commands that live beside their subsystem (see edge/commands/__init__.py)
COMMAND_MODULES: tuple[str, ...] = (
    "edge.commands.runtime",
    "edge.commands.calibration",
    "edge.commands.log",
    "edge.commands.projector",
    "edge.commands.live",
    "edge.commands.doctor",
    "edge.commands.batch",
    "edge.commands.measure",
)
SAMPLE_DIR = Path(__file__).resolve().parent / "data" / "middlebury2003_cones"


class _Parser(argparse.ArgumentParser):
    """argparse that reports a usage error as one line (and exit status 2)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n")


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {v}")
    return v


def _register_modules(sub: argparse._SubParsersAction) -> None:
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)


_STEREO = StereoConfig()  # the runtime's defaults are the one-pair command's too


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="auv-edge", description="On-board dense 3-D vision for AUVs.")
    p.add_argument("--version", action="version", version=f"auv-edge {__version__}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    s = sub.add_parser("stereo", help="disparity of one rectified pair")
    s.add_argument("left", type=Path, help="left image (PNG, JPG, PPM, PGM; grey or colour)")
    s.add_argument("right", type=Path, help="right image, same size")
    s.add_argument("-o", "--output", type=Path, required=True, help="output PFM (Middlebury)")
    s.add_argument("--max-disp", type=_positive_int, required=True, help="disparities < N")
    s.add_argument("--min-disp", type=_positive_int, default=0, help="smallest disparity")
    s.add_argument("--paths", type=int, choices=(4, 8), default=8, help="SGM paths")
    s.add_argument(
        "--cost", choices=("census", "cnn", "fused"), default=_STEREO.cost,
        help="matching cost (fused: census + the CNN, AD-Census form)",
    )  # fmt: skip
    s.add_argument(
        "--penalties", choices=("uniform", "guided"), default=_STEREO.penalties,
        help="SGM penalties: uniform, or image-guided (MC-CNN's rule)",
    )  # fmt: skip
    s.add_argument("--model", default=None, help="matching network (.onnx or a name in models/)")
    s.add_argument("--segment", action="store_true", help="limit the search to the U-Net target")
    s.add_argument("--seg-model", default=None, help="segmentation network (default models/unet)")
    s.add_argument("--threads", type=int, default=2, help="inference threads")
    s.add_argument("--color", type=Path, help="also write a colour-mapped PNG")
    s.add_argument("--fill", action="store_true", help="fill invalid pixels (dense output)")
    s.add_argument(
        "--median", type=int, choices=(0, 3, 5), default=0,
        help="k x k median of the valid disparities after the checks (0: off)",
    )  # fmt: skip
    s.add_argument(
        "--workspace-mb", type=float, default=_STEREO.workspace_mb,
        help="memory bound of the matcher (MB)",
    )  # fmt: skip
    s.add_argument(
        "--levels", type=int, choices=(0, 1, 2, 3), default=_STEREO.levels,
        help="1: one level; 2 or 3: coarse-to-fine from 1/2 or 1/4 of the size; 0: by the "
        "frame (stereo.levels)",
    )  # fmt: skip

    e = sub.add_parser("eval", help="score a method on scene folders (shared/data/stereo)")
    e.add_argument("data_dir", type=Path)
    e.add_argument(
        "--method",
        default="ours",
        help="ours | ours-median | ours-cnn[:MODEL] | opencv-hh | opencv-sgbm | ours-guided | "
        "ours-cnn-guided[:MODEL] | ours-fused[:MODEL] | ours-fused-guided[:MODEL]",
    )
    e.add_argument("--bubbles", action="store_true", help="overlay the 8 bubble conditions")
    e.add_argument("--scenes", help="comma-separated scene names (dataset/scene)")
    e.add_argument("--seed", type=int, default=0, help="bubble seed")
    e.add_argument("--json", type=Path, help="write the full report as JSON")

    d = sub.add_parser("demo", help="match the built-in sample pair and score it")
    d.add_argument("-o", "--output", type=Path, default=Path("out"), help="output folder")
    _register_modules(sub)
    return p


def _cmd_stereo(args: argparse.Namespace) -> int:
    from edge.formats.images import colorize_disparity, read_image, write_image
    from edge.formats.pfm import write_pfm
    from edge.pipeline import default_params
    from edge.stereo import StereoMatcher

    left = read_image(args.left)
    right = read_image(args.right)
    if left.shape[:2] != right.shape[:2]:
        raise ShapeMismatchError(f"{args.left} and {args.right}", left.shape, right.shape)
    H, W = left.shape[:2]
    if args.max_disp <= args.min_disp:
        raise _usage(f"--max-disp ({args.max_disp}) must exceed --min-disp ({args.min_disp})")
    if args.max_disp - args.min_disp > W:
        raise _usage(f"--max-disp - --min-disp ({args.max_disp - args.min_disp}) exceeds width {W}")
    if args.segment and args.cost == "census":
        raise _usage("--segment needs --cost cnn or fused")
    t0 = time.perf_counter()
    if args.cost != "census" or args.levels != 1:
        from edge.pipeline import DEFAULT_CNN, StereoPipeline

        params = default_params(args.cost, args.penalties)
        pipe = StereoPipeline(
            (H, W),
            args.max_disp,
            args.min_disp,
            cost=args.cost,
            model=args.model or DEFAULT_CNN,
            params=dataclasses.replace(params, fill=args.fill, median=args.median),
            paths=args.paths,
            threads=args.threads,
            workspace_mb=args.workspace_mb,
            segment=args.segment,
            seg_model=args.seg_model,
            levels=args.levels,
        )
        disp = pipe.process(left, right)
    else:
        matcher = StereoMatcher(
            (H, W),
            args.max_disp,
            args.min_disp,
            paths=args.paths,
            params=dataclasses.replace(
                default_params("census", args.penalties), fill=args.fill, median=args.median
            ),
            workspace_mb=args.workspace_mb,
        )
        disp = matcher.compute(left, right)
    dt = time.perf_counter() - t0
    write_pfm(args.output, disp)
    if args.color:
        write_image(args.color, colorize_disparity(disp, args.max_disp))
    valid = float((disp == disp).mean())
    print(f"{args.output}: {W}x{H}, {args.max_disp - args.min_disp} disparities, "
          f"{100 * valid:.1f}% valid, {dt:.2f} s (incl. set-up)")  # fmt: skip
    return 0


def _cmd_eval(args: argparse.Namespace) -> int:
    from edge.eval.runner import evaluate, render_table

    if not args.data_dir.is_dir():
        raise _usage(f"{args.data_dir}: not a folder")
    scenes = [s for s in args.scenes.split(",") if s] if args.scenes else None
    report = evaluate(
        args.data_dir,
        args.method,
        bubbles=args.bubbles,
        scenes=scenes,
        seed=args.seed,
        progress=lambda msg: print(msg, file=sys.stderr, flush=True),
    )
    print(render_table(report))
    if args.json:
        args.json.write_text(json.dumps(report.to_json(), indent=1) + "\n")
    return 0


def _cmd_demo(args: argparse.Namespace) -> int:
    from edge.eval.datasets import load_scene
    from edge.eval.metrics import score
    from edge.formats.images import colorize_disparity, write_image
    from edge.formats.pfm import write_pfm
    from edge.stereo import SGMParams, StereoMatcher

    scene = load_scene(SAMPLE_DIR)
    H, W = scene.shape
    args.output.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    matcher = StereoMatcher((H, W), scene.max_disp, params=SGMParams())
    disp = matcher.compute(scene.left, scene.right, out=None).copy()
    t_first = time.perf_counter() - t0
    t1 = time.perf_counter()
    matcher.compute(scene.left, scene.right)
    t_warm = time.perf_counter() - t1
    dense = StereoMatcher((H, W), scene.max_disp, params=SGMParams(fill=True))
    disp_dense = dense.compute(scene.left, scene.right)
    pfm, png = args.output / "demo_disparity.pfm", args.output / "demo_disparity.png"
    write_pfm(pfm, disp)
    write_image(png, colorize_disparity(disp, scene.max_disp))
    s, sd = score(disp, scene.gt), score(disp_dense, scene.gt)
    print(
        f"sample: {scene.name} {W}x{H}, {scene.max_disp} disparities (Scharstein & Szeliski 2003)"
    )
    print(
        f"first call {t_first:.2f} s (includes Numba JIT or cache load), "
        f"warm call {t_warm * 1e3:.0f} ms"
    )
    print(
        f"bad-2.0 {100 * s.bad_2:.2f}% (invalid counts as bad), density {100 * s.density:.1f}%, "
        f"mean error {s.mean_abs_err:.2f} px over valid pixels"
    )
    print(f"with --fill: bad-2.0 {100 * sd.bad_2:.2f}%, density {100 * sd.density:.1f}%")
    print(f"wrote {pfm} and {png}")  # fmt: skip
    return 0


class _UsageError(EdgeError):
    pass


def _usage(msg: str) -> _UsageError:
    return _UsageError(msg)


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    handler = (
        getattr(args, "handler", None)
        or {
            "stereo": _cmd_stereo,
            "eval": _cmd_eval,
            "demo": _cmd_demo,
        }[args.command]
    )
    try:
        return handler(args)
    except EdgeError as exc:
        print(f"auv-edge {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except OSError as exc:  # e.g. an output folder that does not exist, a full disk
        print(f"auv-edge {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt as exc:  # Ctrl-C, or edge.commands.runtime.Interrupted
        signum = int(getattr(exc, "signum", signal.SIGINT))
        print(f"auv-edge {args.command}: interrupted ({signal.Signals(signum).name})",
              file=sys.stderr)  # fmt: skip
        return 128 + signum


if __name__ == "__main__":
    sys.exit(main())
