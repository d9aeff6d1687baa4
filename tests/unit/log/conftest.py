"""Fixtures for edge.log tests (helpers live in log_fixtures.py)."""

from __future__ import annotations

import pytest
from fakeclock import FakeClock
from log_fixtures import FrameFactory, synthetic_frame


@pytest.fixture
def make_frame() -> FrameFactory:
    return synthetic_frame


@pytest.fixture
def clock() -> FakeClock:
    return FakeClock(1_000_000_000)
