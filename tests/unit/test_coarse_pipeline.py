"""Coarse-to-fine in StereoPipeline (issue 26): levels = 1 is the single level, bit for
bit; levels = 2 on a real pair, in fixed memory, with its frame hint replayed exactly; the
settings' validation."""

from __future__ import annotations

import tracemalloc
from dataclasses import replace

import numpy as np
import pytest

from edge.core.config import ConfigError, StereoConfig
from edge.pipeline import FEATURE_SCALE, FUSED_COST, FrameHint, StereoPipeline, default_params
from edge.sim.rig import SimRig

SHAPE = (240, 320)


@pytest.fixture
def cones(shared_stereo):
    from edge.eval.datasets import load_scene
    from edge.formats.images import to_grey

    sc = load_scene(shared_stereo / "middlebury2003" / "cones")
    return sc, to_grey(sc.left), to_grey(sc.right)


def test_one_level_is_the_single_level_match_bit_for_bit(cones) -> None:
    """levels = 1: the features of the whole frame and one fused match, as before issue 26
    (the composition of main's pipeline, spelt out)."""
    from edge.infer import FeatureExtractor, SessionConfig, load_model
    from edge.stereo import StereoMatcher

    sc, gl, gr = cones
    st = StereoConfig()
    pipe = StereoPipeline(
        sc.shape, sc.max_disp, cost="fused", penalties="uniform", levels=1, tile_rows=None
    )
    assert pipe.coarse is None and pipe.timings.per_level() == {}
    got = pipe.process(gl, gr).copy()
    fx = FeatureExtractor(load_model(st.model), sc.shape, None, SessionConfig(threads=st.threads))
    m = StereoMatcher(
        sc.shape, sc.max_disp, params=default_params("fused"), feature_dim=fx.feature_dim,
        feature_scale=FEATURE_SCALE, fused=FUSED_COST, workspace_mb=st.workspace_mb,
    )  # fmt: skip
    want = m.compute(gl, gr, features=fx(gl, gr))
    assert np.array_equal(got.view(np.uint32), want.view(np.uint32))


