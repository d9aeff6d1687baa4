"""edge.measure.frame's ``split`` flag: a silhouette cut in two by a hole in the disparity
(bubbles in front of the fish) is flagged; a whole one, or a coarse seed spilling onto the
background, is not; the flag keeps the frame out of its target's value."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from edge.core.config import MeasureConfig
from edge.core.errors import ConfigError
from edge.measure.frame import (
    FLAG_SPLIT,
    FLAGS,
    measure_frame,
    refine_layer,
    split_share,
)
from edge.measure.track import summarise
from tests.unit.measure.test_measure_frame import CAM, CFG, F, ellipse_mask, scene

A, Z = 150.0, 1.0  # a fish 300 px long at 1 m


def _fish() -> tuple[np.ndarray, np.ndarray]:
    mask = ellipse_mask(320, 240, A, 40)
    return mask, scene(mask, Z)


def _hole(disp: np.ndarray, x0: int, x1: int) -> np.ndarray:
    """Bubbles across the fish at columns x0..x1: no disparity there."""
    out = disp.copy()
    out[150:330, x0:x1] = np.nan
    return out


def test_whole_fish_is_not_split() -> None:
    mask, disp = _fish()
    (m,) = measure_frame(disp, mask, CAM, CFG)
    assert FLAG_SPLIT not in m.flags and m.ok
    assert m.length_m == pytest.approx(2 * A * Z / F, rel=0.01)


def test_fish_cut_by_a_hole_is_split_and_short() -> None:
    mask, disp = _fish()
    cut = _hole(disp, 380, 396)  # the tail's 74 px beyond it: a part of the fish
    (m,) = measure_frame(cut, mask, CAM, CFG)
    assert FLAG_SPLIT in m.flags and not m.ok
    assert m.flags == tuple(f for f in FLAGS if f in m.flags)  # FLAGS' order
    assert m.length_m < 0.85 * 2 * A * Z / F  # what the flag is for: the part is short
    # the share: the tail beyond the hole against the silhouette measured
    layer = refine_layer(mask > 0, cut, CFG)
    assert layer is not None
    share = split_share(mask > 0, *layer, m.ends_px)
    assert 0.1 < share < 0.5
    # a threshold above that share leaves it unflagged (the setting is what decides)
    hi = dataclasses.replace(CFG, split_share=share + 0.01)
    (m2,) = measure_frame(cut, mask, CAM, hi)
    assert FLAG_SPLIT not in m2.flags


def test_hole_across_the_axis_beside_it_is_not_split() -> None:
    """Other parts of the layer beside the silhouette (across its axis, not beyond its ends)
    do not count: a fin cut off is not half a fish."""
    mask, disp = _fish()
    fin = ellipse_mask(320, 300, 40, 20)  # below the body, on its layer, in the seed
    seed = np.maximum(mask, fin)
    d = disp.copy()
    d[fin > 0] = disp[240, 320]
    d[283:294, 250:390] = np.nan  # a gap cuts the fin's lower part off
    layer = refine_layer(seed > 0, d, CFG)
    assert layer is not None
    cut_off = (layer[0] > 0) & (layer[0] != layer[1]) & (seed > 0)
    assert cut_off.sum() > 0.05 * (layer[0] == layer[1]).sum()  # would count if beyond an end
    (m,) = measure_frame(d, seed, CAM, CFG)
    assert FLAG_SPLIT not in m.flags


def test_coarse_seed_on_the_background_is_not_split() -> None:
    """The U-Net's seed spills past the ends onto the background (another depth): not the
    target's layer, not a split."""
    _, disp = _fish()
    seed = ellipse_mask(320, 240, A + 60, 55)
    (m,) = measure_frame(disp, seed, CAM, CFG)
    assert FLAG_SPLIT not in m.flags and m.ok
    assert m.length_m == pytest.approx(2 * A * Z / F, rel=0.01)


def test_split_frames_are_left_out_of_the_target() -> None:
    mask, disp = _fish()
    (whole,) = measure_frame(disp, mask, CAM, CFG)
    (part,) = measure_frame(_hole(disp, 380, 396), mask, CAM, CFG)
    (s,) = summarise([(1, 0, whole), (1, 1, part), (1, 2, whole)])
    assert s.n_frames == 3 and s.n_used == 2
    assert s.length.value == pytest.approx(whole.length_m)


def test_split_share_setting_is_checked() -> None:
    with pytest.raises(ConfigError, match=r"measure\.split_share"):
        MeasureConfig(split_share=0.0)
