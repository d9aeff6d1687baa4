"""The benchmarks of BENCHMARKS.md, one registry: list, run one, run the default set, or all quick.

Every benchmark here backs a row of BENCHMARKS.md; each is a module of the ``bench`` package
run from the repo root as ``python -m bench.NAME`` (no ``sys.path`` patch: ``-m`` puts the
current folder, the repo root, on the path; ``edge`` and ``models`` come from the editable
install). The tuning tools whose output ships (OpenCV's settings, the penalties, the checks,
the levels) are in ``bench/tune/`` and registered here too, under ``tune.NAME``.

    .venv/bin/python -m bench.run --list            # names, what each measures, its quick args
    .venv/bin/python -m bench.run NAME [ARGS...]    # one benchmark, ARGS as its own --help
    .venv/bin/python -m bench.run                   # make bench: speed, memory, CNN speed,
                                                    # accuracy (--only, --data-dir, --runs)
    .venv/bin/python -m bench.run --quick [NAME...] # every benchmark (or those) in a small,
                                                    # fast mode: CI's smoke run

The default set runs one after another (never in parallel: speed and memory measurements need
the cores and RAM to themselves), each in its own process, writes ``bench/results/<name>.json``
and prints all tables again at the end. ``--quick`` runs each registered benchmark in its own
process with its quick arguments (a frame or two, one scene, one round: seconds each, figures
meaningless), results in a temporary folder (``bench/results`` untouched), and exits non-zero
if any fails. Each quick entry is the benchmark's own command line with small arguments, so
what CI runs is the code the figures come from.
"""

from __future__ import annotations

import argparse
import json
import shlex
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
RESULTS = REPO / "bench" / "results"
OUT = "{out}"  # in ``quick``: replaced by a file in the quick run's temporary folder


@dataclass(frozen=True)
class Bench:
    """A registered benchmark: its module (``bench.<module>``), the BENCHMARKS.md section it
    backs, and the arguments of its quick mode (``{out}`` = a temporary output path)."""

    module: str
    backs: str
    quick: tuple[str, ...]
    default: bool = False  # in ``make bench`` (the default set)

    def command(self, args: Sequence[str]) -> list[str]:
        return [sys.executable, "-m", f"bench.{self.module}", *args]


