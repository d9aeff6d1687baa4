"""requires-python is a claim the code keeps: vermin finds nothing newer than it, unguarded."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


def test_code_runs_on_the_oldest_python_claimed() -> None:
    vermin = shutil.which("vermin", path=str(Path(sys.executable).parent))
    if vermin is None:
        pytest.skip("vermin is not installed (pip install -e '.[test]')")
    text = (REPO / "pyproject.toml").read_text()
    m = re.search(r'requires-python = ">=(3\.\d+)"', text)
    assert m, "requires-python not found"
    res = subprocess.run(
        [vermin, f"--target={m.group(1)}-", "--no-tips", "--violations",
         "edge", "firmware_interface", "models"],
        cwd=REPO, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert res.returncode == 0, res.stdout + res.stderr
