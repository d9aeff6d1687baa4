"""Tests of edge.sim.bubbles: the paper's 8 bubble conditions synthesised on stereo pairs."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from edge.sim.bubbles import (
    PAPER_CONDITIONS,
    Bubble,
    BubbleCondition,
    overlay_bubbles,
    overlay_bubbles_with_disparity,
    render_bubbles,
    sample_bubbles,
)

H, W, SCENE_MAX = 375, 450, 55.0  # Middlebury 2003 quarter size, cones


def _texture(seed: int = 0, rgb: bool = True) -> np.ndarray:
    """A smooth random uint8 texture of H x W (x 3)."""
    rng = np.random.default_rng(seed)
    small = rng.integers(0, 256, (H // 15 + 1, W // 15 + 1, 3 if rgb else 1)).astype(np.float32)
    img = np.kron(small, np.ones((15, 15, 1), np.float32))[:H, :W]
    img = np.clip(img + rng.normal(0, 8, img.shape), 0, 255).astype(np.uint8)
    return img if rgb else img[..., 0].copy()


def _cond(name: str) -> BubbleCondition:
    return next(c for c in PAPER_CONDITIONS if c.name == name)


def _sample(name: str, seed: int = 0, scene_max: float = SCENE_MAX) -> list[Bubble]:
    return sample_bubbles((H, W), _cond(name), scene_max, np.random.default_rng(seed))


def test_paper_conditions_are_the_8_distinct_named_combinations() -> None:
    assert len(PAPER_CONDITIONS) == 8
    assert len(set(PAPER_CONDITIONS)) == 8
    combos = {(c.size, c.position, c.density) for c in PAPER_CONDITIONS}
    assert combos == set(itertools.product(("small", "large"), ("near", "far"), ("low", "high")))
    names = [c.name for c in PAPER_CONDITIONS]
    assert len(set(names)) == 8
    assert "large-near-high" in names
    for c in PAPER_CONDITIONS:
        assert c.name == f"{c.size}-{c.position}-{c.density}"


def test_condition_rejects_unknown_values() -> None:
    with pytest.raises(ValueError, match="size"):
        BubbleCondition("medium", "far", "low")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="position"):
        BubbleCondition("small", "middle", "low")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="density"):
        BubbleCondition("small", "far", "none")  # type: ignore[arg-type]


def test_overlay_is_deterministic_for_a_seed_and_differs_across_seeds() -> None:
    left, right = _texture(1), _texture(2)
    cond = _cond("small-far-high")
    a = overlay_bubbles(left, right, cond, SCENE_MAX, seed=7)
    b = overlay_bubbles(left, right, cond, SCENE_MAX, seed=7)
    c = overlay_bubbles(left, right, cond, SCENE_MAX, seed=8)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    assert not np.array_equal(a[0], c[0])
    assert not np.array_equal(a[1], c[1])
    assert _sample("large-near-low", 3) == _sample("large-near-low", 3)


@pytest.mark.parametrize("cond", PAPER_CONDITIONS, ids=lambda c: c.name)
def test_coverage_fraction_is_in_the_density_band(cond: BubbleCondition) -> None:
    left, right = _texture(3), _texture(4)
    band = {"low": (0.02, 0.04), "high": (0.10, 0.18)}[cond.density]
    for seed in range(3):
        _, _, cov = overlay_bubbles(left, right, cond, SCENE_MAX, seed)
        assert cov.dtype == np.float32 and cov.shape == (H, W)
        assert 0.0 <= cov.min() and cov.max() <= 1.0
        frac = float(np.mean(cov >= 0.5))
        assert band[0] <= frac <= band[1], (cond.name, seed, frac)


def test_coverage_grows_from_low_to_high_density() -> None:
    img = _texture(5)
    for size, position in itertools.product(("small", "large"), ("near", "far")):
        fracs = {}
        for density in ("low", "high"):
            cond = BubbleCondition(size, position, density)  # type: ignore[arg-type]
            fracs[density] = np.mean(overlay_bubbles(img, img, cond, SCENE_MAX, 11)[2])
        assert fracs["high"] > 2.5 * fracs["low"], (size, position, fracs)


def test_large_bubbles_have_larger_radius() -> None:
    for position, density in itertools.product(("near", "far"), ("low", "high")):
        small = np.mean([b.radius for b in _sample(f"small-{position}-{density}", 1)]) / W
        large = np.mean([b.radius for b in _sample(f"large-{position}-{density}", 1)]) / W
        assert 0.004 <= small <= 0.012, small
        assert 0.015 <= large <= 0.045, large
        assert large > 2 * small


def test_near_bubbles_have_larger_disparity_than_far_and_than_the_scene() -> None:
    for size, density in itertools.product(("small", "large"), ("low", "high")):
        near = [b.disparity for b in _sample(f"{size}-near-{density}", 2)]
        far = [b.disparity for b in _sample(f"{size}-far-{density}", 2)]
        assert min(far) > SCENE_MAX
        assert max(far) <= 1.3 * SCENE_MAX + 1e-9
        assert min(near) > max(far)
        assert np.mean(near) > 1.3 * SCENE_MAX


def test_bubbles_are_sorted_far_to_near_and_near_ones_are_defocused() -> None:
    bubbles = _sample("small-near-high", 4)
    disps = [b.disparity for b in bubbles]
    assert disps == sorted(disps)
    assert all(b.blur > 0 for b in bubbles)
    assert all(b.blur == 0 for b in _sample("small-far-high", 4))


def test_zero_scene_disparity_still_gives_positive_bubble_disparity() -> None:
    bubbles = _sample("large-far-low", 0, scene_max=0.0)
    assert bubbles and all(b.disparity > 0 for b in bubbles)


def _centroid(before: np.ndarray, after: np.ndarray) -> tuple[float, float]:
    weight = np.abs(after.astype(np.float64) - before.astype(np.float64))
    ys, xs = np.mgrid[: before.shape[0], : before.shape[1]]
    return float((weight * xs).sum() / weight.sum()), float((weight * ys).sum() / weight.sum())


@pytest.mark.parametrize("disparity", [0.0, 12.25, 37.6, 80.0])
def test_right_view_bubble_is_shifted_by_its_disparity(disparity: float) -> None:
    grey = np.full((120, 260), 128, np.uint8)
    bubble = Bubble(x=180.3, y=60.7, radius=9.4, disparity=disparity, alpha=0.9)
    left = render_bubbles(grey, [bubble], view="left")
    right = render_bubbles(grey, [bubble], view="right")
    (xl, yl), (xr, yr) = _centroid(grey, left), _centroid(grey, right)
    assert abs((xl - xr) - disparity) < 0.5
    assert abs(yl - yr) < 0.3
    assert abs(xl - bubble.x) < 2.0 and abs(yl - bubble.y) < 2.0  # the highlight pulls up-left


def test_grey_and_rgb_keep_dtype_and_shape() -> None:
    for rgb in (False, True):
        left, right = _texture(6, rgb), _texture(7, rgb)
        out_l, out_r, cov = overlay_bubbles(left, right, _cond("large-far-high"), SCENE_MAX, 1)
        for out, src in ((out_l, left), (out_r, right)):
            assert out.dtype == np.uint8 and out.shape == src.shape
            assert not np.array_equal(out, src)
        assert cov.dtype == np.float32 and cov.shape == (H, W)
    bubble = Bubble(100.0, 100.0, 8.0, 10.0, 0.8)
    assert render_bubbles(_texture(8, False), [bubble], view="right").shape == (H, W)


def test_inputs_are_not_modified_and_no_bubbles_is_identity() -> None:
    img = _texture(9)
    keep = img.copy()
    overlay_bubbles(img, img, _cond("small-near-high"), SCENE_MAX, 2)
    np.testing.assert_array_equal(img, keep)
    out = render_bubbles(img, [], view="left")
    np.testing.assert_array_equal(out, img)
    assert out is not img


@pytest.mark.parametrize("name", ["small-far-high", "large-near-high"])
def test_pixels_far_from_any_bubble_are_unchanged(name: str) -> None:
    img = _texture(10)
    bubbles = _sample(name, 5)
    out_l, out_r, cov = overlay_bubbles(img, img, _cond(name), SCENE_MAX, 5)
    ys, xs = np.mgrid[:H, :W]
    for view, out in (("left", out_l), ("right", out_r)):
        near_any = np.zeros((H, W), bool)
        for b in bubbles:
            cx = b.x - b.disparity if view == "right" else b.x
            reach = b.radius / np.sqrt(min(b.aspect, 1 / b.aspect)) + 3.0 + 2.0 * b.blur
            near_any |= (xs - cx) ** 2 + (ys - b.y) ** 2 <= reach**2
        assert 0.5 < np.mean(~near_any) < 0.95
        np.testing.assert_array_equal(out[~near_any], img[~near_any])
        if view == "left":
            assert np.all(cov[~near_any] == 0.0)
    np.testing.assert_array_equal(render_bubbles(img, bubbles, view="left"), out_l)
    np.testing.assert_array_equal(render_bubbles(img, bubbles, view="right"), out_r)


def test_near_bubbles_are_drawn_over_far_ones_whatever_the_input_order() -> None:
    img = _texture(11)
    far = Bubble(200.0, 150.0, 14.0, 20.0, 1.0)
    near = Bubble(210.0, 150.0, 10.0, 40.0, 1.0)
    both = render_bubbles(img, [near, far], view="left")
    np.testing.assert_array_equal(both, render_bubbles(img, [far, near], view="left"))
    inner = (slice(145, 156), slice(205, 216))  # where the near bubble is fully opaque
    np.testing.assert_array_equal(both[inner], render_bubbles(img, [near], view="left")[inner])
    assert not np.array_equal(both[inner], render_bubbles(img, [far], view="left")[inner])


def test_bubbles_at_and_beyond_the_borders_are_clipped() -> None:
    img = _texture(12)
    bubbles = [
        Bubble(-3.0, 10.0, 12.0, 0.0, 0.9),
        Bubble(W + 2.0, H - 1.0, 20.0, 5.0, 0.9, blur=1.5),
        Bubble(5.0, 5.0, 3.0, 500.0, 0.9),  # right view: far outside
        Bubble(-500.0, -500.0, 4.0, 1.0, 0.9),  # outside both
    ]
    for view in ("left", "right"):
        out = render_bubbles(img, bubbles, view=view)
        assert out.shape == img.shape
    assert not np.array_equal(render_bubbles(img, bubbles, view="left")[:20, :10], img[:20, :10])


@pytest.mark.parametrize(
    ("left", "right", "match"),
    [
        (np.zeros((10, 12), np.float32), np.zeros((10, 12), np.float32), "uint8"),
        (np.zeros((10, 12), np.uint8), np.zeros((10, 13), np.uint8), "differ"),
        (np.zeros((10, 12, 4), np.uint8), np.zeros((10, 12, 4), np.uint8), "shape"),
        (np.zeros((12,), np.uint8), np.zeros((12,), np.uint8), "shape"),
        (np.zeros((0, 12), np.uint8), np.zeros((0, 12), np.uint8), "shape"),
        ([[0, 1]], [[0, 1]], "numpy array"),
    ],
)
def test_overlay_rejects_bad_images(left: object, right: object, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        overlay_bubbles(left, right, PAPER_CONDITIONS[0], SCENE_MAX, 0)  # type: ignore[arg-type]


def test_bad_arguments_raise_value_error() -> None:
    img = np.zeros((40, 50), np.uint8)
    cond = PAPER_CONDITIONS[0]
    for bad_disp in (-1.0, float("nan"), float("inf"), None, "55"):
        with pytest.raises(ValueError, match="scene_max_disp"):
            overlay_bubbles(img, img, cond, bad_disp, 0)  # type: ignore[arg-type]
    for bad_seed in (-1, 1.5, True, "3"):
        with pytest.raises(ValueError, match="seed"):
            overlay_bubbles(img, img, cond, SCENE_MAX, bad_seed)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="condition"):
        overlay_bubbles(img, img, "small-far-low", SCENE_MAX, 0)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="view"):
        render_bubbles(img, [], view="centre")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="Bubble"):
        render_bubbles(img, [(1, 2, 3, 4, 0.5)], view="left")  # type: ignore[list-item]
    with pytest.raises(ValueError, match="uint8"):
        render_bubbles(img.astype(np.uint16), [], view="left")
    rng = np.random.default_rng(0)
    for shape in ((0, 10), (10,), (10, 10, 3), (10.0, 10)):
        with pytest.raises(ValueError, match="shape"):
            sample_bubbles(shape, cond, SCENE_MAX, rng)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="rng"):
        sample_bubbles((10, 10), cond, SCENE_MAX, 0)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="scene_max_disp"):
        sample_bubbles((10, 10), cond, -2.0, rng)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"radius": 0.0},
        {"radius": -1.0},
        {"alpha": 0.0},
        {"alpha": 1.5},
        {"disparity": -1.0},
        {"x": float("nan")},
        {"aspect": 0.0},
        {"blur": -0.1},
        {"lens": -1.0},
    ],
)
def test_bubble_rejects_bad_fields(kwargs: dict[str, float]) -> None:
    fields = {"x": 1.0, "y": 1.0, "radius": 2.0, "disparity": 3.0, "alpha": 0.5, **kwargs}
    with pytest.raises(ValueError, match="Bubble"):
        Bubble(**fields)


# --- the bubble layer's own disparity (issue 26 item 1) ------------------------------------


def test_the_disparity_map_of_hand_built_bubbles_is_the_nearest_ones_inside_their_discs() -> None:
    img = _texture(3, rgb=False)
    far = Bubble(x=120.0, y=90.0, radius=14.0, disparity=30.0, alpha=0.9)
    near = Bubble(x=134.0, y=90.0, radius=8.0, disparity=45.0, alpha=0.8)
    disp = np.full((H, W), np.nan, np.float32)
    out = render_bubbles(img, [near, far], view="left", disparity=disp)  # any input order
    assert np.array_equal(out, render_bubbles(img, [far, near], view="left"))  # image unchanged
    yy, xx = np.mgrid[:H, :W]
    r_far, r_near = np.hypot(xx - far.x, yy - far.y), np.hypot(xx - near.x, yy - near.y)
    # inside a disc (1 px in from the anti-aliased edge) the nearest covering bubble's value
    assert np.all(disp[r_near < near.radius - 1] == 45.0)
    assert np.all(disp[(r_far < far.radius - 1) & (r_near > near.radius + 1)] == 30.0)
    # beyond both discs' rims nothing; only the two bubbles' values anywhere
    assert np.all(np.isnan(disp[(r_far > far.radius + 1) & (r_near > near.radius + 1)]))
    assert set(np.unique(disp[np.isfinite(disp)]).tolist()) == {30.0, 45.0}
    # a bubble fainter than the threshold leaves no mark
    faint = np.full((H, W), np.nan, np.float32)
    render_bubbles(img, [Bubble(60.0, 60.0, 10.0, 20.0, alpha=0.4)], view="left", disparity=faint)
    assert np.isnan(faint).all()
    with pytest.raises(ValueError, match="disparity"):
        render_bubbles(img, [far], view="left", disparity=np.zeros((H, W), np.float64))
    with pytest.raises(ValueError, match="threshold"):
        render_bubbles(img, [far], view="left", disparity=disp, threshold=1.0)


@pytest.mark.parametrize("name", ["small-far-low", "large-near-high"])
def test_the_overlay_with_disparity_draws_the_same_images_and_a_map_inside_the_coverage(
    name: str,
) -> None:
    left, right = _texture(0), _texture(1)
    base = overlay_bubbles(left, right, _cond(name), SCENE_MAX, 11)
    lb, rb, cov, disp = overlay_bubbles_with_disparity(left, right, _cond(name), SCENE_MAX, 11)
    for a, b in zip((lb, rb, cov), base, strict=True):
        assert np.array_equal(a, b)  # bit for bit: existing results depend on the images
    assert disp.dtype == np.float32 and disp.shape == (H, W)
    on = np.isfinite(disp)
    assert 0.01 < on.mean() < 0.3  # the density band's pixels, roughly
    # a bubble's own opacity over 0.5 puts the composite over 0.5
    assert np.all(cov[on] > 0.5 - 1e-6)
    drawn = {float(np.float32(b.disparity)) for b in _sample(name, 11)}  # the same draw
    assert set(np.unique(disp[on]).tolist()) <= drawn
