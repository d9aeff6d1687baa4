"""OpenCV StereoSGBM baselines (full-DP "hh" and 5-path "sgbm") on grey images.

Both get the scene's search range ``max_disp`` (numDisparities, a multiple of 16) and
minDisparity 0. The tuned settings live in ``opencv_params.json`` next to this module,
written by ``bench/tune/sweep_opencv.py`` (clean images under ``"modes"``, with the bubble overlays
under ``"bubbles"/"modes"``); ``best_params`` falls back to ``DEFAULT_PARAMS``.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any, Literal

import cv2
import numpy as np

from edge.core.errors import ConfigError, FormatError, InputError, ShapeMismatchError
from edge.formats.images import to_grey

Mode = Literal["hh", "sgbm"]
MODES: tuple[Mode, ...] = ("hh", "sgbm")
_CV_MODE = {"hh": cv2.STEREO_SGBM_MODE_HH, "sgbm": cv2.STEREO_SGBM_MODE_SGBM}  # 1, 0
PARAMS_FILE = Path(__file__).with_name("opencv_params.json")


@dataclass(frozen=True)
class OpenCVParams:
    """StereoSGBM settings.

    ``P1 = p1_scale * channels * block_size**2`` and likewise P2 (OpenCV's documented
    recipe; channels = 1 since the input is grey). ``speckle_range`` is in px (OpenCV
    multiplies it by 16). ``pad_left`` replicates the left border of both images by
    ``max_disp`` columns before matching and crops it off afterwards, so the first
    numDisparities columns get estimates too. Note that StereoSGBM treats
    ``disp12_max_diff <= 0`` as 1: its left-right check is only loosened by large values.
    """

    block_size: int = 5
    p1_scale: int = 8
    p2_scale: int = 32
    uniqueness_ratio: int = 10
    speckle_window: int = 100
    speckle_range: int = 2
    disp12_max_diff: int = 1
    pre_filter_cap: int = 63
    pad_left: bool = True

    def __post_init__(self) -> None:
        if self.block_size < 1 or self.block_size % 2 == 0:
            raise ConfigError("block_size", f"must be odd and >= 1, got {self.block_size}")
        if not 0 < self.p1_scale < self.p2_scale:
            raise ConfigError(
                "p1_scale/p2_scale", f"need 0 < p1 < p2, got {self.p1_scale}/{self.p2_scale}"
            )
        if self.uniqueness_ratio < 0 or self.speckle_window < 0 or self.speckle_range < 0:
            raise ConfigError("uniqueness/speckle", "must be >= 0")
        if not 1 <= self.pre_filter_cap <= 63:
            raise ConfigError("pre_filter_cap", f"must be in 1..63, got {self.pre_filter_cap}")

    def to_json(self) -> dict[str, int | bool]:
        return asdict(self)

    @classmethod
    def from_json(cls, d: dict[str, object]) -> OpenCVParams:
        """Build from a dict with exactly the field names (ConfigError otherwise)."""
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise ConfigError("opencv params", f"unknown keys {unknown}")
        kw: dict[str, object] = {}
        for k, v in d.items():
            if not isinstance(v, int):  # bool is an int too
                raise ConfigError(k, f"must be an integer or bool, got {v!r}")
            kw[k] = bool(v) if k == "pad_left" else int(v)
        return cls(**kw)  # type: ignore[arg-type]


DEFAULT_PARAMS = OpenCVParams()


def opencv_disparity(
    left: np.ndarray, right: np.ndarray, max_disp: int, mode: Mode, params: OpenCVParams
) -> np.ndarray:
    """Disparity of the left view with cv2.StereoSGBM.

    Args:
        left, right: uint8 (H, W) grey or (H, W, 3) RGB, rectified; colour is made grey.
        max_disp: numDisparities, a positive multiple of 16; estimates lie in [0, max_disp).
        mode: ``"hh"`` (MODE_HH, 8-path full DP) or ``"sgbm"`` (MODE_SGBM, 5 paths).
        params: the settings.

    Returns:
        float32 (H, W) disparity in px, NaN where OpenCV reports no match.
    """
    if mode not in _CV_MODE:
        raise ConfigError("mode", f"must be one of {list(_CV_MODE)}, got {mode!r}")
    if max_disp <= 0 or max_disp % 16:
        raise ConfigError("max_disp", f"must be a positive multiple of 16, got {max_disp}")
    if left.shape[:2] != right.shape[:2]:
        raise ShapeMismatchError("left vs right", left.shape, right.shape)
    gl, gr = _grey_u8(left), _grey_u8(right)
    pad = max_disp if params.pad_left else 0
    if pad:
        gl = cv2.copyMakeBorder(gl, 0, 0, pad, 0, cv2.BORDER_REPLICATE)
        gr = cv2.copyMakeBorder(gr, 0, 0, pad, 0, cv2.BORDER_REPLICATE)
    area = params.block_size**2  # times channels = 1
    matcher = cv2.StereoSGBM.create(  # = cv2.StereoSGBM_create, typed in the stubs
        minDisparity=0,
        numDisparities=max_disp,
        blockSize=params.block_size,
        P1=params.p1_scale * area,
        P2=params.p2_scale * area,
        disp12MaxDiff=params.disp12_max_diff,
        preFilterCap=params.pre_filter_cap,
        uniquenessRatio=params.uniqueness_ratio,
        speckleWindowSize=params.speckle_window,
        speckleRange=params.speckle_range,
        mode=_CV_MODE[mode],
    )
    try:
        raw = matcher.compute(gl, gr)
    except cv2.error as exc:
        raise InputError(f"OpenCV StereoSGBM failed on {gl.shape[1]}x{gl.shape[0]}: {exc}") from exc
    fixed = np.asarray(raw)[:, pad:]
    disp = fixed.astype(np.float32) / np.float32(16.0)
    disp[fixed < 0] = np.nan  # invalid = (minDisparity - 1) * 16
    return disp


ParamsSource = Literal["bubbles", "clean", "default"]


def best_params(mode: Mode, path: Path = PARAMS_FILE, *, bubbles: bool = False) -> OpenCVParams:
    """The swept settings for ``mode`` from ``opencv_params.json``; DEFAULT_PARAMS when the
    file or the mode's entry is absent. A present but malformed file raises FormatError.

    ``bubbles=True`` picks the settings tuned under the bubble overlays (the file's
    ``"bubbles"`` section) and falls back to the clean-tuned ones, then to DEFAULT_PARAMS;
    :func:`tuned_params` also says which of the three was used."""
    return tuned_params(mode, path, bubbles=bubbles)[0]


def tuned_params(
    mode: Mode, path: Path = PARAMS_FILE, *, bubbles: bool = False
) -> tuple[OpenCVParams, ParamsSource]:
    """Like :func:`best_params`, plus where the settings came from: ``"bubbles"`` (tuned with
    bubble overlays), ``"clean"`` (tuned on clean images) or ``"default"``."""
    if not path.is_file():
        return DEFAULT_PARAMS, "default"
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
        sections: list[tuple[ParamsSource, dict[str, Any]]] = [("clean", doc)]
        if bubbles:
            sections.insert(0, ("bubbles", doc.get("bubbles", {})))
        for source, section in sections:
            entry = section.get("modes", {}).get(mode)
            if entry is not None:
                return OpenCVParams.from_json(entry["params"]), source
        return DEFAULT_PARAMS, "default"
    except (OSError, ValueError, AttributeError, KeyError, TypeError, ConfigError) as exc:
        raise FormatError(str(path), f"bad OpenCV params for mode {mode!r} ({exc})") from exc


def _grey_u8(img: np.ndarray) -> np.ndarray:
    if img.dtype != np.uint8:
        raise ValueError(f"expected uint8 images, got {img.dtype}")
    return np.ascontiguousarray(to_grey(img))