# name -> benchmark; the default set (make bench) first, in its order
# fmt: off
BENCHES: dict[str, Bench] = {
    "speed": Bench(
        "speed", "Speed: ours against OpenCV StereoSGBM",
        ("--size", "640x480x128", "--runs", "1", "--calls", "1", "--warmup", "1",
         "--json", OUT), default=True),
    "memory": Bench(
        "memory", "Memory: peak RSS at 1024x768x256",
        ("--cases", "baseline", "ours-8", "--json", OUT), default=True),
    "cnn_speed": Bench(
        "cnn_speed", "Learned cost: speed of the CNN path at 640x480x128",
        ("--calls", "1", "--warmup", "1", "--json", OUT), default=True),
    "accuracy": Bench(
        "accuracy", "Accuracy on ../shared/data/stereo, clean and with bubbles",
        ("--methods", "ours", "opencv-hh", "--scenes", "middlebury2014/Adirondack",
         "--json", OUT), default=True),
    "runtime": Bench(
        "runtime", "`auv-edge run`: frames/s, per-stage latency, peak RSS",
        ("--frames", "12", "--clip", "2", "--opencv-frames", "1", "--width", "320",
         "--height", "240", "--max-disp", "64", "--json", OUT)),
    "levels": Bench(
        "levels", "Issue 26: cost per level",
        ("--frames", "6", "--clip", "2", "--width", "320", "--height", "240", "--max-disp", "64",
         "--json", OUT)),
    "window_exact": Bench(
        "window_exact", "Issue 16: the target window against the whole frame",
        ("--conditions", "0", "--scenes", "1", "--json", OUT)),
    "calibration": Bench(
        "calibration", "Calibration behind a flat port: depth bands vs one calibration",
        ("--size", "480x360", "--poses", "6", "--cache", OUT + ".cache", "--json", OUT)),
    "segment": Bench(
        "segment", "Issue 16: segmentation on real images",
        ("--sizes", "96x128", "--frames", "1", "--calls", "2", "--warmup", "1",
         "--json", OUT)),
    "texture_mesh": Bench(
        "texture_mesh", "Texture recovery and meshes: time per frame",
        ("--repeats", "1", "--meshes", "2", "--json", OUT)),
    "measure": Bench(
        "measure", "Issue 28: the target's length against known sizes (simulated rig)",
        ("--targets", "1", "--frames", "2", "--ranges", "0.75", "--tilts", "0",
         "--bubbles", "off", "--json", OUT)),
    "sizes": Bench(
        "sizes", "Issue 28: known sizes beyond the plain rig (helper sizes28)",
        ("gt", "--scenes", "middlebury2014/Shelves", "--json", OUT)),
    "fsync": Bench(
        "fsync", "Recorder fsync: the cost of a chunk's fsync",
        ("--frames", "2", "--rounds", "1", "--json", OUT)),
    "projector_soak": Bench(
        "projector_soak", "Projector serial line under faults", ("--commands", "50",)),
    "mavlink_flood": Bench(
        "mavlink_flood", "MAVLink flood: the link loop alone",
        ("--self-test", "--rate", "500", "--seconds", "1")),
    "runtime_flood": Bench(
        "runtime_flood", "MAVLink flood: the runtime's frame rate",
        ("--seconds", "2", "--rounds", "1", "--cost", "census", "--json", OUT)),
    "live": Bench(
        "live", "Live view: throughput against the budget, frame rate with a client",
        ("--seconds", "3", "--windows", "1", "--window-s", "2", "--warmup-s", "2")),
    "fleet": Bench(
        "fleet", "Fleet reprocessing: `auv-edge batch` on Ray",
        ("--recordings", "1", "--frames", "2", "--range-frames", "1", "--width", "160",
         "--height", "120", "--max-disp", "32", "--set", "stereo.cost=census",
         "--set", "stereo.segment=false", "--json", OUT)),
    # tuning tools: their output ships (edge/eval/opencv_params.json, edge/pipeline.py's
    # penalties and checks, StereoConfig's levels); a run prints the grid BENCHMARKS.md shows
    "tune.sweep_opencv": Bench(
        "tune.sweep_opencv", "Accuracy: OpenCV's settings (edge/eval/opencv_params.json)",
        ("--modes", "sgbm", "--rounds", "1", "--limit", "1", "--workers", "1", "--out", OUT)),
    "tune.tune_cnn": Bench(
        "tune.tune_cnn", "Issue 15: tuning (training scenes only)",
        ("--cost", "census", "--scenes", "1", "--conditions", "0", "--p1", "10", "--p2", "100",
         "--gamma", "8")),
    "tune.fill_checks": Bench(
        "tune.fill_checks", "Issue 15: checks, confidence and fill",
        ("--scenes", "1", "--conditions", "0", "--methods", "census-uniform", "--json", OUT)),
    "tune.coarse": Bench(
        "tune.coarse", "Issue 26: coarse-to-fine against one level",
        ("--scenes", "1", "--conditions", "0", "--variants", "2", "--cost", "census",
         "--json", OUT)),
}
# fmt: on
DEFAULT = [name for name, b in BENCHES.items() if b.default]


def run_one(name: str, args: Sequence[str]) -> int:
    """``NAME ARGS``: the benchmark's own command line, in its own process."""
    return subprocess.run(BENCHES[name].command(args), cwd=REPO, check=False).returncode


