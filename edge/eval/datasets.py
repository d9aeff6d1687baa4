"""Scenes laid out like ``shared/data/stereo/<dataset>/<scene>/``.

A scene folder holds ``meta.json``, ``left.*``/``right.*`` (PNG or PPM), the left-view GT
``disp_left.{png,pgm,pfm}`` and optionally ``mask_nonocc.png``. ``meta.json["gt"]`` says how
the GT decodes: ``kind`` (``png8``/``pgm``: 8-bit values, ``pfm``: float32 px), ``divide_by``
(d = value / divide_by) and ``invalid`` (the stored value meaning "unknown": ``"0"``, ``"inf"``).

Disparity convention: a left pixel (x, y) with disparity d matches the right pixel (x - d, y).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from edge.core.errors import FormatError, ImageReadError, InputError, ShapeMismatchError
from edge.formats.images import read_image, to_grey
from edge.formats.pfm import read_pfm

_GT_SUFFIX = {"png8": ".png", "pgm": ".pgm", "pfm": ".pfm"}
_VIEW_SUFFIXES = (".png", ".ppm", ".pgm", ".pnm")


@dataclass(frozen=True, eq=False)
class Scene:
    """One rectified pair with its left-view GT.

    Attributes:
        name: ``"<dataset>/<scene>"``, e.g. ``"middlebury2003/cones"``.
        path: the scene folder.
        left, right: uint8 (H, W, 3) RGB or (H, W) grey, as stored.
        gt: float32 (H, W) disparity of the left view in px, NaN where unknown.
        mask_nonocc: bool (H, W), True where non-occluded (white in the mask), or None.
        max_disp: search range in px shared by every method (see ``search_range``).
    """

    name: str
    path: Path
    left: np.ndarray
    right: np.ndarray
    gt: np.ndarray
    mask_nonocc: np.ndarray | None
    max_disp: int

    @property
    def gt_max(self) -> float:
        """Largest finite GT disparity in px."""
        return float(np.nanmax(self.gt))

    @property
    def shape(self) -> tuple[int, int]:
        """(H, W) of the pair."""
        return (int(self.gt.shape[0]), int(self.gt.shape[1]))


def search_range(gt_max: float) -> int:
    """Disparity search range for a scene whose largest finite GT disparity is ``gt_max`` px.

    The smallest multiple of 16 that is >= 1.1 * gt_max + 1, and at least 16 (OpenCV's
    numDisparities must be a positive multiple of 16).
    """
    if not math.isfinite(gt_max) or gt_max < 0:
        raise ValueError(f"gt_max must be finite and >= 0, got {gt_max}")
    need = 1.1 * gt_max + 1.0
    return max(16, 16 * math.ceil(need / 16.0 - 1e-9))


def find_scenes(data_dir: str | Path) -> list[Path]:
    """Every folder at or below ``data_dir`` holding a ``meta.json``, sorted by path."""
    root = Path(data_dir)
    if not root.is_dir():
        raise InputError(f"{root}: no such data directory")
    return sorted(p.parent for p in root.rglob("meta.json") if p.is_file())


def load_scene(path: str | Path) -> Scene:
    """Load and check one scene folder; GT decoded exactly as its ``meta.json`` says.

    Raises FormatError (bad meta.json, GT or mask), ImageReadError (missing or undecodable
    image) or ShapeMismatchError (right, GT or mask not the left image's size), each
    naming the file.
    """
    folder = Path(path)
    meta = _read_meta(folder / "meta.json")
    kind, divide_by, invalid = _gt_spec(meta, folder / "meta.json")

    left_path, right_path = _find_view(folder, "left"), _find_view(folder, "right")
    left, right = read_image(left_path), read_image(right_path)
    if left.shape[:2] != right.shape[:2]:
        raise ShapeMismatchError(f"{right_path} vs {left_path.name}", right.shape, left.shape)

    gt_path = folder / ("disp_left" + _GT_SUFFIX[kind])
    gt = _decode_gt(gt_path, kind, divide_by, invalid)
    if gt.shape != left.shape[:2]:
        raise ShapeMismatchError(f"{gt_path} vs {left_path.name}", gt.shape, left.shape)
    if not np.isfinite(gt).any():
        raise FormatError(str(gt_path), "GT has no valid disparity")

    mask_path = folder / "mask_nonocc.png"
    mask = None
    if mask_path.exists():
        m = to_grey(read_image(mask_path))
        if m.shape != left.shape[:2]:
            raise ShapeMismatchError(f"{mask_path} vs {left_path.name}", m.shape, left.shape)
        mask = m == 255

    return Scene(
        name=_name(meta, folder),
        path=folder,
        left=left,
        right=right,
        gt=gt,
        mask_nonocc=mask,
        max_disp=search_range(float(np.nanmax(gt))),
    )


def scene_name(path: str | Path) -> str:
    """``"<dataset>/<scene>"`` from the folder's meta.json (``dataset``, ``scene`` keys), else
    ``"<parent folder>/<folder>"``. Reads only meta.json."""
    folder = Path(path)
    return _name(_read_meta(folder / "meta.json"), folder)


def _name(meta: dict[str, object], folder: Path) -> str:
    dataset, scene = meta.get("dataset"), meta.get("scene")
    if isinstance(dataset, str) and isinstance(scene, str) and dataset and scene:
        return f"{dataset}/{scene}"
    f = folder.resolve()
    return f"{f.parent.name}/{f.name}"


def _read_meta(meta_path: Path) -> dict[str, object]:
    try:
        meta = json.loads(meta_path.read_text(encoding="utf-8"))
    except FileNotFoundError as exc:
        raise FormatError(str(meta_path), "no such file") from exc
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise FormatError(str(meta_path), f"not readable JSON ({exc})") from exc
    if not isinstance(meta, dict):
        raise FormatError(str(meta_path), "top level is not a JSON object")
    return meta


def _gt_spec(meta: dict[str, object], meta_path: Path) -> tuple[str, float, str]:
    """-> (kind, divide_by, invalid) from ``meta["gt"]``, validated."""
    gt = meta.get("gt")
    if not isinstance(gt, dict):
        raise FormatError(str(meta_path), 'missing "gt" object (kind, divide_by, invalid)')
    kind = gt.get("kind")
    if kind not in _GT_SUFFIX:
        raise FormatError(str(meta_path), f"gt.kind {kind!r} is not one of {sorted(_GT_SUFFIX)}")
    div = gt.get("divide_by", 1)
    if isinstance(div, bool) or not isinstance(div, int | float) or not div > 0:
        raise FormatError(str(meta_path), f"gt.divide_by {div!r} is not a positive number")
    invalid = str(gt.get("invalid", "inf" if kind == "pfm" else "0")).strip().lower()
    if kind == "pfm" and invalid not in ("inf", "+inf"):
        raise FormatError(str(meta_path), f"gt.invalid {invalid!r} unsupported for pfm (inf)")
    if kind != "pfm" and not invalid.isdigit():
        raise FormatError(str(meta_path), f"gt.invalid {invalid!r} is not an 8-bit value")
    return str(kind), float(div), invalid


def _find_view(folder: Path, stem: str) -> Path:
    for suffix in _VIEW_SUFFIXES:
        p = folder / (stem + suffix)
        if p.is_file():
            return p
    names = "/".join(stem + s for s in _VIEW_SUFFIXES)
    raise ImageReadError(str(folder / (stem + ".png")), f"no such file (looked for {names})")


def _decode_gt(gt_path: Path, kind: str, divide_by: float, invalid: str) -> np.ndarray:
    """GT file -> float32 (H, W) px, NaN where the stored value is the ``invalid`` one."""
    if kind == "pfm":
        d = read_pfm(gt_path)  # non-finite -> NaN
        if d.ndim != 2:
            raise FormatError(str(gt_path), f"expected a 1-channel PFM (Pf), got shape {d.shape}")
        return (d / np.float32(divide_by)).astype(np.float32)
    raw = _read_u8_map(gt_path)
    d = raw.astype(np.float32) / np.float32(divide_by)
    d[raw == int(invalid)] = np.nan
    return d


def _read_u8_map(p: Path) -> np.ndarray:
    """8-bit single-channel image -> uint8 (H, W); refuses 16-bit or true-colour maps."""
    if not p.is_file():
        raise ImageReadError(str(p), "no such file")
    buf = np.fromfile(str(p), dtype=np.uint8)
    if buf.size == 0:
        raise FormatError(str(p), "file is empty")
    img = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED)
    if img is None:
        raise FormatError(str(p), "not a decodable 8-bit PNG/PGM")
    if img.dtype != np.uint8:
        raise FormatError(str(p), f"expected 8-bit values, got {img.dtype}")
    if img.ndim == 3:
        if not all(np.array_equal(img[:, :, 0], img[:, :, c]) for c in range(1, img.shape[2])):
            raise FormatError(str(p), f"expected a grey map, got {img.shape[2]} distinct channels")
        img = img[:, :, 0]
    return np.ascontiguousarray(img)
