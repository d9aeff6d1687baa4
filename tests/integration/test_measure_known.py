"""Issue 28 item 4 beyond the plain rig: a fish split by bubbles on the rendered rig is
flagged ``split`` (and a whole one is not), and on a real pair with ground truth
(Middlebury 2014 Adirondack, a validation scene) the same mask measured from the GT
disparity and from the default stereo's gives about the same extent."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from edge.core.config import Config
from edge.eval.datasets import load_scene
from edge.eval.sizes import measure_pair, object_mask, read_middlebury_calib
from edge.infer import SessionConfig, load_model
from edge.infer.segment import Segmenter
from edge.measure.frame import FLAG_SPLIT, MeasureCamera, measure_frame
from edge.runtime.compose import build_pipeline
from edge.sim.rig import SimRig
from edge.stereo.postprocess import to_grey_into

SIZE = (480, 640)
CFG = Config()


def _grey(img: np.ndarray) -> np.ndarray:
    if img.ndim == 2:
        return img
    out = np.empty(img.shape[:2], np.uint8)
    to_grey_into(np.ascontiguousarray(img), out)
    return out


def test_bubbles_splitting_the_fish_are_flagged() -> None:
    """bench.measure's cell (0.95 m, tilt 0, bubbles) fish seed 1006: at frame 8 bubbles cut
    the silhouette and the part measured is ~0.6 of the fish (measured: 0.616, flagged
    split); frames 0-6 are whole (within 5 %, not split)."""
    h, w = SIZE
    seed, rng_m = 1006, 0.95
    length = float(np.random.default_rng(seed).uniform(0.3, 0.5)) * rng_m / 0.9
    rig = SimRig(SIZE, seed=seed, bubbles=True, depth_range_m=(rng_m - 0.05, rng_m + 0.05),
                 target_length_m=length, target_tilt_deg=0.0)  # fmt: skip
    pipe = build_pipeline(dataclasses.replace(CFG.stereo, segment=False), SIZE)
    seg = Segmenter(load_model(CFG.stereo.seg_model), SIZE, SessionConfig(threads=2))
    cam = MeasureCamera(rig.focal_px, (w - 1) / 2, (h - 1) / 2, rig.baseline_m)
    got = {}
    for i in (0, 2, 4, 6, 8):  # in order: the pipeline's feedback as in the bench
        fr = rig.frame(i)
        disp = pipe.process(fr.left, fr.right)
        found = measure_frame(disp, seg(_grey(fr.left)), cam, CFG.measure)
        assert found, f"frame {i}: nothing measured"
        got[i] = (found[0], rig.true_length_m(i))
    m, true = got[8]
    assert m.length_m < 0.8 * true  # half a fish ...
    assert FLAG_SPLIT in m.flags and not m.ok  # ... flagged, so left out of the target
    whole = [(m, t) for i, (m, t) in got.items() if i != 8 and not m.flags]
    assert len(whole) >= 2  # unflagged whole frames exist, and they are not split
    for m, t in whole:
        assert m.length_m == pytest.approx(t, rel=0.05)


def test_real_pair_gt_and_ours_measure_the_same_extent(shared_stereo: Path) -> None:
    """Adirondack (validation): the fixed rule's object (the chair), measured with the same
    mask from GT and from the default stereo (whole frame): 1.089 and 1.063 m measured."""
    scene_dir = shared_stereo / "middlebury2014" / "Adirondack"
    sc = load_scene(scene_dir)
    cal = read_middlebury_calib(scene_dir / "calib.txt")
    assert cal.baseline_m == pytest.approx(0.176252) and cal.doffs_px == pytest.approx(53.271)
    mask = object_mask(sc.gt)
    assert mask is not None and 0.05 < mask.mean() < 0.25
    pipe = build_pipeline(dataclasses.replace(CFG.stereo, segment=False), sc.gt.shape)
    left, right = (np.ascontiguousarray(x[..., ::-1]) if x.ndim == 3 else x
                   for x in (sc.left, sc.right))  # fmt: skip
    ours = pipe.process(left, right).copy()
    gt_m, ours_m = measure_pair(sc.gt, ours, mask, cal)
    assert gt_m is not None and ours_m is not None
    # the GT's extent: the chair is about a metre across at ~2 m (Z = f B / (d + doffs))
    assert 0.8 < gt_m.length_m < 1.4 and 1.5 < gt_m.range_m < 3.0
    assert ours_m.length_m == pytest.approx(gt_m.length_m, rel=0.05)
