"""Parametric reconstruction targets: fish-like and diver-like silhouettes with depth.

Each target is drawn into a left-view *canvas* (H rows, Wc >= W columns; column 0 is left-image
column 0, the extra columns on the right are what the right camera sees beyond the left
image's edge) as a :class:`TargetLayer`: premultiplication-free colour (albedo x shading,
linear RGB in [0, 1]), an anti-aliased coverage ``alpha`` and a depth map in metres.

Shapes (lengths in pixels of the canvas):

* Fish: a body outline ``v = +-hb sin(pi t)^0.7 (1 - 0.55 t)`` along the body axis (t = 0 at
  the snout, 1 at the tail root) with a forked tail, a dorsal and a ventral fin; rotated,
  mirrored at random. Texture: a base colour, darker back and lighter belly (counter-shading),
  stripes or spots.
* Diver: capsules (cv2 thick lines, round caps) for torso, head, upper and lower arms and
  legs, a tank on the back and two fins, posed by random joint angles (arms reaching or along
  the body, a flutter kick), whole body at any roll in the image plane. Texture: dark wetsuit,
  a coloured tank and fins.

Depth. The body bulges towards the camera: ``Z = Z0 + plane - thickness * b``, where b in
[0, 1] is a circular profile of the distance to the silhouette's edge (0 at the edge and off
the target) and the plane tilts the target by a few degrees (a target is not fronto-parallel).
Z is defined and smooth over the whole canvas (off the target it continues the tilted plane),
so a view can sample it anywhere. Z0 follows from the physical size drawn at random (fish
0.15-0.8 m long, divers 1.6-2.0 m tall with fins) and the apparent size in pixels:
``Z0 = focal_px * size_m / size_px``. Shading is Lambertian from the height field, with the
light from above (image up).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np

TargetKind = Literal["fish", "diver"]
TARGET_KINDS: tuple[TargetKind, ...] = ("fish", "diver")
_SHIFT = 4  # cv2 drawing: 4 fractional bits (1/16 px)
_MIN_DEPTH_M = 0.3
# alpha, colour, bulge, radius (px), the body axis's end points (canvas px; None: no axis)
_Drawn = tuple[np.ndarray, np.ndarray, np.ndarray, float, np.ndarray | None]

_FISH_COLOURS = np.array(
    [[0.75, 0.78, 0.80], [0.90, 0.75, 0.20], [0.95, 0.45, 0.15], [0.25, 0.45, 0.85],
     [0.55, 0.55, 0.45], [0.85, 0.85, 0.70], [0.35, 0.30, 0.25]], np.float32,
)  # fmt: skip
_SUIT_COLOURS = np.array(
    [[0.06, 0.06, 0.07], [0.10, 0.12, 0.18], [0.15, 0.15, 0.15], [0.08, 0.10, 0.08]], np.float32
)
_GEAR_COLOURS = np.array(
    [[0.90, 0.85, 0.15], [0.70, 0.72, 0.75], [0.15, 0.35, 0.80], [0.85, 0.30, 0.10],
     [0.05, 0.05, 0.05]], np.float32,
)  # fmt: skip


@dataclass(frozen=True, slots=True)
class TargetLayer:
    """One target on a left-view canvas of (H, Wc) pixels.

    colour: float32 (H, Wc, 3) linear RGB in [0, 1] (albedo x shading, meaningful where
    alpha > 0); alpha: float32 (H, Wc) coverage in [0, 1]; depth_m: float32 (H, Wc) depth (m,
    >= 0.3) defined everywhere; kind: "fish" or "diver"; depth0_m: the body's base depth (m).
    """

    kind: TargetKind
    colour: np.ndarray
    alpha: np.ndarray
    depth_m: np.ndarray
    depth0_m: float
    # a fish's body axis on the canvas: float64 (2, 2), rows (x, y) px of the snout and of the
    # tail's end on the axis (its length is the fish's total length); None for a diver
    axis_px: np.ndarray | None = None


def _pts(p: np.ndarray) -> np.ndarray:
    """float (n, 2) pixel coordinates -> int32 fixed point for cv2 with ``_SHIFT``."""
    return np.round(np.asarray(p, np.float64) * (1 << _SHIFT)).astype(np.int32)


def _rot(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s], [s, c]])


def _fish_parts(length: float, rng: np.random.Generator) -> tuple[list[np.ndarray], float]:
    """Fish polygons in body coordinates (u along the axis, snout at -L/2; v down) and hb."""
    hb = length * rng.uniform(0.13, 0.30)
    body_l = length * rng.uniform(0.72, 0.82)
    t = np.linspace(0.0, 1.0, 40)
    half = hb * np.sin(np.pi * np.clip(t * 0.92 + 0.04, 0, 1)) ** 0.7 * (1.0 - 0.55 * t)
    half = np.maximum(half, 0.12 * hb)
    u = -length / 2 + t * body_l
    body = np.concatenate([np.stack([u, -half], 1), np.stack([u, half], 1)[::-1]])
    root, tip = -length / 2 + body_l, length / 2
    spread = hb * rng.uniform(0.6, 1.0)
    fork = rng.uniform(0.0, 0.5) * (tip - root)
    tail = np.array(
        [[root - 0.05 * length, -0.12 * hb], [tip, -spread], [tip - fork, 0.0], [tip, spread],
         [root - 0.05 * length, 0.12 * hb]]
    )  # fmt: skip
    d0, d1 = rng.uniform(0.25, 0.4), rng.uniform(0.5, 0.7)
    top = [(-length / 2 + d * body_l) for d in (d0, d1)]
    fin_h = hb * rng.uniform(0.3, 0.8)
    dorsal = np.array([[top[0], -0.8 * hb], [top[0] + 0.3 * (top[1] - top[0]), -hb - fin_h],
                       [top[1], -0.6 * hb]])  # fmt: skip
    vu = -length / 2 + rng.uniform(0.45, 0.6) * body_l
    ventral = np.array([[vu, 0.7 * hb], [vu + 0.08 * length, hb + 0.4 * fin_h],
                        [vu + 0.12 * length, 0.6 * hb]])  # fmt: skip
    return [body, tail, dorsal, ventral], hb


def _height_shading(
    mask: np.ndarray, radius: float, light: tuple[float, float, float] = (0.0, -0.6, 0.8)
) -> tuple[np.ndarray, np.ndarray]:
    """Binary uint8 mask -> (bulge b in [0, 1], Lambertian shading in [0.25, 1]), float32."""
    dist = cv2.distanceTransform(mask, cv2.DIST_L2, 3)
    s = np.clip(dist / max(radius, 1.0), 0.0, 1.0)
    b = np.sqrt(1.0 - (1.0 - s) ** 2).astype(np.float32)
    height = cv2.GaussianBlur(b * np.float32(0.8 * radius), (0, 0), 1.0)
    gy, gx = np.gradient(height)
    norm = np.sqrt(gx * gx + gy * gy + 1.0)
    lx, ly, lz = light
    lam = (-gx * lx - gy * ly + lz) / norm
    return b, np.clip(0.25 + 0.75 * lam, 0.25, 1.0).astype(np.float32)


def _box(h: int, w: int, cx: float, cy: float, reach: float) -> tuple[int, int, int, int]:
    r = math.ceil(reach) + 3
    return (
        max(0, int(cx) - r),
        min(w, int(cx) + r + 1),
        max(0, int(cy) - r),
        min(h, int(cy) + r + 1),
    )


def _fish(
    shape: tuple[int, int], cx: float, cy: float, size_px: float, rng: np.random.Generator
) -> _Drawn:
    """-> (alpha, colour, bulge) on the canvas, the bulge radius (px) and the body axis."""
    h, w = shape
    parts, hb = _fish_parts(size_px, rng)
    angle = rng.normal(0.0, 0.35) + (math.pi if rng.random() < 0.5 else 0.0)
    flip = 1.0 if rng.random() < 0.5 else -1.0
    m = _rot(angle) @ np.diag([1.0, flip])
    axis = np.array([[-size_px / 2, 0.0], [size_px / 2, 0.0]]) @ m.T + np.array([cx, cy])
    x0, x1, y0, y1 = _box(h, w, cx, cy, 0.6 * size_px + hb)
    alpha, colour, bulge = np.zeros((h, w), np.float32), np.zeros((h, w, 3), np.float32), None
    if x0 >= x1 or y0 >= y1:
        return alpha, colour, np.zeros((h, w), np.float32), hb, axis
    bh, bw = y1 - y0, x1 - x0
    cov = np.zeros((bh, bw), np.uint8)
    origin = np.array([cx - x0, cy - y0])
    polys = [_pts(p @ m.T + origin) for p in parts]
    cv2.fillPoly(cov, polys, 255, cv2.LINE_AA, _SHIFT)
    a = cov.astype(np.float32) / 255.0
    binary = (cov >= 128).astype(np.uint8)
    b, shade = _height_shading(binary, hb)
    # body coordinates of each pixel, for the texture
    yy, xx = np.mgrid[0:bh, 0:bw].astype(np.float32)
    inv = np.linalg.inv(m)
    du, dv = xx - origin[0], yy - origin[1]
    u = (inv[0, 0] * du + inv[0, 1] * dv) / size_px
    v = (inv[1, 0] * du + inv[1, 1] * dv) / hb
    base = _FISH_COLOURS[rng.integers(len(_FISH_COLOURS))] * rng.uniform(0.8, 1.1)
    counter = 1.0 + 0.35 * np.clip(v, -1.5, 1.5)  # back (v < 0) darker, belly lighter
    if rng.random() < 0.5:
        freq, phase = rng.uniform(5, 14), rng.uniform(0, 2 * np.pi)
        freq = min(freq, size_px / 8.0)  # stripes at least 8 px apart: no aliasing
        wave = np.sin(2 * np.pi * freq * u + phase + 2 * v)
        pattern = 0.75 - 0.25 * wave  # smooth stripes
    else:
        cells = rng.random((max(2, bh // 6), max(2, bw // 6))).astype(np.float32)
        noise = cv2.resize(cells, (bw, bh), interpolation=cv2.INTER_CUBIC)
        pattern = 1.0 - 0.5 * np.clip((noise - 0.65) / 0.2, 0.0, 1.0)  # soft-edged spots
    tex = base[None, None, :] * (counter * pattern * shade)[..., None]
    alpha[y0:y1, x0:x1] = a
    colour[y0:y1, x0:x1] = np.clip(tex, 0.0, 1.0)
    bulge = np.zeros((h, w), np.float32)
    bulge[y0:y1, x0:x1] = b
    return alpha, colour, bulge, hb, axis


def _diver(
    shape: tuple[int, int], cx: float, cy: float, size_px: float, rng: np.random.Generator
) -> _Drawn:
    """-> (alpha, colour, bulge) on the canvas, the bulge radius (px) and no axis."""
    h, w = shape
    s = size_px
    roll = rng.uniform(-np.pi, np.pi) if rng.random() < 0.6 else rng.normal(0.0, 0.3)
    rot = _rot(roll)
    # skeleton in body coordinates: pelvis at the origin, head towards -y
    up = np.array([0.0, -1.0])

    def ray(p: np.ndarray, ang: float, length: float) -> np.ndarray:
        return p + length * (_rot(ang) @ up)

    neck = ray(np.zeros(2), rng.normal(0, 0.08), 0.30 * s)
    head = ray(neck, rng.normal(0, 0.25), 0.09 * s)
    segs: list[tuple[np.ndarray, np.ndarray, float, int]] = []  # (a, b, radius, part id)
    fins: list[np.ndarray] = []  # quads from the ankles
    for side in (-1.0, 1.0):
        sh = neck + np.array([side * 0.07 * s, 0.03 * s])
        a1 = side * rng.uniform(0.2, 2.8)  # 0: arm up along the head, pi: along the body
        elbow = ray(sh, a1, 0.16 * s)
        hand = ray(elbow, a1 + side * rng.uniform(0.0, 1.8), 0.15 * s)
        segs += [(sh, elbow, 0.038 * s, 1), (elbow, hand, 0.032 * s, 1)]
        hip = np.array([side * 0.05 * s, 0.0])
        kick = rng.normal(0.0, 0.25)
        knee = ray(hip, np.pi + side * rng.uniform(0.0, 0.25) + kick, 0.24 * s)
        ankle = ray(knee, np.pi + side * 0.05 + kick + rng.uniform(-0.7, 0.1), 0.22 * s)
        segs += [(hip, knee, 0.048 * s, 1), (knee, ankle, 0.038 * s, 1)]
        tip = ray(ankle, np.pi + kick + rng.uniform(-0.3, 0.3), 0.18 * s)
        n = np.array([-(tip - ankle)[1], (tip - ankle)[0]]) / (0.18 * s)  # unit normal
        fins.append(np.stack([ankle - 0.03 * s * n, ankle + 0.03 * s * n,
                              tip + 0.065 * s * n, tip - 0.065 * s * n]))  # fmt: skip
    torso_r = 0.085 * s
    segs.insert(0, (np.array([0.0, -0.03 * s]), neck + np.array([0.0, 0.02 * s]), torso_r, 1))
    tank_off = rot @ np.array([rng.choice([-1.0, 1.0]) * 0.06 * s, 0.0])
    segs.insert(0, (neck * 0.9 + np.array([0, 0.02 * s]), np.array([0.0, -0.05 * s]), 0.055 * s, 2))
    segs.append((neck, head, 0.06 * s, 4))
    reach = 0.75 * s
    x0, x1, y0, y1 = _box(h, w, cx, cy, reach)
    alpha, colour = np.zeros((h, w), np.float32), np.zeros((h, w, 3), np.float32)
    bulge = np.zeros((h, w), np.float32)
    if x0 >= x1 or y0 >= y1:
        return alpha, colour, bulge, torso_r, None
    bh, bw = y1 - y0, x1 - x0
    origin = np.array([cx - x0, cy - y0])
    cov = np.zeros((bh, bw), np.uint8)
    part = np.zeros((bh, bw), np.uint8)
    for a, b, r, pid in segs:
        off = tank_off if pid == 2 else 0.0
        pa, pb = _pts(rot @ a + origin + off), _pts(rot @ b + origin + off)
        thick = max(1, round(2 * r))
        pa_t, pb_t = (int(pa[0]), int(pa[1])), (int(pb[0]), int(pb[1]))
        cv2.line(cov, pa_t, pb_t, 255, thick, cv2.LINE_AA, _SHIFT)
        cv2.line(part, pa_t, pb_t, pid, thick, cv2.LINE_8, _SHIFT)
    for fin in fins:
        quad = _pts(fin @ rot.T + origin)
        cv2.fillPoly(cov, [quad], 255, cv2.LINE_AA, _SHIFT)
        cv2.fillPoly(part, [quad], 3, cv2.LINE_8, _SHIFT)
    suit = _SUIT_COLOURS[rng.integers(len(_SUIT_COLOURS))]
    lut = np.stack(
        [suit, suit, _GEAR_COLOURS[rng.integers(len(_GEAR_COLOURS))],
         _GEAR_COLOURS[rng.integers(len(_GEAR_COLOURS))], suit * 1.3]
    ).astype(np.float32)  # fmt: skip
    lut[0] = suit
    binary = (cov >= 128).astype(np.uint8)
    b, shade = _height_shading(binary, torso_r)
    grain = cv2.resize(rng.random((max(2, bh // 4), max(2, bw // 4))).astype(np.float32),
                       (bw, bh), interpolation=cv2.INTER_LINEAR)  # fmt: skip
    tex = lut[part] * (shade * (0.85 + 0.3 * grain))[..., None]
    alpha[y0:y1, x0:x1] = cov.astype(np.float32) / 255.0
    colour[y0:y1, x0:x1] = np.clip(tex, 0.0, 1.0)
    bulge[y0:y1, x0:x1] = b
    return alpha, colour, bulge, torso_r, None


_SIZE_M = {"fish": (0.15, 0.8), "diver": (1.6, 2.0)}
_SIZE_FRAC = {"fish": (0.12, 0.55), "diver": (0.35, 1.2)}  # apparent size / min(H, W)


def sample_target(
    kind: TargetKind,
    canvas_shape: tuple[int, int],
    image_width: int,
    rng: np.random.Generator,
    *,
    focal_px: float,
    depth_range_m: tuple[float, float] = (0.6, 6.0),
    size_m: float | None = None,
    axis_tilt_rad: float | None = None,
) -> TargetLayer:
    """Draw one target of ``kind`` on a canvas of ``canvas_shape`` = (H, Wc) pixels.

    Its centre lies over the left image (columns 0 .. ``image_width``), possibly partly out of
    view; its base depth is clipped to ``depth_range_m`` (m). Deterministic for an ``rng`` state.
    ``size_m``: the physical size (m; a fish's total length) instead of the random one;
    ``axis_tilt_rad``: a fish's body plane tilted about its own axis's normal, so the axis
    makes this angle with the image plane (instead of a random tilt). Either given, the rng
    draws the same numbers (the rest of the target is the one it would have drawn).
    """
    if kind not in TARGET_KINDS:
        raise ValueError(f"kind must be one of {TARGET_KINDS}, got {kind!r}")
    h, wc = canvas_shape
    if not (0 < image_width <= wc and h > 0):
        raise ValueError(f"need 0 < image_width <= canvas width, got {image_width}, {canvas_shape}")
    lo, hi = depth_range_m
    if not (0 < lo < hi):
        raise ValueError(f"depth_range_m must be (lo, hi) with 0 < lo < hi, got {depth_range_m}")
    drawn_m = rng.uniform(*_SIZE_M[kind])
    size_m = drawn_m if size_m is None else float(size_m)
    size_px = rng.uniform(*_SIZE_FRAC[kind]) * min(h, image_width)
    z0 = float(np.clip(focal_px * size_m / size_px, lo, hi))
    size_px = focal_px * size_m / z0
    cx = rng.uniform(0.1, 0.9) * image_width
    cy = rng.uniform(0.15, 0.85) * h
    draw = _fish if kind == "fish" else _diver
    alpha, colour, bulge, radius, axis = draw((h, wc), cx, cy, size_px, rng)
    # thickness: the bulge radius in metres at that depth (a body about as thick as it is wide)
    thickness_m = 0.8 * radius * z0 / focal_px
    slope = np.tan(rng.uniform(0.0, 0.5)) * z0 / focal_px  # m per px of the tilted plane
    ang = rng.uniform(0, 2 * np.pi)
    if axis_tilt_rad is not None and axis is not None:
        (ax, ay), (bx, by) = axis
        ang = math.atan2(by - ay, bx - ax)
        slope = math.tan(axis_tilt_rad) * z0 / focal_px
    yy, xx = np.mgrid[0:h, 0:wc].astype(np.float32)
    plane = slope * (math.cos(ang) * (xx - cx) + math.sin(ang) * (yy - cy))
    depth = np.maximum(z0 + plane - thickness_m * bulge, _MIN_DEPTH_M).astype(np.float32)
    return TargetLayer(kind, colour, alpha, depth, z0, axis)


@dataclass(frozen=True, slots=True)
class Cutout:
    """A real target cut out of a photo by its mask (e.g. a SUIM fish or diver).

    rgb: float32 (h, w, 3) linear RGB in [0, 1], the photo's colours as seen (meaningful where
    alpha > 0); alpha: float32 (h, w) coverage in [0, 1]; kind: what it shows; source_hw: the
    (H, W) of the photo it was cut from (its scale is relative to that frame); name: its origin.
    """

    kind: TargetKind
    rgb: np.ndarray
    alpha: np.ndarray
    source_hw: tuple[int, int]
    name: str = ""


def cutout_target(
    cut: Cutout,
    canvas_shape: tuple[int, int],
    image_width: int,
    rng: np.random.Generator,
    *,
    focal_px: float,
    depth_range_m: tuple[float, float] = (0.6, 6.0),
) -> TargetLayer:
    """Paste a real cut-out on a canvas of ``canvas_shape`` = (H, Wc) as a target layer.

    Its size keeps the photo's scale (the cut-out's share of the source frame) times 0.6-1.4,
    at +-30 deg and mirrored at random, centred over the left image like
    :func:`sample_target`; the depth follows from a physical size of its kind (fish
    0.15-0.8 m, divers 1.6-2.0 m), with the same bulge and tilted plane.
    Deterministic for an ``rng`` state.
    """
    h, wc = canvas_shape
    if not (0 < image_width <= wc and h > 0):
        raise ValueError(f"need 0 < image_width <= canvas width, got {image_width}, {canvas_shape}")
    lo, hi = depth_range_m
    if not (0 < lo < hi):
        raise ValueError(f"depth_range_m must be (lo, hi) with 0 < lo < hi, got {depth_range_m}")
    ch, cw = cut.alpha.shape
    scale = min(h, image_width) / min(cut.source_hw) * rng.uniform(0.6, 1.4)
    ang = rng.uniform(-30.0, 30.0)
    flip = rng.random() < 0.5
    cx, cy = rng.uniform(0.1, 0.9) * image_width, rng.uniform(0.15, 0.85) * h
    m = np.asarray(cv2.getRotationMatrix2D((cw / 2, ch / 2), ang, scale), np.float64)
    if flip:  # mirror the source about its centre column first
        m = m @ np.array([[-1.0, 0.0, cw - 1.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    m[:, 2] += (cx, cy) - m @ np.array([cw / 2, ch / 2, 1.0])
    rgba = np.concatenate([cut.rgb, cut.alpha[..., None]], axis=2)
    warped = cv2.warpAffine(rgba, m, (wc, h), flags=cv2.INTER_LINEAR, borderValue=0.0)
    colour = np.ascontiguousarray(warped[..., :3])
    alpha = np.clip(warped[..., 3], 0.0, 1.0)
    size_px = max(ch, cw) * scale
    size_m = rng.uniform(*_SIZE_M[cut.kind])
    z0 = float(np.clip(focal_px * size_m / max(size_px, 1.0), lo, hi))
    binary = (alpha >= 0.5).astype(np.uint8)
    radius = 0.5 * float(cv2.distanceTransform(binary, cv2.DIST_L2, 3).max()) + 1.0
    bulge, _ = _height_shading(binary, radius)
    thickness_m = 0.8 * radius * z0 / focal_px
    slope = np.tan(rng.uniform(0.0, 0.5)) * z0 / focal_px
    tilt = rng.uniform(0, 2 * np.pi)
    yy, xx = np.mgrid[0:h, 0:wc].astype(np.float32)
    plane = slope * (math.cos(tilt) * (xx - cx) + math.sin(tilt) * (yy - cy))
    depth = np.maximum(z0 + plane - thickness_m * bulge, _MIN_DEPTH_M).astype(np.float32)
    return TargetLayer(cut.kind, colour, alpha, depth, z0)
