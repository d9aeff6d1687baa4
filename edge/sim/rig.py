"""The simulated stereo rig: one target swimming at 0.5-1.0 m, frame after frame.

:func:`edge.sim.frames.render_frame` draws independent random scenes (for training);
:class:`SimRig` draws a *sequence*: the same background and the same fish- or diver-like
target, moving smoothly (a Lissajous path across the view, its depth swinging between
``depth_range_m``), lit by the static projected pattern (which slides over the body as it
moves, as a real projector's does), flickering caustics, attenuation, and bubbles whose
condition (none or one of the paper's 8) changes every few seconds. Frame ``i`` is a pure
function of (config, i): the same rig renders the same frame twice, which is what makes a
recording reproducible.

The target is drawn once, centred, at the middle depth (a sprite: colour, coverage and
relative depth, the body's bulge and tilt in metres); a frame warps it to its pose (scaled by
z_ref / z so its physical size stays fixed) and adds the depth z(t). Background photos come
from ``backgrounds`` (default ../shared/data/underwater); where there are none (a user's
clone), a procedural sea floor of smooth noise stands in.
"""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np

from edge.core.config import CameraConfig
from edge.core.errors import InputError
from edge.sim.bubbles import PAPER_CONDITIONS, BubbleCondition
from edge.sim.frames import (
    DEFAULT_BACKGROUNDS,
    BackgroundLibrary,
    SimFrame,
    _background,
    _static_pattern,
    bubbles_and_noise,
    compose_views,
)
from edge.sim.pattern import project_pattern
from edge.sim.targets import TARGET_KINDS, TargetKind, sample_target
from edge.sim.water import attenuate, caustic_light, caustics, flicker_gain, random_water

# the rig's defaults are the runtime's ([camera], [camera.sim]): one place, edge.core.config
_CAM = CameraConfig()
_SIM = _CAM.sim

BUBBLE_PERIOD_S = 4.0  # the bubble condition changes this often


class ProceduralBackgrounds:
    """Stand-in for :class:`BackgroundLibrary` without photos: smooth blue-green noise."""

    def __init__(self, seed: int = 0, count: int = 4, side: int = 512) -> None:
        rng = np.random.default_rng(seed)
        self.paths: tuple[Path, ...] = tuple(Path(f"procedural:{i}") for i in range(count))
        self._images = []
        for _ in range(count):
            acc = np.zeros((side, side), np.float32)
            for octave in range(5):
                n = 4 * 2**octave
                cells = rng.random((n, n)).astype(np.float32)
                acc += cv2.resize(cells, (side, side), interpolation=cv2.INTER_CUBIC) / 2**octave
            acc = (acc - acc.min()) / max(float(acc.max() - acc.min()), 1e-6)
            tint = np.array([0.25, 0.55, 0.6], np.float32)
            img = np.clip((0.3 + 0.7 * acc[..., None]) * tint * 255, 0, 255).astype(np.uint8)
            self._images.append(img)

    def __len__(self) -> int:
        return len(self._images)

    def image(self, index: int) -> np.ndarray:
        return self._images[index]


def default_backgrounds(
    folder: str | Path | None = None,
) -> BackgroundLibrary | ProceduralBackgrounds:
    """The photo library at ``folder`` (or the default), else procedural backgrounds.

    An explicit ``folder`` that does not exist is an InputError; the default falls back.
    """
    if folder:
        return BackgroundLibrary(folder)
    if DEFAULT_BACKGROUNDS.is_dir():
        try:
            return BackgroundLibrary(DEFAULT_BACKGROUNDS)
        except InputError:
            pass
    return ProceduralBackgrounds()


