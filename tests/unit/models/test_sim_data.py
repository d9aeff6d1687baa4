"""Rendered training pairs: exact disparity where it is known, NaN where the match is hidden,
deterministic by seed, mixed with real pairs in a chosen proportion."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from edge.formats.images import write_image
from edge.sim.frames import BackgroundLibrary, render_frame
from models.sim_data import mix_weights, occluded, sim_pair, sim_pairs
from models.stereo_data import CropSampler, Pair

SIZE = (128, 192)


@pytest.fixture(scope="module")
def lib(tmp_path_factory: pytest.TempPathFactory) -> BackgroundLibrary:
    """Two smooth random RGB 'photos' (no shared data needed)."""
    folder = tmp_path_factory.mktemp("bg")
    rng = np.random.default_rng(5)
    for i in range(2):
        small = rng.integers(0, 256, (12, 16, 3)).astype(np.uint8)
        write_image(folder / f"p{i}.png", cv2.resize(small, (320, 240), cv2.INTER_CUBIC))
    return BackgroundLibrary(folder)


def _warp_error(pair: Pair, shift: float) -> np.ndarray:
    """|right(x - gt - shift, y) - left(x, y)| (grey levels) at every finite-GT pixel."""
    h, w = pair.gt.shape
    grey = [cv2.cvtColor(v, cv2.COLOR_RGB2GRAY).astype(np.float32) for v in (pair.left, pair.right)]
    xs = (np.arange(w, dtype=np.float32)[None, :] - np.nan_to_num(pair.gt) - shift).astype(
        np.float32
    )
    ys = np.ascontiguousarray(np.broadcast_to(np.arange(h, dtype=np.float32)[:, None], (h, w)))
    warped = cv2.remap(grey[1], xs, ys, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    ok = np.isfinite(pair.gt)
    ok[:, :2] = ok[:, -2:] = False
    return np.abs(warped - grey[0])[ok]


@pytest.mark.parametrize("projector_off", [0.0, 1.0])
def test_gt_is_exact_at_every_pixel_it_keeps(lib: BackgroundLibrary, projector_off: float) -> None:
    """No bubbles: the right view warped by the GT onto the left matches it (sensor noise of
    1 grey level and bilinear interpolation aside) at every finite-GT pixel, occlusion
    boundaries included; one pixel off fits much worse."""
    for i in range(3):
        p = sim_pair(11, i, SIZE, bubbles=False, projector_off=projector_off, backgrounds=lib)
        assert ("projector-off" in p.name) == (projector_off == 1.0)
        assert np.isfinite(p.gt).mean() > 0.5
        exact = _warp_error(p, 0.0)
        assert np.median(exact) < 1.2 and exact.mean() < 2.0, (p.name, exact.mean())
        for shift in (-1.0, 1.0):
            assert _warp_error(p, shift).mean() > 1.5 * exact.mean(), (p.name, shift)


def test_hidden_matches_are_nan_and_only_those(lib: BackgroundLibrary) -> None:
    """The GT is the renderer's, NaN exactly where the match leaves the image or a nearer
    surface covers it in the right view (same seed, same draws: the same frame)."""
    p = sim_pair(4, 2, SIZE, bubbles=False, projector_off=0.0, backgrounds=lib)
    rng = np.random.default_rng([4, 2])
    rng.random()  # the projector draw
    fr = render_frame(rng, SIZE, backgrounds=lib, bubbles=None, rgb=True)
    np.testing.assert_array_equal(fr.left, p.left)
    known = np.isfinite(p.gt)
    np.testing.assert_array_equal(p.gt[known], fr.disparity[known])
    x = np.arange(SIZE[1])[None, :]
    hidden = (x - fr.disparity < 0) | occluded(fr.disparity)
    np.testing.assert_array_equal(~known, hidden)
    assert occluded(fr.disparity).any(), "the scene should have an occlusion to test"


def test_occluded_marks_the_band_a_nearer_surface_hides() -> None:
    """Background at 5 px, a block at 15 px over columns 50..79: in the right view the block
    covers columns 35..64, so background left pixels 40..49 (matches 35..44) are hidden."""
    gt = np.full((4, 120), 5.0, np.float32)
    gt[:, 50:80] = 15.0
    occ = occluded(gt)
    assert np.flatnonzero(occ[0]).tolist() == list(range(40, 50))
    assert (occ == occ[0]).all()
    assert not occluded(np.full((4, 120), 5.0, np.float32)).any()


def test_deterministic_by_seed_with_shapes(lib: BackgroundLibrary) -> None:
    a = sim_pairs(3, seed=7, size=SIZE, backgrounds=lib)
    b = sim_pairs(3, seed=7, size=SIZE, backgrounds=lib)
    c = sim_pair(8, 1, SIZE, backgrounds=lib)
    for pa, pb in zip(a, b, strict=True):
        assert pa.name == pb.name
        for k in ("left", "right", "gt"):
            np.testing.assert_array_equal(getattr(pa, k), getattr(pb, k))
        assert pa.left.shape == pa.right.shape == (*SIZE, 3) and pa.left.dtype == np.uint8
        assert pa.gt.shape == SIZE and pa.gt.dtype == np.float32
    one = sim_pair(7, 1, SIZE, backgrounds=lib)  # pair i does not depend on how many are drawn
    np.testing.assert_array_equal(one.left, a[1].left)
    assert not np.array_equal(c.left, a[1].left)
    with pytest.raises(ValueError, match="projector_off"):
        sim_pairs(1, size=SIZE, projector_off=1.5, backgrounds=lib)


def test_mix_weights_give_the_chosen_fraction_of_crops(lib: BackgroundLibrary) -> None:
    sim = sim_pairs(2, seed=1, size=SIZE, backgrounds=lib)
    real = [
        Pair(f"r{i}", s.left, s.right, np.full(SIZE, 3.0, np.float32)) for i, s in enumerate(sim)
    ]
    w = mix_weights(real, sim, 0.3)
    assert w.shape == (4,) and w.sum() == pytest.approx(1.0)
    assert w[2:].sum() == pytest.approx(0.3) and w[0] == pytest.approx(0.35)
    sampler = CropSampler([*real, *sim], h=48, w=64, slack=32, n_pix=64, seed=0, weights=w)
    np.testing.assert_allclose(sampler.prob, w)
    assert mix_weights([], sim, 1.0)[0] > 0
    with pytest.raises(ValueError, match="both kinds"):
        mix_weights([], sim, 0.5)
    with pytest.raises(ValueError, match="one weight"):
        CropSampler(real, weights=[1.0])
