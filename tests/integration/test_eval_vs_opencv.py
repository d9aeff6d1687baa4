"""Ours against OpenCV MODE_HH (its best swept settings) on two shared scenes, same test."""

from __future__ import annotations

import pytest

from edge.eval.runner import evaluate

SCENES = ["middlebury2003/cones", "middlebury2006/Rocks1"]


@pytest.mark.parametrize("bubbles", [False, True])
def test_ours_no_worse_than_opencv_hh(shared_stereo, bubbles) -> None:
    ours = evaluate(shared_stereo, "ours", scenes=SCENES, bubbles=bubbles)
    hh = evaluate(shared_stereo, "opencv-hh", scenes=SCENES, bubbles=bubbles)
    assert [r.name for r in ours.rows] == SCENES
    assert ours.mean.bad_2 <= hh.mean.bad_2, (ours.mean, hh.mean)
    assert 0 < ours.mean.bad_2 < 0.5