def quick(names: Sequence[str]) -> int:
    """Every named benchmark in its quick mode, one after another; 1 if any failed."""
    failed: list[str] = []
    t_all = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="auv-edge-bench-quick-") as tmp:
        for name in names:
            out = str(Path(tmp) / name.replace(".", "_"))
            args = [a.replace(OUT, out + ".json") if OUT in a else a for a in BENCHES[name].quick]
            cmd = BENCHES[name].command(args)
            print(f"=== {name} (quick): {shlex.join(cmd[1:])}", flush=True)
            t0 = time.perf_counter()
            proc = subprocess.run(
                cmd, cwd=REPO, check=False, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                text=True,
            )  # fmt: skip
            dt = time.perf_counter() - t0
            if proc.returncode:
                failed.append(name)
                print(proc.stdout, end="")
                print(f"=== {name}: FAILED (exit {proc.returncode}) after {dt:.1f}s\n", flush=True)
            else:
                print(f"=== {name}: ok in {dt:.1f}s", flush=True)
    total = time.perf_counter() - t_all
    print(f"quick: {len(names) - len(failed)} of {len(names)} passed in {total:.0f}s"
          + (f"; failed: {' '.join(failed)}" if failed else ""))  # fmt: skip
    return 1 if failed else 0


def default_set(only: Sequence[str], data_dir: Path | None, runs: int | None) -> int:
    """``make bench``: the default set at full size, then every table again."""
    from bench import accuracy, cnn_speed, memory, speed
    from bench._common import load_average

    renderers = {"speed": speed, "memory": memory, "cnn_speed": cnn_speed, "accuracy": accuracy}
    load = load_average()
    if load[0] > 0.5:
        print(f"warning: load average {load[0]:.2f} before starting; timings may be disturbed")
    failed = []
    for name in only:
        args: list[str] = []
        if name == "accuracy" and data_dir:
            args += ["--data-dir", str(data_dir)]
        if name == "speed" and runs:
            args += ["--runs", str(runs)]
        cmd = BENCHES[name].command(args)
        print(f"=== {name}: {' '.join(cmd)}", flush=True)
        t0 = time.perf_counter()
        if subprocess.run(cmd, cwd=REPO, check=False).returncode:
            failed.append(name)
        print(f"=== {name} took {time.perf_counter() - t0:.0f}s\n", flush=True)
    print("=" * 79)
    for name in only:
        path = RESULTS / f"{name}.json"
        if name in failed or not path.is_file():
            print(f"## {name}: FAILED\n")
            continue
        print(f"## {name} ({path.relative_to(REPO)})\n")
        print(renderers[name].render(json.loads(path.read_text(encoding="utf-8"))))
        print()
    return 1 if failed else 0


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in BENCHES:  # NAME ARGS...: the rest is the benchmark's own
        return run_one(argv[0], argv[1:])
    ap = argparse.ArgumentParser(
        prog="python -m bench.run",
        description=(__doc__ or "").splitlines()[0],
        epilog="NAME [ARGS...] runs one benchmark; names: " + " ".join(BENCHES),
    )
    ap.add_argument("--list", action="store_true", help="the registered benchmarks")
    ap.add_argument("--quick", nargs="*", metavar="NAME", default=None,
                    help="every benchmark (or these) in its quick mode; CI runs this")  # fmt: skip
    ap.add_argument("--only", nargs="+", choices=DEFAULT, default=DEFAULT,
                    help="the default set: only these")  # fmt: skip
    ap.add_argument("--data-dir", type=Path, default=None, help="accuracy: scenes folder")
    ap.add_argument("--runs", type=int, default=None, help="speed: repetitions of the run")
    args = ap.parse_args(argv)
    if args.list:
        for name, b in BENCHES.items():
            mark = " (make bench)" if b.default else ""
            print(f"{name:18} python -m bench.{b.module}{mark}\n{'':18} backs: {b.backs}\n"
                  f"{'':18} quick: {shlex.join(b.quick)}")  # fmt: skip
        return 0
    if args.quick is not None:
        unknown = [n for n in args.quick if n not in BENCHES]
        if unknown:
            ap.error(f"unknown benchmark(s): {' '.join(unknown)}")
        return quick(args.quick or list(BENCHES))
    return default_set(args.only, args.data_dir, args.runs)


if __name__ == "__main__":
    raise SystemExit(main())
