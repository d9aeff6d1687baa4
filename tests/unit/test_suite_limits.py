"""The suite's own limits (pyproject.toml's [tool.pytest.ini_options]): a hung test fails
the run instead of holding it, and the realtime marker is declared."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


def test_the_limit_is_set_and_the_realtime_marker_declared(request: pytest.FixtureRequest) -> None:
    cfg = request.config
    assert cfg.pluginmanager.hasplugin("timeout"), "pip install -e '.[test]' (pytest-timeout)"
    assert float(cfg.getini("timeout")) == 900.0 and cfg.getini("timeout_method") == "thread"
    assert any(m.startswith("realtime:") for m in cfg.getini("markers"))


def test_a_hung_test_fails_with_its_stack(tmp_path: Path) -> None:
    """A test blocked in a C call (time.sleep, the GIL released) under the repository's own
    options, the limit lowered to 2 s: the run ends, failed, with the stack of the hang."""
    hang = tmp_path / "test_hang.py"
    hang.write_text("import time\n\n\ndef test_hangs():\n    time.sleep(120)\n")
    res = subprocess.run(
        [sys.executable, "-m", "pytest", "-c", str(REPO / "pyproject.toml"), "--rootdir",
         str(tmp_path), "-p", "no:cacheprovider", "-o", "timeout=2", str(hang)],
        cwd=tmp_path, capture_output=True, text=True, timeout=100,  # < the 120 s sleep
    )  # fmt: skip
    out = res.stdout + res.stderr
    assert res.returncode != 0, out
    assert "Timeout" in out and "test_hang.py" in out and "time.sleep(120)" in out, out
