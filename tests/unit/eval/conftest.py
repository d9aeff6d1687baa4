"""Fixtures for the evaluation-harness tests."""

from __future__ import annotations

from pathlib import Path

import pytest
from eval_synth import write_png8_scene


@pytest.fixture
def png8_scene(tmp_path: Path) -> Path:
    """A synthetic png8 scene at ``tmp_path/data/synth/shift7`` (GT 7 px, 4x encoded)."""
    return write_png8_scene(tmp_path / "data" / "synth" / "shift7")
