"""The auv-edge command: stereo on the sample pair, demo, and one-line errors (exit 2)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from edge.cli import main
from edge.formats.images import read_image, write_image
from edge.formats.pfm import read_pfm

SAMPLE = Path(__file__).resolve().parents[2] / "edge" / "data" / "middlebury2003_cones"


def test_stereo_writes_pfm_and_colour_png(tmp_path, capsys) -> None:
    out, png = tmp_path / "d.pfm", tmp_path / "d.png"
    rc = main(["stereo", str(SAMPLE / "left.png"), str(SAMPLE / "right.png"), "-o", str(out),
               "--max-disp", "64", "--color", str(png)])  # fmt: skip
    assert rc == 0
    disp = read_pfm(out)
    assert disp.shape == (375, 450)
    valid = np.isfinite(disp)
    assert 0.7 < valid.mean() < 1.0 and disp[valid].max() < 64
    colour = read_image(png)
    assert colour.shape == (375, 450, 3) and (colour[~valid] == 0).all()
    assert "d.pfm" in capsys.readouterr().out


def test_stereo_median_keeps_holes_and_smooths(tmp_path) -> None:
    args = ["stereo", str(SAMPLE / "left.png"), str(SAMPLE / "right.png"), "--max-disp", "64"]
    assert main([*args, "-o", str(tmp_path / "a.pfm")]) == 0
    assert main([*args, "-o", str(tmp_path / "b.pfm"), "--median", "5"]) == 0
    a, b = read_pfm(tmp_path / "a.pfm"), read_pfm(tmp_path / "b.pfm")
    np.testing.assert_array_equal(np.isfinite(a), np.isfinite(b))  # no hole filled or made
    both = np.isfinite(a)
    assert np.mean(a[both] != b[both]) > 0.5  # subpixel values move a little ...
    assert np.median(np.abs(a[both] - b[both])) < 0.3  # ... not far

    # smoother: smaller differences between horizontal neighbours
    def rough(d: np.ndarray) -> float:
        return float(np.nanmedian(np.abs(np.diff(d, axis=1))))

    assert rough(b) <= rough(a)


def test_stereo_accepts_grey_ppm_pgm(tmp_path) -> None:
    left = read_image(SAMPLE / "left.png", grey=True)[100:200, 100:260]
    right = read_image(SAMPLE / "right.png", grey=True)[100:200, 100:260]
    write_image(tmp_path / "l.pgm", left)
    write_image(tmp_path / "r.ppm", np.dstack([right] * 3))
    rc = main(["stereo", str(tmp_path / "l.pgm"), str(tmp_path / "r.ppm"),
               "-o", str(tmp_path / "o.pfm"), "--max-disp", "48", "--paths", "4"])  # fmt: skip
    assert rc == 0 and read_pfm(tmp_path / "o.pfm").shape == (100, 160)


def _run(*argv: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "edge.cli", *argv], capture_output=True,
                          text=True, timeout=120)  # fmt: skip


@pytest.mark.parametrize(
    "case,expect",
    [
        ("mismatch", "sizes differ"),
        ("missing", "no such file"),
        ("garbage", "not a readable image"),
        ("maxdisp", "--max-disp"),
        ("wide", "exceeds width"),
        ("negative", "must be >= 0"),
    ],
)
def test_stereo_errors_are_one_line_exit_2(tmp_path, case, expect) -> None:
    left, right = str(SAMPLE / "left.png"), str(SAMPLE / "right.png")
    out = str(tmp_path / "o.pfm")
    small = tmp_path / "small.png"
    write_image(small, np.zeros((10, 10), np.uint8))
    (tmp_path / "garbage.png").write_bytes(b"\x89PNG not really")
    argv = {
        "mismatch": [left, str(small), "-o", out, "--max-disp", "8"],
        "missing": [left, str(tmp_path / "nope.png"), "-o", out, "--max-disp", "8"],
        "garbage": [str(tmp_path / "garbage.png"), right, "-o", out, "--max-disp", "8"],
        "maxdisp": [left, right, "-o", out, "--max-disp", "4", "--min-disp", "4"],
        "wide": [left, right, "-o", out, "--max-disp", "1000"],
        "negative": [left, right, "-o", out, "--max-disp", "-3"],
    }[case]
    res = _run("stereo", *argv)
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and expect in lines[0], res.stderr
    assert not Path(out).exists()


def test_unwritable_output_is_a_clean_error(tmp_path) -> None:
    res = _run("stereo", str(SAMPLE / "left.png"), str(SAMPLE / "right.png"),
               "-o", str(tmp_path / "no" / "such" / "dir.pfm"), "--max-disp", "16")  # fmt: skip
    assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1


def test_demo_scores_the_sample(tmp_path, capsys) -> None:
    assert main(["demo", "-o", str(tmp_path)]) == 0
    text = capsys.readouterr().out
    assert "bad-2.0" in text and (tmp_path / "demo_disparity.png").is_file()
    bad2 = float(text.split("bad-2.0 ")[1].split("%")[0])
    assert 0 < bad2 < 30


def test_eval_cli_on_sample_folder(tmp_path, capsys) -> None:
    rc = main(["eval", str(SAMPLE.parent), "--method", "ours", "--json", str(tmp_path / "r.json")])
    assert rc == 0
    assert "middlebury2003/cones" in capsys.readouterr().out
    assert (tmp_path / "r.json").stat().st_size > 100
    assert main(["eval", str(tmp_path / "none")]) == 2


def test_cnn_cost_with_missing_or_corrupt_model_names_file_and_hash(tmp_path, capsys) -> None:
    import json

    args = ["stereo", str(SAMPLE / "left.png"), str(SAMPLE / "right.png"),
            "-o", str(tmp_path / "o.pfm"), "--max-disp", "64", "--cost", "cnn"]  # fmt: skip
    card = {"sha256": "ab" * 32, "architecture": {"feat": 8, "scales": 1}}
    (tmp_path / "m.json").write_text(json.dumps(card))
    assert main([*args, "--model", str(tmp_path / "m.onnx")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "m.onnx" in err and "ab" * 32 in err
    (tmp_path / "m.onnx").write_bytes(b"\0" * 100)
    assert main([*args, "--model", str(tmp_path / "m.onnx")]) == 2
    err = capsys.readouterr().err
    assert "corrupt" in err and "ab" * 32 in err
    assert not (tmp_path / "o.pfm").exists()
    assert main([*args[:-2], "--cost", "census", "--segment"]) == 2
    assert "--segment needs --cost cnn" in capsys.readouterr().err
