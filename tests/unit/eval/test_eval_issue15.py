"""Issue 15's evaluation: guided and fused methods, and the unfilled map scored beside."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from edge.core.errors import ConfigError
from edge.eval.datasets import load_scene
from edge.eval.metrics import score
from edge.eval.runner import evaluate
from edge.formats.images import to_grey


def test_ours_scores_the_unfilled_map_beside_the_filled_one(png8_scene: Path) -> None:
    from dataclasses import replace

    from edge.pipeline import default_params
    from edge.stereo import StereoMatcher

    rep = evaluate(png8_scene.parents[1], "ours")
    m = rep.mean
    assert m.bad_2_raw is not None and m.density_raw is not None and m.bad_2_valid is not None
    assert 0 < m.density_raw <= m.density and m.bad_2 <= m.bad_2_raw
    # sparse bad-2 = the invalid share + the bad share of the valid ones (one scene)
    want = (1 - m.density_raw) + m.density_raw * m.bad_2_valid
    assert m.bad_2_raw == pytest.approx(want, abs=1e-9)
    # the runner's fill is the matcher's own: the main scores are what fill=True gives
    sc = load_scene(png8_scene)
    params = replace(default_params("census"), fill=True)
    dense = StereoMatcher(sc.shape, sc.max_disp, params=params)
    d = dense.compute(to_grey(sc.left), to_grey(sc.right))
    assert score(d, sc.gt).bad_2 == pytest.approx(m.bad_2, abs=1e-12)
    assert rep.settings["fill"] is True


def test_guided_method_runs_with_the_guided_settings(png8_scene: Path) -> None:
    data = png8_scene.parents[1]
    uni = evaluate(data, "ours")
    gd = evaluate(data, "ours-guided")
    assert gd.settings["penalties"] == "guided" and uni.settings["penalties"] == "uniform"
    assert np.isfinite(gd.mean.bad_2) and gd.mean.density_raw is not None


def test_model_argument_only_for_learned_methods(png8_scene: Path) -> None:
    with pytest.raises(ConfigError, match="unknown"):
        evaluate(png8_scene.parents[1], "ours-guided:msnet1_trans")


def test_runner_fill_keeps_the_methods_run_bound(png8_scene: Path) -> None:
    from edge.eval.runner import _run
    from edge.stereo import SGMParams, StereoMatcher

    sc = load_scene(png8_scene)
    params = SGMParams(uniqueness=20)  # many holes, some wide
    fn = StereoMatcher(sc.shape, sc.max_disp, params=params).compute
    dense = _run(sc, fn, sc.left, sc.right, sc.name, fill=True)
    bounded = _run(sc, fn, sc.left, sc.right, sc.name, fill=True, max_run=2)
    assert bounded.density_raw == dense.density_raw < dense.density
    assert dense.density_raw < bounded.density < dense.density
    # the bounded fill is the matcher's own with the same bound
    filled = StereoMatcher(
        sc.shape, sc.max_disp, params=SGMParams(uniqueness=20, fill=True, fill_max_run=2)
    ).compute(to_grey(sc.left), to_grey(sc.right))
    assert score(filled, sc.gt).density == pytest.approx(bounded.density, abs=1e-12)
