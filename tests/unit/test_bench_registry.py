"""bench/: every script is a registered benchmark (or tuning tool) that backs a section of
BENCHMARKS.md, imports without a ``sys.path`` patch, and ``bench.run --quick`` runs them and
fails when one fails. The quick runs here are real processes (the two that need no data)."""

from __future__ import annotations

import ast
import os
import re
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
BENCH = REPO / "bench"
NOT_BENCHMARKS = {"__init__", "_common", "run"}  # the package, its helpers, the registry


def _python(*args: str, timeout: float = 300.0) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}  # no path help
    return subprocess.run(
        [sys.executable, *args], cwd=REPO, env=env, capture_output=True, text=True,
        timeout=timeout, check=False,
    )  # fmt: skip


def _registry() -> dict[str, str]:
    """name -> module of bench/run.py's BENCHES, read from the source (no import)."""
    tree = ast.parse((BENCH / "run.py").read_text(encoding="utf-8"))
    for node in tree.body:
        if isinstance(node, ast.AnnAssign) and getattr(node.target, "id", "") == "BENCHES":
            assert isinstance(node.value, ast.Dict)
            out = {}
            for k, v in zip(node.value.keys, node.value.values, strict=True):
                assert isinstance(k, ast.Constant) and isinstance(v, ast.Call)
                module = v.args[0]
                assert isinstance(module, ast.Constant)
                out[str(k.value)] = str(module.value)
            return out
    raise AssertionError("no BENCHES in bench/run.py")


def _scripts() -> set[str]:
    """Every module under bench/ as ``bench.<module>`` would name it (tune.x for bench/tune)."""
    found = set()
    for path in BENCH.rglob("*.py"):
        rel = path.relative_to(BENCH).with_suffix("")
        if rel.name not in NOT_BENCHMARKS:
            found.add(".".join(rel.parts))
    return found


def test_every_script_is_registered_and_every_entry_exists() -> None:
    reg = _registry()
    assert set(reg.values()) == _scripts()
    assert all(name == module for name, module in reg.items())


def test_every_registered_benchmark_backs_a_row_of_benchmarks_md() -> None:
    text = (REPO / "BENCHMARKS.md").read_text(encoding="utf-8")
    for module in _registry().values():
        path, dotted = f"bench/{module.replace('.', '/')}.py", f"bench.{module}"
        assert path in text or dotted in text, f"{module}: cited nowhere in BENCHMARKS.md"


def test_no_script_patches_sys_path() -> None:
    patch = re.compile(r"sys\.path\.(insert|append|extend)|sys\.path\s*=")
    offenders = [
        str(p.relative_to(REPO)) for p in BENCH.rglob("*.py") if patch.search(p.read_text())
    ]
    assert offenders == []


def test_list_names_every_benchmark_without_pythonpath() -> None:
    res = _python("-m", "bench.run", "--list", timeout=60)
    assert res.returncode == 0, res.stderr
    listed = {line.split()[0] for line in res.stdout.splitlines() if line and line[0] != " "}
    assert listed == set(_registry())


def test_quick_runs_benchmarks_and_leaves_results_alone() -> None:
    results = BENCH / "results"
    before = sorted(results.rglob("*")) if results.exists() else []
    res = _python("-m", "bench.run", "--quick", "fsync", "projector_soak")
    assert res.returncode == 0, res.stdout + res.stderr
    assert "=== fsync: ok" in res.stdout and "=== projector_soak: ok" in res.stdout
    assert "quick: 2 of 2 passed" in res.stdout
    after = sorted(results.rglob("*")) if results.exists() else []
    assert after == before  # quick output goes to a temporary folder


def test_quick_fails_when_a_benchmark_fails() -> None:
    # fsync's quick arguments replaced by one it rejects: a real failing process
    code = (
        "import dataclasses, bench.run as r\n"
        "r.BENCHES['fsync'] = dataclasses.replace(r.BENCHES['fsync'], quick=('--no-such-flag',))\n"
        "raise SystemExit(r.quick(['projector_soak', 'fsync']))\n"
    )
    res = _python("-c", code)
    assert res.returncode == 1, res.stdout + res.stderr
    assert "=== fsync: FAILED" in res.stdout
    assert "=== projector_soak: ok" in res.stdout
    assert "failed: fsync" in res.stdout


def test_one_benchmark_by_name_passes_its_arguments_through() -> None:
    res = _python("-m", "bench.run", "projector_soak", "--help", timeout=60)
    assert res.returncode == 0, res.stderr
    assert "--commands" in res.stdout
