"""``auv-edge report`` of a short recording of the simulated rig: the target's length plot,
the per-target table with the values ``auv-edge measure`` gives, the left thumbnails beside
the disparity with the measured axis drawn; a recording that cannot be measured says why."""

from __future__ import annotations

import base64
import csv
import html
import re
from pathlib import Path

import cv2
import numpy as np
import pytest
from test_measure_command import _record

from edge import cli
from edge.log.reader import open_recording
from edge.runtime.measure import measure_recording


@pytest.fixture(autouse=True)
def _register(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr("edge.cli.COMMAND_MODULES", ("edge.commands.log", "edge.commands.measure"))


def _images(page: str) -> list[tuple[str, np.ndarray]]:
    out = []
    for alt, b64 in re.findall(r"<img alt='([^']*)' src='data:image/png;base64,([^']+)'", page):
        img = cv2.imdecode(np.frombuffer(base64.b64decode(b64), np.uint8), cv2.IMREAD_COLOR)
        assert img is not None
        out.append((html.unescape(alt), img))
    return out


def test_the_report_shows_the_measurement(tmp_path: Path) -> None:
    path = _record(tmp_path / "rec")
    assert cli.main(["report", str(path), "-o", str(tmp_path / "rep")]) == 0
    page = (tmp_path / "rep" / "report.html").read_text()
    assert cli.main(["measure", str(path), "-o", str(tmp_path / "m.csv"), "--quiet"]) == 0
    with open(tmp_path / "m.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    with open(tmp_path / "m-targets.csv", newline="") as f:
        targets = list(csv.DictReader(f))
    assert rows and any(t["n_used"] != "0" for t in targets)

    # the plot: one dot per measured frame and target (filled: counted), a band per target
    # with an estimate; each dot at its length
    svg = re.search(r"<svg[^>]*class='length-plot'.*?</svg>", page, re.S)
    assert svg is not None, "no length plot"
    dots = re.findall(r"<circle class='(used|flagged)'", svg.group(0))
    assert len(dots) == len(rows)
    assert dots.count("used") == sum(r["used"] == "1" for r in rows)
    bands = re.findall(r"<rect class='ci' data-target='(\d+)'", svg.group(0))
    assert sorted(bands) == sorted(t["target_id"] for t in targets if t["n_used"] != "0")

    # the table: the measure command's values, per target
    table = re.search(r"<table class='targets'>(.*?)</table>", page, re.S)
    assert table is not None
    cells = [re.findall(r"<td>([^<]*)</td>", r) for r in re.findall(r"<tr>(.*?)</tr>", table[1])]
    cells = [c for c in cells if c]
    measured = [t for t in targets if t["n_used"] != "0"]
    assert [c[0] for c in cells] == [t["target_id"] for t in measured]
    # the candidates with every frame flagged: named on one line, with their flags
    others = [t for t in targets if t["n_used"] == "0"]
    line = re.search(r"<p class='candidates'>([^<]*)</p>", page)
    assert (line is not None) == bool(others)
    for t in others:
        assert f"{t['target_id']}: {t['n_frames']} (" in html.unescape(line[1])  # type: ignore[index]
    for c, t in zip(cells, measured, strict=True):
        n_flagged = int(t["n_frames"]) - int(t["n_used"])
        assert c[2] == f"{t['n_used']} of {t['n_frames']}"
        assert c[3].split()[0] == str(n_flagged)
        if t["n_used"] != "0":
            assert c[4] == f"{float(t['length_m']):.3f} +- {float(t['length_se_m']):.3f}"
            assert c[5] == f"{float(t['length_lo95_m']):.3f} - {float(t['length_hi95_m']):.3f}"
            assert c[6].startswith(f"{float(t['height_m']):.3f} +- ")
            assert c[7] == f"{float(t['range_m']):.3f}"
    shown = table[1] + (line[1] if line is not None else "")
    for r in rows:  # the flags named in the table (or the candidates' line) are the CSV's
        for fl in filter(None, r["flags"].split(";")):
            assert fl in shown

    # the thumbnails: each left image beside its disparity, the axis drawn on the left
    images = _images(page)
    kinds = [a.split(" seq")[0] for a, _ in images]
    assert kinds[1::2] == ["disparity"] * (len(kinds) // 2) and len(kinds) % 2 == 0
    assert all(k.startswith("left") for k in kinds[::2])
    result = measure_recording(open_recording(path))
    by_seq = {f.seq: f for f in result.frames}
    marked = 0
    for alt, img in images[::2]:
        seq = int(re.search(r"seq (\d+)", alt)[1])  # type: ignore[index]
        targets_here = by_seq[seq].targets if seq in by_seq else ()
        assert (alt.startswith("left, measured axis")) == bool(targets_here)
        for _tid, m in targets_here:  # a dot in the axis's colour at each end point
            k = img.shape[1] / 640
            flagged = bool(m.flags)
            want = np.array((0, 140, 255) if flagged else (60, 220, 40))
            for x, y in m.ends_px:
                px = img[round(y * k), round(x * k)].astype(int)
                assert np.abs(px - want).max() <= 40, (seq, px, want)
            marked += 1
    assert marked, "no thumbnail with a measured axis"


def test_a_recording_without_what_a_measurement_needs_says_so(tmp_path: Path) -> None:
    path = _record(tmp_path / "rec", disparity=False)
    assert cli.main(["report", str(path), "-o", str(tmp_path / "rep")]) == 0
    page = (tmp_path / "rep" / "report.html").read_text()
    assert "not measured: the recording has no /stereo/disparity" in page
    assert "class='length-plot'" not in page
    # --rematch computes the disparity again from the recorded pair: then it measures
    assert cli.main(["report", str(path), "-o", str(tmp_path / "rep2"), "--rematch"]) == 0
    page = (tmp_path / "rep2" / "report.html").read_text()
    assert "not measured" not in page and "class='length-plot'" in page
    assert "--rematch: the disparity over the whole frame" in page


def test_batch_measure_skips_an_output_it_cannot_measure_and_names_it(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """edge.fleet.job.measure_outputs (batch --measure after the merge): a recording without
    disparity gets no CSVs and no summary rows, and is named; the other is measured."""
    from edge.fleet.job import MEASURE_SUMMARY, measure_outputs

    good = _record(tmp_path / "a")
    bad = _record(tmp_path / "b", disparity=False)
    out = tmp_path / "out"
    out.mkdir()
    paths = [out / "good.mcap", out / "bad.mcap"]
    paths[0].write_bytes(good.read_bytes())
    paths[1].write_bytes(bad.read_bytes())
    rows = measure_outputs(out, paths)
    err = capsys.readouterr().err
    assert f"{paths[1]}: not measured, it has no /stereo/disparity" in err
    assert rows and {r["recording"] for r in rows} == {"good"}
    assert (out / "good-measure.csv").is_file() and (out / "good-measure-targets.csv").is_file()
    assert not (out / "bad-measure.csv").exists()
    with open(out / MEASURE_SUMMARY, newline="") as f:
        assert list(csv.DictReader(f)) == rows


def test_candidates_with_every_frame_flagged_are_named_not_tabled() -> None:
    """A target with no unflagged frame (a piece of the mask on the background) has no value:
    the table holds the measured ones; the others are named on one line with their frames
    and flags; with none measured the report says so."""
    from edge.log.report import MeasurementView, _measurement_section

    def row(tid: str, used: str, n: str, why: str, length: str) -> dict[str, str]:
        return {"target": tid, "frames used": f"{used} of {n}", "frames flagged (why)": why,
                "length (m)": length}  # fmt: skip

    fish = row("1", "5", "6", "1 (edge 1)", "0.301 +- 0.004")
    rock = row("2", "0", "3", "3 (sparse 3)", "-")
    page = _measurement_section(MeasurementView(table=[fish, rock]))
    table = re.search(r"<table class='targets'>(.*?)</table>", page, re.S)
    assert table is not None and "0.301 +- 0.004" in table[1] and "sparse" not in table[1]
    line = re.search(r"<p class='candidates'>([^<]*)</p>", page)
    assert line is not None and "1 other candidate," in line[1] and "2: 3 (sparse 3)" in line[1]
    alone = _measurement_section(MeasurementView(table=[rock]))
    assert "<table" not in alone and "no target with an unflagged frame" in alone
    assert "2: 3 (sparse 3)" in alone
    assert "no target found in any frame" in _measurement_section(MeasurementView())
