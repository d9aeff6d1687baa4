"""Bubble-tuned OpenCV settings: lookup, fallback, and the runner picking them."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from edge.core.errors import FormatError
from edge.eval import runner
from edge.eval.baselines import DEFAULT_PARAMS, OpenCVParams, best_params, tuned_params

CLEAN = OpenCVParams(block_size=3, uniqueness_ratio=0)
BUBBLY = OpenCVParams(block_size=11, p1_scale=16, p2_scale=64)


def _write(path: Path, clean: dict[str, object], bubbles: dict[str, object] | None) -> Path:
    doc: dict[str, object] = {"modes": clean}
    if bubbles is not None:
        doc["bubbles"] = {"modes": bubbles}
    path.write_text(json.dumps(doc))
    return path


def test_bubbles_section_is_preferred(tmp_path: Path) -> None:
    f = _write(
        tmp_path / "p.json",
        {"hh": {"params": CLEAN.to_json()}},
        {"hh": {"params": BUBBLY.to_json()}},
    )
    assert best_params("hh", f) == CLEAN
    assert best_params("hh", f, bubbles=True) == BUBBLY
    assert tuned_params("hh", f, bubbles=True) == (BUBBLY, "bubbles")
    assert tuned_params("hh", f) == (CLEAN, "clean")


def test_fallback_clean_then_default(tmp_path: Path) -> None:
    f = _write(tmp_path / "p.json", {"hh": {"params": CLEAN.to_json()}}, None)
    assert tuned_params("hh", f, bubbles=True) == (CLEAN, "clean")  # no bubbles section
    f = _write(f, {"hh": {"params": CLEAN.to_json()}}, {"sgbm": {"params": BUBBLY.to_json()}})
    assert tuned_params("hh", f, bubbles=True) == (CLEAN, "clean")  # mode not bubble-swept
    assert tuned_params("sgbm", f, bubbles=True) == (BUBBLY, "bubbles")  # no clean entry needed
    assert tuned_params("sgbm", f) == (DEFAULT_PARAMS, "default")
    assert tuned_params("hh", tmp_path / "absent.json", bubbles=True) == (DEFAULT_PARAMS, "default")


def test_malformed_bubbles_section_raises(tmp_path: Path) -> None:
    f = _write(tmp_path / "p.json", {}, {"hh": {"params": {"block_size": "five"}}})
    assert best_params("hh", f) == DEFAULT_PARAMS  # the clean lookup does not read it
    with pytest.raises(FormatError, match=r"p\.json"):
        best_params("hh", f, bubbles=True)


def test_runner_uses_bubble_tuned_settings(monkeypatch: pytest.MonkeyPatch) -> None:
    seen: list[bool] = []

    def fake(mode: str, path: Path = Path(), *, bubbles: bool = False) -> tuple[OpenCVParams, str]:
        seen.append(bubbles)
        return (BUBBLY, "bubbles") if bubbles else (CLEAN, "clean")

    monkeypatch.setattr(runner, "tuned_params", fake)
    clean = runner.METHODS["opencv-hh"]()
    bubbly = runner.BUBBLE_METHODS["opencv-hh"]()
    assert seen == [False, True]
    assert clean.settings["params_tuned_on"] == "clean" and clean.settings["block_size"] == 3
    assert bubbly.settings["params_tuned_on"] == "bubbles" and bubbly.settings["block_size"] == 11
    assert set(runner.BUBBLE_METHODS) <= set(runner.METHODS)
