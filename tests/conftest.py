"""Shared fixtures: where the shared data lives (a sibling of the repository)."""

from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = REPO.parent / "shared" / "data"
SAMPLE = REPO / "edge" / "data" / "middlebury2003_cones"


@pytest.fixture
def shared_stereo() -> Path:
    """../shared/data/stereo, or skip (a user's clone has no shared/)."""
    path = SHARED_DATA / "stereo"
    if not path.is_dir():
        pytest.skip("../shared/data/stereo not present (CI always has it)")
    return path
