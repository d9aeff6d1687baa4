"""The water between the cameras and the scene: attenuation, backscatter, caustics, flicker.

All images here are float32 linear RGB in [0, 1] (channel order R, G, B).

* Attenuation and backscatter (the usual single-scattering model): a surface of radiance J
  at distance Z (m) is seen as ``I = J t + B(y) (1 - t)``, t = exp(-beta_c Z) per channel.
  beta (1/m) is largest for red, so distant things turn blue-green; B (the veil, "water
  colour") brightens towards the top of the image (the surface light) as a function of the
  image row only, so both stereo views get the same veil at corresponding points.
* Caustics: the sun through a wavy surface focuses into a bright moving network on the
  scene. :func:`caustics` makes it from a sum of random plane waves (ridges where the sum
  crosses zero, sharpened by a power), at a time ``t_s`` (s) that moves the waves, so a
  sequence of frames looks animated. It is a texture on the scene: callers multiply it into
  a surface's lighting in the left-view canvas, so both views see it on the surface.
* Flicker: a global gain (sunlight through moving waves varies over time) and a gentle
  vertical ramp, again identical in both views.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True, slots=True)
class Water:
    """Water properties of one frame.

    beta: attenuation per channel (1/m, R, G, B); veil_top, veil_bottom: backscatter colour
    (linear RGB in [0, 1]) at the top and bottom image rows; caustic_strength: peak extra
    light of the caustic network at 1 m depth below the surface (fades as exp(-Z/3 m)).
    """

    beta: tuple[float, float, float] = (0.45, 0.12, 0.08)
    veil_top: tuple[float, float, float] = (0.10, 0.45, 0.55)
    veil_bottom: tuple[float, float, float] = (0.03, 0.18, 0.25)
    caustic_strength: float = 0.6

    def __post_init__(self) -> None:
        vals = (*self.beta, *self.veil_top, *self.veil_bottom, self.caustic_strength)
        if not all(np.isfinite(vals)) or min(vals) < 0:
            raise ValueError(f"Water: fields must be finite and >= 0, got {self}")


def random_water(rng: np.random.Generator) -> Water:
    """A plausible random water: clear blue to turbid green."""
    green = rng.uniform(0.0, 1.0)
    beta = (rng.uniform(0.3, 0.7), rng.uniform(0.06, 0.2) + 0.1 * green, rng.uniform(0.05, 0.2))
    top = np.array([0.08, 0.35 + 0.2 * green, 0.55 - 0.25 * green]) * rng.uniform(0.6, 1.3)
    bottom = top * rng.uniform(0.25, 0.6)
    return Water(
        beta=tuple(float(b) for b in beta),  # type: ignore[arg-type]
        veil_top=tuple(float(v) for v in np.clip(top, 0, 1)),  # type: ignore[arg-type]
        veil_bottom=tuple(float(v) for v in np.clip(bottom, 0, 1)),  # type: ignore[arg-type]
        caustic_strength=float(rng.uniform(0.0, 0.9)),
    )


def veil(water: Water, height: int) -> np.ndarray:
    """Backscatter colour per row -> float32 (height, 1, 3)."""
    r = np.linspace(0.0, 1.0, height, dtype=np.float32)[:, None, None]
    top, bottom = np.asarray(water.veil_top, np.float32), np.asarray(water.veil_bottom, np.float32)
    return top * (1.0 - r) + bottom * r


def attenuate(
    colour: np.ndarray,
    depth_m: np.ndarray | float,
    water: Water,
    *,
    rows: tuple[int, int] | None = None,
) -> np.ndarray:
    """Seen colour of surfaces ``colour`` (float32 (h, w, 3)) at ``depth_m`` (m, (h, w) or
    scalar) through ``water`` -> float32 (h, w, 3).

    ``rows``: (y0, H) when ``colour`` is a crop starting at row y0 of an image of H rows
    (the veil depends on the row); default: the whole image.
    """
    if colour.ndim != 3 or colour.shape[2] != 3:
        raise ValueError(f"colour must be (H, W, 3), got {colour.shape}")
    z = np.asarray(depth_m, np.float32)
    z = z[..., None] if z.ndim == 2 else z
    t = np.exp(-np.asarray(water.beta, np.float32) * z)
    y0, total = (0, colour.shape[0]) if rows is None else rows
    v = veil(water, total)[y0 : y0 + colour.shape[0]]
    return (colour * t + v * (1.0 - t)).astype(np.float32)


def caustics(
    shape: tuple[int, int], rng: np.random.Generator, *, t_s: float = 0.0, scale_px: float = 40.0
) -> np.ndarray:
    """Caustic network of ``shape`` = (H, W) -> float32 (H, W) in [0, 1] (1 on the ridges).

    ``scale_px``: typical cell size (px); ``t_s``: time (s) moving the waves. Deterministic
    for an ``rng`` state (the wave set) and ``t_s``.
    """
    h, w = shape
    if h <= 0 or w <= 0 or scale_px <= 0:
        raise ValueError(f"need positive shape and scale_px, got {shape}, {scale_px}")
    k_waves = 7
    ang = rng.uniform(0, 2 * np.pi, k_waves)
    k = 2 * np.pi / (scale_px * rng.uniform(0.7, 1.4, k_waves))
    phase = rng.uniform(0, 2 * np.pi, k_waves)
    omega = rng.uniform(0.5, 2.0, k_waves)
    sh, sw = max(2, h // 2), max(2, w // 2)  # computed at half resolution, then enlarged
    yy, xx = np.mgrid[0:sh, 0:sw].astype(np.float32) * np.float32(2.0)
    acc = np.zeros((sh, sw), np.float32)
    for i in range(k_waves):
        kx, ky = np.float32(k[i] * np.cos(ang[i])), np.float32(k[i] * np.sin(ang[i]))
        acc += np.cos(kx * xx + ky * yy + np.float32(phase[i] + omega[i] * t_s))
    ridge = np.clip(1.0 - np.abs(acc) / np.float32(0.6 * np.sqrt(k_waves)), 0.0, 1.0) ** 4
    return cv2.resize(ridge, (w, h), interpolation=cv2.INTER_LINEAR)


def caustic_light(network: np.ndarray, depth_m: np.ndarray | float, water: Water) -> np.ndarray:
    """Lighting gain (>= 1) a caustic ``network`` adds on surfaces at ``depth_m`` (m)."""
    z = np.asarray(depth_m, np.float32)
    return (1.0 + water.caustic_strength * np.exp(-z / 3.0) * network).astype(np.float32)


def flicker_gain(rng: np.random.Generator, height: int, strength: float = 0.12) -> np.ndarray:
    """Global and vertical brightness flicker -> float32 (height, 1, 1) gains near 1."""
    g = 1.0 + rng.uniform(-strength, strength)
    ramp = rng.uniform(-0.5 * strength, 0.5 * strength)
    r = np.linspace(-1.0, 1.0, height, dtype=np.float32)[:, None, None]
    return (g + ramp * r).astype(np.float32)
