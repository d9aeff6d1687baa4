"""What a perfect pattern remover would score (issue 17): the held-out pattern frames of
``models.train_texture`` with the pattern taken away exactly and the sensor noise left in.

    .venv/bin/python bench/texture_ceiling.py [--contrast 0.6] [--frames 24]

Each frame is rendered three times from its seed: lit with noise (the input), lit without
noise (so the noise is known), and unlit without noise (the clean target, brightness-matched
as in training). "Pattern removed, noise kept" = clean + that noise. PSNR over the whole
frame and over the target pixels, means over the frames as the validation reports them.
"""

from __future__ import annotations

import argparse

import numpy as np

from edge.sim.frames import render_frame
from edge.sim.pattern import CONTRAST
from models.seg_data import background_split
from models.texture_data import DEPTH_RANGE_M, VAL_OFFSET, match_brightness
from models.texture_eval import psnr
from models.train_texture import SIZE, target_psnr


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--contrast", type=float, default=CONTRAST)
    ap.add_argument("--frames", type=int, default=24)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    _, val = background_split()
    whole: list[tuple[float, float]] = []
    target: list[tuple[float, float]] = []
    for i in range(args.frames):
        seed = [args.seed, VAL_OFFSET + i]

        def draw(projector: bool, noise: float, seed: list[int] = seed) -> tuple[np.ndarray, ...]:
            f = render_frame(
                np.random.default_rng(seed), SIZE, backgrounds=val, bubbles=None,
                depth_range_m=DEPTH_RANGE_M, noise_sigma=noise, projector=projector,
                projector_contrast=args.contrast,
            )  # fmt: skip
            return f.left, f.mask

        (lit, mask), (lit0, _), (off, _) = draw(True, 1.0), draw(True, 0.0), draw(False, 0.0)
        clean = match_brightness(off, lit)
        kept = np.clip(clean.astype(np.int16) + (lit.astype(np.int16) - lit0), 0, 255)
        kept = kept.astype(np.uint8)
        whole.append((psnr(lit, clean), psnr(kept, clean)))
        t_in, t_kept = target_psnr(lit, clean, mask), target_psnr(kept, clean, mask)
        if t_in is not None and t_kept is not None:
            target.append((t_in, t_kept))
    w, t = np.mean(whole, axis=0), np.mean(target, axis=0)
    print(f"contrast {args.contrast}, {args.frames} frames ({len(target)} with targets)")
    print(f"whole frame:   input {w[0]:.2f} dB, pattern removed + noise kept {w[1]:.2f} dB "
          f"(+{w[1] - w[0]:.2f})")  # fmt: skip
    print(f"target pixels: input {t[0]:.2f} dB, pattern removed + noise kept {t[1]:.2f} dB "
          f"(+{t[1] - t[0]:.2f})")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