class SimRig:
    """A rectified stereo rig looking at one moving target. ``frame(i)`` -> :class:`SimFrame`.

    ``size`` = (H, W); ``fps``: frames per second of the sequence (sets the motion per
    frame); ``kind``: "fish" or "diver"; ``bubbles``: changing bubble conditions (True) or a
    clear view; ``depth_range_m``: the target's depth swing (m); ``focal_px`` default 0.9 W.
    ``target_length_m`` / ``target_tilt_deg`` (a fish; None: drawn at random, the default):
    its total length (m) and the angle (deg) of its body axis to the image plane (about: the
    sprite is a billboard, so off the image's centre its perspective adds a few degrees;
    :meth:`true_axis` has the rendered axis), for measurements against a known size; the
    rest of the scene is the one the seed draws either way.
    """

    def __init__(
        self,
        size: tuple[int, int] = (_CAM.height, _CAM.width),
        *,
        seed: int = _SIM.seed,
        fps: float = _CAM.fps,
        kind: TargetKind = _SIM.target,  # type: ignore[assignment]  # "fish"
        bubbles: bool = _SIM.bubbles,
        depth_range_m: tuple[float, float] = (_SIM.depth_min_m, _SIM.depth_max_m),
        backgrounds: BackgroundLibrary | ProceduralBackgrounds | str | Path | None = None,
        baseline_m: float = _SIM.baseline_m,
        proj_baseline_m: float = 0.05,
        focal_px: float | None = None,
        noise_sigma: float = 1.0,
        target_length_m: float | None = None,
        target_tilt_deg: float | None = None,
    ) -> None:
        h, w = int(size[0]), int(size[1])
        if not (32 <= h <= 4096 and 32 <= w <= 4096):
            raise ValueError(f"size must be (H, W) in 32..4096, got {size!r}")
        if kind not in TARGET_KINDS:
            raise ValueError(f"kind must be one of {TARGET_KINDS}, got {kind!r}")
        lo, hi = float(depth_range_m[0]), float(depth_range_m[1])
        if not (0.3 <= lo < hi):
            raise ValueError(f"depth_range_m must be (lo, hi), 0.3 <= lo < hi, got {depth_range_m}")
        if not fps > 0:
            raise ValueError(f"fps must be > 0, got {fps}")
        self.size = (h, w)
        self.seed, self.fps, self.kind, self.bubbles = int(seed), float(fps), kind, bool(bubbles)
        self.depth_range_m = (lo, hi)
        self.focal_px = 0.9 * w if focal_px is None else float(focal_px)
        self.baseline_m, self.proj_baseline_m = float(baseline_m), float(proj_baseline_m)
        self.noise_sigma = float(noise_sigma)
        lib = (
            backgrounds
            if isinstance(backgrounds, (BackgroundLibrary, ProceduralBackgrounds))
            else default_backgrounds(backgrounds)
        )
        rng = np.random.default_rng(self.seed)
        fb = self.focal_px * self.baseline_m
        self._pad = math.ceil(fb / lo) + 2
        wc = w + self._pad
        self._water = random_water(rng)
        self._pattern = _static_pattern(h, w)
        # background: one photo, far and static, lit by the pattern once
        bg, self.background = _background(lib, rng, h, wc)  # type: ignore[arg-type]
        z_bg = float(rng.uniform(4.0, 8.0))
        self._d_bg = fb / z_bg
        light = project_pattern(
            self._pattern,
            np.full((h, wc), z_bg, np.float32),
            focal_px=self.focal_px,
            proj_baseline_m=self.proj_baseline_m,
        )
        self._bg = attenuate(bg * light[..., None], 1.5, self._water)
        # the target sprite at the middle depth, centred on a canvas of its own
        self._z_ref = 0.5 * (lo + hi)
        side = 2 * max(h, w)
        layer = sample_target(
            kind,
            (side, side),
            side,
            rng,
            focal_px=self.focal_px,
            depth_range_m=(self._z_ref * 0.999, self._z_ref * 1.001),
            size_m=target_length_m,
            axis_tilt_rad=None if target_tilt_deg is None else math.radians(target_tilt_deg),
        )
        ys, xs = np.nonzero(layer.alpha > 0.01)
        if len(xs) == 0:
            raise ValueError("the target sprite came out empty; try another seed")
        y0, y1, x0, x1 = ys.min(), ys.max() + 1, xs.min(), xs.max() + 1
        m = 4
        y0, x0 = max(0, y0 - m), max(0, x0 - m)
        y1, x1 = min(side, y1 + m), min(side, x1 + m)
        self._sprite_colour = np.ascontiguousarray(layer.colour[y0:y1, x0:x1])
        self._sprite_alpha = np.ascontiguousarray(layer.alpha[y0:y1, x0:x1])
        self._sprite_rel = np.ascontiguousarray(layer.depth_m[y0:y1, x0:x1] - layer.depth0_m)
        self._sprite_centre = (0.5 * (x1 - x0), 0.5 * (y1 - y0))
        self._sprite_axis = None if layer.axis_px is None else layer.axis_px - (x0, y0)
        # motion: periods of the path (s), drawn once
        self._periods = rng.uniform([9.0, 7.0, 11.0], [14.0, 10.0, 16.0])
        self._phases = rng.uniform(0, 2 * np.pi, 3)
        self._caustic_seed = int(rng.integers(2**31))
        self._bubble_seed = int(rng.integers(2**31))

    # -- one frame -----------------------------------------------------------------------

    def pose(self, index: int) -> tuple[float, float, float]:
        """Target centre (x px, y px of the left image) and base depth (m) at frame ``index``."""
        t = index / self.fps
        h, w = self.size
        px, py, pz = self._periods
        fx, fy, fz = self._phases
        lo, hi = self.depth_range_m
        cx = w * (0.5 + 0.28 * math.sin(2 * math.pi * t / px + fx))
        cy = h * (0.5 + 0.22 * math.sin(2 * math.pi * t / py + fy))
        z = lo + (hi - lo) * 0.5 * (1 + math.sin(2 * math.pi * t / pz + fz))
        return cx, cy, z

    def true_axis(self, index: int) -> np.ndarray:
        """A fish's body axis at frame ``index`` in the left camera frame: float64 (2, 3),
        the snout and the tail's end on the axis (m, x right, y down, z forward, principal
        point at the image centre); the distance between them is the rendered fish's total
        length. ValueError for a diver (no axis)."""
        if self._sprite_axis is None:
            raise ValueError("only a fish has a body axis")
        h, w = self.size
        cx, cy, z = self.pose(index)
        s = self._z_ref / z
        sx, sy = self._sprite_centre
        f = self.focal_px
        out = np.empty((2, 3))
        for k, (u, v) in enumerate(self._sprite_axis):
            rel = cv2.getRectSubPix(self._sprite_rel, (1, 1), (float(u), float(v)))[0, 0]
            depth = max(z + float(rel), 0.3)
            x, y = cx + s * (u - sx), cy + s * (v - sy)
            out[k] = ((x - (w - 1) / 2) * depth / f, (y - (h - 1) / 2) * depth / f, depth)
        return out

    def true_length_m(self, index: int) -> float:
        """The fish's total length (m) as rendered at frame ``index`` (see :meth:`true_axis`)."""
        a = self.true_axis(index)
        return float(np.linalg.norm(a[1] - a[0]))

    def bubble_condition(self, index: int) -> BubbleCondition | None:
        """The bubble condition in force at frame ``index`` (changes every few seconds)."""
        if not self.bubbles:
            return None
        slot = int(index / self.fps // BUBBLE_PERIOD_S)
        r = np.random.default_rng([self._bubble_seed, slot])
        return None if r.random() < 0.2 else PAPER_CONDITIONS[int(r.integers(8))]

    def frame(self, index: int) -> SimFrame:
        """Render frame ``index`` (int >= 0): the same index gives the same frame."""
        if index < 0:
            raise ValueError(f"index must be >= 0, got {index}")
        h, w = self.size
        wc = w + self._pad
        f, fb = self.focal_px, self.focal_px * self.baseline_m
        cx, cy, z = self.pose(index)
        s = self._z_ref / z
        sx, sy = self._sprite_centre
        warp = np.array([[s, 0.0, cx - s * sx], [0.0, s, cy - s * sy]], np.float32)
        size = (wc, h)
        alpha = cv2.warpAffine(self._sprite_alpha, warp, size, flags=cv2.INTER_LINEAR)
        colour = cv2.warpAffine(self._sprite_colour, warp, size, flags=cv2.INTER_LINEAR)
        rel = cv2.warpAffine(
            self._sprite_rel, warp, size, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
        )
        depth = np.maximum(z + rel, 0.3).astype(np.float32)
        t = index / self.fps
        rng = np.random.default_rng([self.seed, index])
        net = caustics(
            (h, wc), np.random.default_rng(self._caustic_seed), t_s=t, scale_px=0.5 * f / z + 8.0
        )
        lit = caustic_light(net, depth, self._water) * project_pattern(
            self._pattern, depth, focal_px=f, proj_baseline_m=self.proj_baseline_m
        )
        seen = attenuate(colour * lit[..., None], depth, self._water)
        gain = flicker_gain(rng, h, strength=0.08)
        layers = [(seen, alpha, (fb / depth).astype(np.float32))]
        views, disparity, mask = compose_views(self._bg, self._d_bg, layers, gain, w)
        cond = self.bubble_condition(index)
        views, bubble_mask = bubbles_and_noise(
            views, cond, float(disparity.max()), rng, self.noise_sigma
        )
        return SimFrame(
            left=views[0],
            right=views[1],
            mask=mask.astype(np.uint8),
            disparity=disparity,
            bubble_mask=bubble_mask,
            focal_px=f,
            baseline_m=self.baseline_m,
            background_disp=self._d_bg,
            background=self.background,
            kinds=(self.kind,),
            bubbles=cond,
        )


__all__ = ["BUBBLE_PERIOD_S", "ProceduralBackgrounds", "SimRig", "default_backgrounds"]
