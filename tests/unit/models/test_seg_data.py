"""Tests of models.seg_data's real-image parts: SUIM cut-outs and folds, clean backgrounds,
photometric augmentation, multi-scale training and evaluation at an input size."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from edge.formats.images import write_image
from edge.sim.frames import BackgroundLibrary
from edge.sim.targets import Cutout
from models.seg_data import (
    PHOTOS_WITH_TARGETS,
    SUIM_FOLDS,
    SUIM_NAMES,
    SegSet,
    augment,
    background_split,
    composite_set,
    load_suim,
    photometric,
    suim_cutouts,
)
from models.train_unet import evaluate, resize_set, train
from models.unet import UNet

torch.set_num_threads(1)
cv2.setNumThreads(1)
SHARED_UNDERWATER = Path(__file__).resolve().parents[4] / "shared" / "data" / "underwater"
needs_data = pytest.mark.skipif(
    not SHARED_UNDERWATER.is_dir(), reason="../shared/data/underwater absent"
)


@needs_data
def test_suim_folds_split_the_samples_and_each_holds_fish_and_divers() -> None:
    a, b = SUIM_FOLDS
    assert len(a) == len(b) == 4 and not set(a) & set(b) and set(a) | set(b) == set(SUIM_NAMES)
    for fold in SUIM_FOLDS:
        cuts = suim_cutouts(SHARED_UNDERWATER, fold)
        assert {c.kind for c in cuts} == {"fish", "diver"}
        assert {c.name.split(":")[0] for c in cuts} == set(fold)  # only this fold's photos
        for c in cuts:
            assert c.rgb.dtype == c.alpha.dtype == np.float32
            assert c.rgb.shape[:2] == c.alpha.shape and 0.0 <= c.alpha.min() <= c.alpha.max() <= 1
            assert (c.alpha >= 0.5).sum() >= 300 * 0.8  # MIN_CUTOUT_PX, less the feathered rim
    with pytest.raises(FileNotFoundError):
        suim_cutouts(SHARED_UNDERWATER, ["no_such_image"])


@needs_data
def test_suim_subset_loads_only_the_named_images() -> None:
    held = load_suim(SHARED_UNDERWATER, (96, 128), SUIM_FOLDS[1])
    assert held.names == tuple(f"{n}.jpg" for n in SUIM_FOLDS[1])
    assert held.images.shape == (4, 96, 128) and all(m.any() for m in held.masks)


@needs_data
def test_clean_backgrounds_leave_out_every_photo_with_a_target() -> None:
    train_all, val_all = background_split(SHARED_UNDERWATER)
    every = {str(p.relative_to(train_all.root)) for p in train_all.paths + val_all.paths}
    assert PHOTOS_WITH_TARGETS <= every  # no misspelt entry: each names a real photo
    train_c, val_c = background_split(SHARED_UNDERWATER, clean=True)
    kept = {str(p.relative_to(train_c.root)) for p in train_c.paths + val_c.paths}
    assert kept == every - PHOTOS_WITH_TARGETS and len(val_c) >= 1
    assert not {str(p.relative_to(train_c.root)) for p in train_c.paths} & {
        str(p.relative_to(val_c.root)) for p in val_c.paths
    }


def test_photometric_changes_the_look_not_the_shape() -> None:
    rng = np.random.default_rng(0)
    grey = cv2.GaussianBlur(rng.integers(0, 256, (48, 64)).astype(np.uint8), (0, 0), 2.0)
    outs = [photometric(grey, rng) for _ in range(6)]
    assert all(o.shape == grey.shape and o.dtype == np.uint8 for o in outs)
    assert sum(np.abs(o.astype(int) - grey).mean() > 1.0 for o in outs) >= 4
    masks = np.zeros((2, 48, 64), np.uint8)
    masks[:, 10:30, 20:40] = 1
    data = SegSet(np.stack([grey, grey]), masks, ("a", "b"))
    photo = augment(data, 3, np.random.default_rng(1), photo=True)
    np.testing.assert_array_equal(photo.images[::3], data.images)  # the originals stay
    np.testing.assert_array_equal(photo.masks[::3], data.masks)
    assert set(np.unique(photo.masks)) <= {0, 1} and photo.images.shape == (6, 48, 64)


def _squares(n: int, h: int, w: int) -> SegSet:
    rng = np.random.default_rng(3)
    images = rng.integers(20, 80, (n, h, w)).astype(np.uint8)
    masks = np.zeros((n, h, w), np.uint8)
    for i in range(n):
        y, x = int(rng.integers(0, h // 2)), int(rng.integers(0, w // 2))
        masks[i, y : y + h // 3, x : x + w // 3] = 1
    images[masks == 1] += 140
    return SegSet(images, masks, tuple(map(str, range(n))))


def test_multi_scale_training_with_dice_and_evaluation_at_an_input_size() -> None:
    torch.manual_seed(0)
    big = _squares(8, 64, 96)
    sets = [big, resize_set(big, (32, 48))]
    assert sets[1].images.shape == (8, 32, 48) and set(np.unique(sets[1].masks)) <= {0, 1}
    net = UNet(base=4)
    losses = train(net, sets, seconds=60.0, max_steps=30, batch=4, lr=3e-3, log_every=0, dice=0.5)
    assert len(losses) == 30 and np.mean(losses[-5:]) < np.mean(losses[:5])
    small = evaluate(net, big, (32, 48))  # net at 32x48, scored at 64x96
    assert set(small) >= {"iou_pooled", "per_image"} and len(small["per_image"]) == 8
    assert small["iou_pooled"] > 0.3
    with pytest.raises(ValueError, match="same frames"):
        train(net, [big, _squares(4, 32, 48)], seconds=1.0, max_steps=1)


def _dark_photos(tmp_path: Path, n: int = 3) -> BackgroundLibrary:
    rng = np.random.default_rng(5)
    paths = []
    for i in range(n):
        img = cv2.GaussianBlur(rng.integers(0, 60, (120, 160, 3)).astype(np.uint8), (0, 0), 1.5)
        paths.append(tmp_path / f"bg{i}.png")
        write_image(paths[-1], img)
    return BackgroundLibrary(tmp_path, files=paths)


def test_composites_paste_real_cutouts_on_photos_and_keep_clean_negatives(tmp_path: Path) -> None:
    lib = _dark_photos(tmp_path)
    yy, xx = np.mgrid[0:40, 0:60]
    alpha = (((yy - 20) / 18.0) ** 2 + ((xx - 30) / 28.0) ** 2 <= 1).astype(np.float32)
    cut = Cutout("fish", np.full((40, 60, 3), 0.9, np.float32), alpha, (120, 160), "disc")
    data = composite_set(lib, [cut], 40, 0, (48, 64), negative_p=0.0)
    assert data.images.shape == data.masks.shape == (40, 48, 64)
    assert set(np.unique(data.masks)) <= {0, 1} and all(m.any() for m in data.masks)
    on, off = data.masks == 1, data.masks == 0
    assert data.images[on].mean() > data.images[off].mean() + 60  # the bright cut-out is there
    edge = [m[0].any() or m[-1].any() or m[:, 0].any() or m[:, -1].any() for m in data.masks]
    assert 0 < sum(edge) < 40  # some cut by the frame's edge, not all
    again = composite_set(lib, [cut], 40, 0, (48, 64), negative_p=0.0)
    np.testing.assert_array_equal(again.images, data.images)  # deterministic for a seed
    other = composite_set(lib, [cut], 40, 1, (48, 64), negative_p=0.0)
    assert not np.array_equal(other.images, data.images)
    clean = composite_set(lib, [cut], 10, 0, (48, 64), negative_p=1.0)
    assert not clean.masks.any() and clean.images.max() < 80  # only the dark photos
    with pytest.raises(ValueError, match="cut-out"):
        composite_set(lib, [], 1, 0, (48, 64))
