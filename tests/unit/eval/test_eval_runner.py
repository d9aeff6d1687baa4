from __future__ import annotations

import json
import sys
import types
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from eval_synth import SHARED_DATA, write_png8_scene

from edge.core.errors import ConfigError, InputError
from edge.eval.runner import METHODS, Method, condition_seed, evaluate, render_table


def test_opencv_sgbm_on_a_synthetic_scene(png8_scene: Path) -> None:
    data = png8_scene.parents[1]
    lines: list[str] = []
    rep = evaluate(data, "opencv-sgbm", progress=lines.append)
    assert [r.name for r in rep.rows] == ["synth/shift7"]
    row = rep.rows[0]
    assert row.bad_2 < 0.05 and row.density > 0.95 and row.mean_abs_err < 0.5
    assert row.bad_2_nonocc is not None and row.bad_2_nonocc < 0.05
    assert row.max_disp == 16 and row.runtime_s > 0
    assert rep.mean.bad_2 == pytest.approx(row.bad_2)
    assert len(lines) == 1 and "synth/shift7" in lines[0]
    assert rep.settings["mode"] == "sgbm" and not rep.bubbles
    table = render_table(rep)
    assert "synth/shift7" in table and "mean" in table
    doc = rep.to_json()
    json.dumps(doc, allow_nan=False)
    assert doc["method"] == "opencv-sgbm" and doc["scenes"][0]["name"] == "synth/shift7"


def test_scene_selection_and_errors(tmp_path: Path) -> None:
    for name in ("a", "b"):
        write_png8_scene(tmp_path / "synth" / name, shift=5)
    rep = evaluate(tmp_path, "opencv-hh", scenes=["synth/b"])
    assert [r.name for r in rep.rows] == ["synth/b"]
    with pytest.raises(ConfigError, match="synth/nope"):
        evaluate(tmp_path, "opencv-hh", scenes=["synth/nope"])
    with pytest.raises(ConfigError, match="method"):
        evaluate(tmp_path, "no-such-method")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="no scene"):
        evaluate(tmp_path / "empty", "opencv-hh")


def test_registry_accepts_a_new_method_with_warmup(
    png8_scene: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    calls: list[tuple[int, int]] = []

    def build(shape: tuple[int, int], max_disp: int):  # the GT itself: a perfect method
        def fn(left: np.ndarray, right: np.ndarray) -> np.ndarray:
            calls.append(left.shape)
            assert left.ndim == 2 and left.dtype == np.uint8  # grey in
            d = np.full(shape, 7.0, np.float32)
            d[:, :7] = np.nan
            return d

        return fn

    monkeypatch.setitem(METHODS, "perfect", lambda: Method({"k": 1}, build, warmup=True))
    rep = evaluate(png8_scene.parents[1], "perfect")
    assert len(calls) == 2  # one untimed warm-up + one timed run
    assert rep.rows[0].bad_2 == 0.0 and rep.rows[0].density == 1.0


@dataclass(frozen=True)
class _Cond:
    name: str


def test_bubbles_use_every_condition_with_stable_seeds(
    png8_scene: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    seen: list[tuple[str, int, float]] = []

    def overlay_bubbles_with_disparity(left, right, condition, scene_max_disp: float, seed: int):
        seen.append((condition.name, seed, scene_max_disp))
        cov = np.zeros(left.shape[:2], bool)
        cov[:4] = True
        bub = np.where(cov, np.float32(7.0), np.float32(np.nan))  # at the GT: never "at bubble"
        return left.copy(), right.copy(), cov, bub

    fake = types.ModuleType("edge.sim.bubbles")
    fake.PAPER_CONDITIONS = [_Cond("small-far-low"), _Cond("large-near-high")]  # type: ignore[attr-defined]
    fake.overlay_bubbles_with_disparity = overlay_bubbles_with_disparity  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, "edge.sim.bubbles", fake)

    data = png8_scene.parents[1]
    clean = evaluate(data, "opencv-sgbm")
    rep = evaluate(data, "opencv-sgbm", bubbles=True, seed=3)
    assert [s[0] for s in seen] == ["small-far-low", "large-near-high"]
    assert [s[1] for s in seen] == [condition_seed(3, "synth/shift7", k) for k in (0, 1)]
    assert all(s[2] == 7.0 for s in seen)  # max finite GT
    assert [c.name for c in rep.conditions] == ["small-far-low", "large-near-high"]
    # the fake overlay changes nothing, so every score equals the clean one
    assert rep.rows[0].bad_2 == pytest.approx(clean.rows[0].bad_2)
    assert rep.conditions[1].bad_2 == pytest.approx(clean.rows[0].bad_2)
    assert rep.rows[0].coverage == pytest.approx(4 / 64)
    assert rep.rows[0].at_bubble == 0.0 and clean.rows[0].at_bubble is None
    assert len(rep.to_json()["cells"]) == 2
    assert "large-near-high" in render_table(rep)


def test_condition_seed_is_stable() -> None:
    assert condition_seed(0, "middlebury2003/cones", 0) == condition_seed(
        0, "middlebury2003/cones", 0
    )
    assert len({condition_seed(0, "s", k) for k in range(8)}) == 8
    assert condition_seed(1, "s", 0) != condition_seed(0, "s", 0)
    assert condition_seed(0, "middlebury2003/cones", 5) == PINNED_SEED  # sha256-based, not hash()
    assert 0 <= PINNED_SEED < 2**31


PINNED_SEED = 1945535605


def test_shared_data_one_scene() -> None:
    stereo = SHARED_DATA / "stereo"
    if not stereo.is_dir():
        pytest.skip("../shared/data not present")
    rep = evaluate(stereo, "opencv-sgbm", scenes=["middlebury2001/tsukuba"])
    assert rep.rows[0].bad_2 < 0.2 and rep.rows[0].bad_2_nonocc is not None


def test_bubbles_with_the_real_simulator(png8_scene: Path) -> None:
    bubbles = pytest.importorskip("edge.sim.bubbles")
    rep = evaluate(png8_scene.parents[1], "opencv-sgbm", bubbles=True)
    assert [c.name for c in rep.conditions] == [c.name for c in bubbles.PAPER_CONDITIONS]
    assert len(rep.to_json()["cells"]) == len(bubbles.PAPER_CONDITIONS)
    again = evaluate(png8_scene.parents[1], "opencv-sgbm", bubbles=True)
    assert again.rows[0].bad_2 == rep.rows[0].bad_2  # deterministic seeds
    assert rep.rows[0].coverage is not None and rep.rows[0].coverage > 0
