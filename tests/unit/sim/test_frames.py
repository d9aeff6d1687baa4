"""Tests of edge.sim.frames (and its parts: pattern, targets, water): synthetic stereo frames."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from edge.core.errors import InputError
from edge.formats.images import write_image
from edge.sim.bubbles import PAPER_CONDITIONS
from edge.sim.frames import DEFAULT_BACKGROUNDS, BackgroundLibrary, SimFrame, render_frame
from edge.sim.pattern import make_pattern, project_pattern
from edge.sim.targets import Cutout

cv2.setNumThreads(1)
H, W = 96, 128


@pytest.fixture(scope="module")
def backgrounds(tmp_path_factory: pytest.TempPathFactory) -> BackgroundLibrary:
    """Two smooth random RGB 'photos' in a temporary folder (no shared data needed)."""
    folder = tmp_path_factory.mktemp("bg")
    rng = np.random.default_rng(5)
    for i in range(2):
        small = rng.integers(0, 256, (12, 16, 3)).astype(np.uint8)
        img = cv2.resize(small, (320, 240), interpolation=cv2.INTER_CUBIC)
        write_image(folder / f"photo{i}.png", img)
    (folder / "suim_test_samples").mkdir()
    write_image(folder / "suim_test_samples" / "excluded.png", img)
    return BackgroundLibrary(folder)


def _render(lib: BackgroundLibrary, seed: int = 3, **kw: object) -> SimFrame:
    args: dict[str, object] = {"backgrounds": lib, "bubbles": None, "noise_sigma": 0.0}
    args.update(kw)
    return render_frame(seed, (H, W), **args)  # type: ignore[arg-type]


def _sample_right(right: np.ndarray, disp: np.ndarray) -> np.ndarray:
    """Right view sampled (bilinear) at (x - disp, y) for every left pixel -> float32 (H, W)."""
    h, w = disp.shape
    xs = (np.arange(w, dtype=np.float32)[None, :] - disp).astype(np.float32)
    ys = np.ascontiguousarray(np.broadcast_to(np.arange(h, dtype=np.float32)[:, None], (h, w)))
    return cv2.remap(right.astype(np.float32), xs, ys, cv2.INTER_LINEAR)


def test_shapes_and_dtypes_grey_and_rgb(backgrounds: BackgroundLibrary) -> None:
    fr = _render(backgrounds, bubbles=PAPER_CONDITIONS[0], noise_sigma=1.0)
    assert fr.left.shape == fr.right.shape == (H, W) and fr.left.dtype == np.uint8
    assert (
        fr.mask.shape == (H, W) and fr.mask.dtype == np.uint8 and set(np.unique(fr.mask)) <= {0, 1}
    )
    assert fr.disparity.shape == (H, W) and fr.disparity.dtype == np.float32
    assert np.isfinite(fr.disparity).all() and (fr.disparity > 0).all()
    assert fr.bubble_mask.shape == (H, W) and fr.bubble_mask.any()
    assert fr.focal_px == pytest.approx(0.9 * W) and fr.baseline_m == 0.1
    assert np.allclose(fr.depth_m, fr.focal_px * fr.baseline_m / fr.disparity)
    assert Path(fr.background).parent == backgrounds.root  # the excluded folder is never used
    rgb = _render(backgrounds, rgb=True)
    assert rgb.left.shape == rgb.right.shape == (H, W, 3) and rgb.left.dtype == np.uint8


def test_deterministic_by_seed(backgrounds: BackgroundLibrary) -> None:
    a, b = (render_frame(11, (H, W), backgrounds=backgrounds) for _ in range(2))
    for field in ("left", "right", "mask", "disparity", "bubble_mask"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
    c = render_frame(12, (H, W), backgrounds=backgrounds)
    assert not np.array_equal(a.left, c.left)


def test_mask_marks_exactly_where_the_target_is_drawn(backgrounds: BackgroundLibrary) -> None:
    for seed in (1, 2, 3):
        with_t = _render(backgrounds, seed, n_targets=1, kinds=("fish",))
        without = _render(backgrounds, seed, n_targets=0)
        assert with_t.mask.sum() > 50 and not without.mask.any()
        diff = np.abs(with_t.left.astype(int) - without.left.astype(int))
        near = cv2.dilate(with_t.mask, np.ones((3, 3), np.uint8)).astype(bool)
        assert diff[~near].max() == 0  # the rest of the scene is untouched
        assert np.mean(diff[with_t.mask.astype(bool)] > 2) > 0.5
        # the target is nearer than the background plane, which is where disparity says so
        assert (with_t.disparity[with_t.mask == 1] > with_t.background_disp).all()
        np.testing.assert_array_equal(
            with_t.disparity[with_t.mask == 0], np.float32(with_t.background_disp)
        )


@pytest.mark.parametrize("kind", ["fish", "diver"])
def test_right_view_is_the_left_shifted_by_disparity(
    backgrounds: BackgroundLibrary, kind: str
) -> None:
    fr = _render(backgrounds, 4, n_targets=1, kinds=(kind,))
    inner = cv2.erode(fr.mask, np.ones((5, 5), np.uint8)).astype(bool)
    x = np.broadcast_to(np.arange(W)[None, :], (H, W))
    inner &= x - fr.disparity >= 1
    assert inner.sum() > 30
    left = fr.left.astype(np.float32)
    err = np.abs(_sample_right(fr.right, fr.disparity) - left)[inner]
    assert np.median(err) < 1.0 and err.mean() < 2.0
    # a wrong disparity (by 2 px) does not fit: the check can fail
    wrong = np.abs(_sample_right(fr.right, fr.disparity + 2.0) - left)[inner]
    assert wrong.mean() > 2 * err.mean() + 0.5
    bg = (fr.mask == 0) & (x - fr.disparity >= 1)
    bg &= ~cv2.dilate(fr.mask, np.ones((9, 9), np.uint8)).astype(bool)
    assert np.abs(_sample_right(fr.right, fr.disparity) - left)[bg].mean() < 1.0


def test_bubbles_leave_target_pixels_outside_their_footprint_consistent(
    backgrounds: BackgroundLibrary,
) -> None:
    cond = next(c for c in PAPER_CONDITIONS if c.name == "small-far-low")
    fr = _render(backgrounds, 6, n_targets=1, kinds=("diver",), bubbles=cond)
    assert fr.bubbles == cond and fr.bubble_mask.any()
    clean = _render(backgrounds, 6, n_targets=1, kinds=("diver",))
    free = (fr.mask == 1) & (fr.bubble_mask == 0)
    np.testing.assert_array_equal(fr.left[free], clean.left[free])
    assert not np.array_equal(fr.left[fr.bubble_mask == 1], clean.left[fr.bubble_mask == 1])
    err = np.abs(_sample_right(fr.right, fr.disparity) - fr.left.astype(np.float32))
    assert np.median(err[cv2.erode(free.astype(np.uint8), np.ones((5, 5))).astype(bool)]) < 1.0


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"size": (10, 128)}, "size must be"),
        ({"size": (96.0, 128)}, "size must be"),
        ({"seed": -1}, "seed must be"),
        ({"seed": "1"}, "seed must be"),
        ({"n_targets": 4}, "n_targets"),
        ({"kinds": ("shark",)}, "kinds must be"),
        ({"bubbles": "lots"}, "bubbles must be"),
        ({"baseline_m": 0.0}, "baseline_m must be"),
        ({"noise_sigma": -1.0}, "noise_sigma must be"),
        ({"depth_range_m": (3.0, 1.0)}, "depth_range_m"),
    ],
)
def test_bad_arguments_raise_value_error(
    backgrounds: BackgroundLibrary, kwargs: dict[str, object], message: str
) -> None:
    args: dict[str, object] = {"seed": 0, "size": (H, W), "backgrounds": backgrounds}
    args.update(kwargs)
    seed, size = args.pop("seed"), args.pop("size")
    with pytest.raises(ValueError, match=message):
        render_frame(seed, size, **args)  # type: ignore[arg-type]


def test_missing_or_empty_background_folder_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="background folder not found"):
        render_frame(0, (H, W), backgrounds=tmp_path / "nowhere")
    with pytest.raises(InputError, match="no background images"):
        BackgroundLibrary(tmp_path)


def test_pattern_is_static_and_shifts_with_depth() -> None:
    p = make_pattern((H, W), seed=0)
    assert p.dtype == np.float32 and 0.0 <= p.min() and p.max() <= 1.0
    np.testing.assert_array_equal(p, make_pattern((H, W), seed=0))
    assert not np.array_equal(p, make_pattern((H, W), seed=1))
    assert 0.15 < float((p > 0.5).mean()) < 0.45
    # a plane at 2 m, projector 0.1 m right of the camera, f = 100 px: shift 5 px
    mod = project_pattern(
        p,
        np.full((H, W), 2.0, np.float32),
        focal_px=100.0,
        proj_baseline_m=0.1,
        contrast=1.0,
        ref_depth_m=2.0,
    )
    np.testing.assert_allclose(mod[:, 5:], 1.0 + p[:, :-5] - p.mean(), atol=1e-5)
    np.testing.assert_allclose(mod[:, :5], 1.0)  # outside the projector's field


@pytest.mark.skipif(not DEFAULT_BACKGROUNDS.is_dir(), reason="../shared/data/underwater absent")
def test_default_backgrounds_are_real_photos_without_the_suim_test_set() -> None:
    lib = BackgroundLibrary()
    assert len(lib) >= 50
    assert not any("suim_test_samples" in p.parts or "GTr_A" in p.parts for p in lib.paths)
    fr = render_frame(0, (240, 320))
    assert Path(fr.background).is_relative_to(DEFAULT_BACKGROUNDS)
    assert fr.left.shape == (240, 320)


def test_projector_off_is_the_same_scene_without_the_pattern(
    backgrounds: BackgroundLibrary,
) -> None:
    """Same seed: the same geometry and draws; only the pattern's texture is gone (on the
    targets, where it is strongest, the fine detail the pattern adds drops)."""
    on = _render(backgrounds, 4, n_targets=2, kinds=("fish",))
    off = _render(backgrounds, 4, n_targets=2, kinds=("fish",), projector=False)
    np.testing.assert_array_equal(on.disparity, off.disparity)
    np.testing.assert_array_equal(on.mask, off.mask)
    assert on.background == off.background and on.kinds == off.kinds
    inner = cv2.erode(on.mask, np.ones((5, 5), np.uint8)).astype(bool)
    assert inner.sum() > 30

    def detail(img: np.ndarray) -> float:
        g = img.astype(np.float32)
        return float(np.abs(g - cv2.GaussianBlur(g, (0, 0), 2.0))[inner].mean())

    assert detail(on.left) > 1.2 * detail(off.left)


def _disc_cutout(kind: str = "fish", r: int = 20) -> Cutout:
    """A textured disc of radius ``r`` as a real cut-out would come (photo 96x128)."""
    yy, xx = np.mgrid[0 : 2 * r + 1, 0 : 2 * r + 1]
    alpha = (((yy - r) ** 2 + (xx - r) ** 2) <= r * r).astype(np.float32)
    tex = 0.5 + 0.3 * np.sin(xx / 3.0) * np.cos(yy / 4.0)  # smooth: sub-pixel shifts fit
    rgb = np.stack([tex] * 3, axis=2).astype(np.float32)
    return Cutout(kind, rgb, alpha, (H, W), "disc")  # type: ignore[arg-type]


def test_cutouts_off_renders_the_frames_of_before(backgrounds: BackgroundLibrary) -> None:
    a = _render(backgrounds, 7, n_targets=2)
    b = _render(backgrounds, 7, n_targets=2, cutouts=(), cutout_p=1.0)
    for field in ("left", "right", "mask", "disparity"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field))


def test_a_real_cutout_is_pasted_as_a_stereo_consistent_target(
    backgrounds: BackgroundLibrary,
) -> None:
    cut = _disc_cutout()
    fr = _render(
        backgrounds, 8, n_targets=1, kinds=("fish",), cutouts=[cut], cutout_p=1.0, projector=False
    )
    parametric = _render(backgrounds, 8, n_targets=1, kinds=("fish",), projector=False)
    assert fr.kinds == ("fish",) and not np.array_equal(fr.mask, parametric.mask)
    # the disc keeps the photo's scale (x 0.6-1.4); part of it may leave the image
    area = int(fr.mask.sum())
    assert 0 < area <= np.pi * (1.4 * 20 + 1) ** 2
    ys, xs = np.nonzero(fr.mask)
    if xs.min() > 0 and ys.min() > 0 and xs.max() < W - 1 and ys.max() < H - 1:
        assert area >= np.pi * (0.6 * 20 - 1) ** 2
    assert (fr.disparity[fr.mask == 1] > fr.background_disp).all()
    inner = cv2.erode(fr.mask, np.ones((5, 5), np.uint8)).astype(bool)
    inner &= np.broadcast_to(np.arange(W)[None, :], (H, W)) - fr.disparity >= 1
    err = np.abs(_sample_right(fr.right, fr.disparity) - fr.left.astype(np.float32))[inner]
    assert inner.sum() > 30 and np.median(err) < 1.0
    with pytest.raises(ValueError, match="cutout_p"):
        _render(backgrounds, 8, cutouts=[cut], cutout_p=1.5)