def test_two_levels_on_a_real_pair_are_close_to_one_and_allocate_nothing(cones) -> None:
    sc, gl, gr = cones
    g = np.isfinite(sc.gt)
    bad = {}
    for levels in (1, 2):
        pipe = StereoPipeline(sc.shape, sc.max_disp, cost="fused", levels=levels, tile_rows=None)
        d = pipe.process(gl, gr)
        v = g & np.isfinite(d)
        bad[levels] = float((np.abs(d[v] - sc.gt[v]) > 2).mean())
        assert v.sum() > 0.5 * g.sum()
    assert pipe.coarse is not None and pipe.coarse.shape == (sc.shape[0] // 2, sc.shape[1] // 2)
    t = pipe.timings
    assert t.features > 0 and t.coarse_match > 0 and t.ranges > 0 and t.fine > 0
    assert set(t.per_level()) == {"coarse_match", "ranges", "fine"}
    assert bad[2] < bad[1] + 0.05, bad  # bad-2 of the valid pixels
    # the ranges: narrow on most of the frame, never outside the full range
    lo, hi = pipe.coarse.lo, pipe.coarse.hi
    assert lo.min() >= 0 and hi.max() <= sc.max_disp - 1
    assert np.median(hi - lo + 1) <= 2 * pipe.fine_radius + 1
    first = pipe.process(gl, gr).copy()
    tracemalloc.start()
    base = tracemalloc.get_traced_memory()[0]
    for _ in range(3):
        again = pipe.process(gl, gr)
    current, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert np.array_equal(again.view(np.uint32), first.view(np.uint32))
    assert peak - base < 512 * 1024, f"peak {peak - base} bytes traced over 3 frames"
    assert current - base < 64 * 1024


def test_two_levels_replay_a_frame_from_its_hint() -> None:
    """The window's band is the only feedback with two levels too: a frame with its hint on
    a new pipeline gives the sequence's disparity bit for bit."""
    rig = SimRig(SHAPE, seed=1)
    kw = {"cost": "census", "segment": True, "median": 5, "levels": 2}
    seq = StereoPipeline(SHAPE, 64, **kw)  # type: ignore[arg-type]
    hints, disps = [], []
    for i in range(4):
        f = rig.frame(i)
        hints.append(FrameHint(seq.feedback()))
        disps.append(seq.process(f.left, f.right).copy())
    assert hints[3].target_band is not None and hints[3].target_band != (0, 63)
    assert seq.last_window is not None
    alone = StereoPipeline(SHAPE, 64, **kw)  # type: ignore[arg-type]
    f3 = rig.frame(3)
    got = alone.process(f3.left, f3.right, hint=hints[3])
    assert np.array_equal(got.view(np.uint32), disps[3].view(np.uint32))
    d = f3.disparity[f3.mask > 0]
    ok = np.isfinite(got) & (f3.mask > 0)
    assert ok.sum() > 0.5 * d.size
    assert np.mean(np.abs(got[ok] - f3.disparity[ok]) > 2) < 0.05


def test_levels_by_the_frame_are_two_levels_bit_for_bit_here(cones) -> None:
    """levels = 0 (the default) on a shared scene resolves to two levels and matches as an
    explicit two, bit for bit."""
    sc, gl, gr = cones
    got = {}
    for levels in (0, 2):
        pipe = StereoPipeline(sc.shape, sc.max_disp, cost="census", levels=levels)
        assert pipe.levels == 2 and pipe.coarse is not None and pipe.coarse.s == 2
        got[levels] = pipe.process(gl, gr).copy()
    assert StereoConfig().levels == 0
    assert np.array_equal(got[0].view(np.uint32), got[2].view(np.uint32))


def test_the_coarse_settings_are_validated_with_the_key() -> None:
    for kw, key in (
        ({"levels": 4}, "stereo.levels"),
        ({"levels": -1}, "stereo.levels"),
        ({"fine_cost": "sad"}, "stereo.fine_cost"),
        ({"fine_cost": "fused", "cost": "census"}, "stereo.fine_cost"),
        ({"fine_radius": -1}, "stereo.fine_radius"),
        ({"fine_radius": 5, "edge_radius": 3}, "stereo.edge_radius"),
        ({"range_mean_width": 0}, "stereo.range_mean_width"),
        ({"range_max_width": 5, "edge_radius": 4}, "stereo.range_max_width"),
    ):
        with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
            StereoConfig(**kw)  # type: ignore[arg-type]
    st = replace(StereoConfig(), levels=2, fine_radius=3, edge_radius=6, range_max_width=0)
    assert st.levels == 2
    with pytest.raises(ValueError, match="levels"):
        StereoPipeline(SHAPE, 64, cost="census", levels=5)


def test_an_unsure_mask_takes_the_nearest_coarse_surface_as_the_window() -> None:
    """With two levels the whole-frame fallback is rarer: where the mask is unsure (here
    empty), the coarse disparity's nearest coherent surface (the fish, 3-4 % of the frame,
    in front of the background) gives the window and the band; a blank frame (one
    "surface" filling it) still runs the whole frame."""
    rig = SimRig(SHAPE, seed=1)
    pipe = StereoPipeline(SHAPE, 64, cost="census", segment=True, median=5, levels=2)
    empty = np.zeros(SHAPE, np.uint8)
    pipe.segmenter = lambda grey: empty  # type: ignore[assignment]  # an unsure mask
    f = rig.frame(2)
    d = pipe.process(f.left, f.right)
    win = pipe.last_window
    assert win is not None and win.rows * win.cols < 0.5 * SHAPE[0] * SHAPE[1]
    on = f.mask > 0
    assert win.d_lo <= np.percentile(f.disparity[on], 5) <= win.d_hi
    ok = on & np.isfinite(d)
    assert ok.sum() > 0.8 * on.sum()
    assert np.mean(np.abs(d[ok] - f.disparity[ok]) > 2) < 0.02
    assert np.isnan(d[~pipe.coarse.surface_mask.astype(bool)]).all()  # type: ignore[union-attr]
    assert pipe.band.band is None  # an unsure mask teaches the band nothing
    flat = np.full(SHAPE, 128, np.uint8)
    pipe.process(flat, flat)
    assert pipe.last_window is None  # no surface smaller than the frame: the whole frame


def test_fine_ranges_of_the_whole_band_equal_one_level_bit_for_bit(cones) -> None:
    """Radii and a budget that give every pixel the whole band: the two-level pipeline's
    output is the single census level's, bit for bit (the coarse level then only decides
    nothing; the ragged fine level over whole ranges is the full-range matcher)."""
    sc, gl, gr = cones
    D = sc.max_disp
    one = StereoPipeline(sc.shape, D, cost="census", median=5, levels=1)
    want = one.process(gl, gr).copy()
    two = StereoPipeline(sc.shape, D, cost="census", median=5, levels=2, fine_radius=D,
                         edge_radius=D, range_mean_width=D)  # fmt: skip
    got = two.process(gl, gr)
    assert two.coarse is not None and (two.coarse.hi - two.coarse.lo + 1 == D).all()
    assert np.array_equal(got.view(np.uint32), want.view(np.uint32))


def test_the_default_windowed_levels_allocate_nothing_over_frames() -> None:
    """The runtime's path (fused coarse level in the window's blocks, the U-Net, the
    ragged fine level): after the first frames, a run of frames with changing windows
    allocates nothing that lasts and nothing large."""
    rig = SimRig(SHAPE, seed=2)
    pipe = StereoPipeline(SHAPE, 64, segment=True, median=5, levels=2)
    frames = [rig.frame(i) for i in range(6)]
    for f in frames:
        pipe.process(f.left, f.right)
    assert pipe.last_window is not None and pipe.coarse is not None
    assert pipe.coarse.extractor is not None
    tracemalloc.start()
    base = tracemalloc.get_traced_memory()[0]
    wins = set()
    for f in frames:
        pipe.process(f.left, f.right)
        wins.add(pipe.last_window)
    current, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert len(wins) >= 2  # the windows moved
    assert peak - base < 1024 * 1024, f"peak {peak - base} bytes traced over 6 frames"
    assert current - base < 64 * 1024
