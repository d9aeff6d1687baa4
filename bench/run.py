"""Run the benchmarks (``make bench``): speed, memory and accuracy, each in its own process.

Each script writes ``bench/results/<name>.json`` and prints its table; this driver runs them
one after another (never in parallel: speed and memory measurements need the cores and RAM to
themselves) and prints all tables again at the end.

    .venv/bin/python bench/run.py [--only speed memory accuracy] [--data-dir DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from bench import accuracy, cnn_speed, memory, speed  # noqa: E402
from bench._common import RESULTS, load_average  # noqa: E402

BENCHES = {"speed": speed, "memory": memory, "cnn_speed": cnn_speed, "accuracy": accuracy}


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", nargs="+", choices=list(BENCHES), default=list(BENCHES))
    ap.add_argument("--data-dir", type=Path, default=None, help="accuracy: scenes folder")
    ap.add_argument("--runs", type=int, default=None, help="speed: repetitions of the run")
    args = ap.parse_args(argv)

    load = load_average()
    if load[0] > 0.5:
        print(f"warning: load average {load[0]:.2f} before starting; timings may be disturbed")
    failed = []
    for name in args.only:
        cmd = [sys.executable, str(REPO / "bench" / f"{name}.py")]
        if name == "accuracy" and args.data_dir:
            cmd += ["--data-dir", str(args.data_dir)]
        if name == "speed" and args.runs:
            cmd += ["--runs", str(args.runs)]
        print(f"=== {name}: {' '.join(cmd)}", flush=True)
        t0 = time.perf_counter()
        env = {**os.environ, "PYTHONPATH": str(REPO)}
        if subprocess.run(cmd, cwd=REPO, env=env, check=False).returncode:
            failed.append(name)
        print(f"=== {name} took {time.perf_counter() - t0:.0f}s\n", flush=True)
    print("=" * 79)
    for name in args.only:
        path = RESULTS / f"{name}.json"
        if name in failed or not path.is_file():
            print(f"## {name}: FAILED\n")
            continue
        print(f"## {name} ({path.relative_to(REPO)})\n")
        print(BENCHES[name].render(json.loads(path.read_text(encoding="utf-8"))))
        print()
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
