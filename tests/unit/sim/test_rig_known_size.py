"""SimRig: a fish of a given length and tilt, and its true axis (issue 28)."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from edge.sim.rig import ProceduralBackgrounds, SimRig

SIZE = (120, 160)


def _rig(**kw: object) -> SimRig:
    return SimRig(SIZE, seed=7, bubbles=False, backgrounds=ProceduralBackgrounds(), **kw)  # type: ignore[arg-type]


@pytest.mark.parametrize("length", [0.05, 0.08])
def test_given_length_is_the_rendered_length(length: float) -> None:
    rig = _rig(target_length_m=length, target_tilt_deg=0.0)
    for i in (0, 5, 9):
        # a flat fish: the rendered axis is the length asked for (the billboard's
        # perspective at the frame's position moves it by a few per cent at most)
        assert rig.true_length_m(i) == pytest.approx(length, rel=0.05)
        a = rig.true_axis(i)
        px = a[:, :2] / a[:, 2:] * rig.focal_px + [(SIZE[1] - 1) / 2, (SIZE[0] - 1) / 2]
        m = rig.frame(i).mask
        # both ends on the rendered silhouette's rim (within 2 px of a target pixel)
        near = cv2.dilate(m, np.ones((5, 5), np.uint8))
        for x, y in px:
            if 0 <= x < SIZE[1] and 0 <= y < SIZE[0]:
                assert near[round(y), round(x)]


def test_tilt_is_the_axis_angle_to_the_image_plane() -> None:
    # about the angle asked for: the sprite is a billboard (its pixels scaled by the depth,
    # the depth added), so off the image's centre its perspective adds a few degrees
    rig = SimRig(
        SIZE, seed=7, bubbles=False, backgrounds=ProceduralBackgrounds(),
        depth_range_m=(0.74, 0.76), target_length_m=0.08, target_tilt_deg=30.0,
    )  # fmt: skip
    a = rig.true_axis(3)
    e = (a[1] - a[0]) / np.linalg.norm(a[1] - a[0])
    assert math.degrees(math.asin(abs(e[2]))) == pytest.approx(30.0, abs=8.0)


def test_the_rest_of_the_scene_is_the_seeds() -> None:
    plain, sized = _rig(), _rig(target_length_m=0.05)
    a, b = plain.frame(4), sized.frame(4)
    off = cv2.dilate(((a.mask > 0) | (b.mask > 0)).astype(np.uint8), np.ones((9, 9), np.uint8)) == 0
    assert off.sum() > 0.3 * off.size
    assert np.array_equal(a.left[off], b.left[off])
    assert plain.pose(4) == sized.pose(4)


def test_a_diver_has_no_axis() -> None:
    rig = SimRig(SIZE, seed=7, kind="diver", bubbles=False, backgrounds=ProceduralBackgrounds())
    with pytest.raises(ValueError, match="fish"):
        rig.true_axis(0)
