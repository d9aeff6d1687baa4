"""Issue 28 item 4 through the flat port (bench.sizes flatport, run small): boards rendered
through the port at 0.5 and 1.0 m, one calibration band each (edge.geometry.calibrate), a
fish of known length and the calibration board's row of squares rendered through the port,
rectified with the band their distance selects, matched by the default stereo over the whole
frame and measured by edge.measure: within a few per cent of their known lengths, and within
1.5 % with exact correspondences (the calibration's share alone)."""

from __future__ import annotations

import json
from pathlib import Path

from bench import sizes as bench_sizes


def test_flatport_fish_and_board_measure_their_known_lengths(tmp_path: Path) -> None:
    out = tmp_path / "flatport.json"
    rc = bench_sizes.main(["flatport", "--distances", "0.5", "1.0", "--poses", "5",
                           "--places", "1", "--cache", str(tmp_path / "cache"),
                           "--json", str(out)])  # fmt: skip
    assert rc == 0
    doc = json.loads(out.read_text())
    assert [n.split(":")[0] for n in doc["calibration"]] == ["d0.50", "d1.00"]
    assert all("5/5 pairs" in n for n in doc["calibration"])
    assert doc["singles"] == ["single@0.50", "single@1.00"]
    rows = doc["rows"]
    assert [(r["distance_m"], r["target"]) for r in rows] == [
        (0.5, "fish"), (0.5, "board"), (1.0, "fish"), (1.0, "board")]  # fmt: skip
    for r in rows:
        assert r["band"] == f"{r['distance_m']:.2f}"  # the band its distance selects
        got, ideal = r["bands"], r["bands:ideal"]
        assert got is not None and ideal is not None, r
        assert got["flags"] == [], r
        # measured (bench, 640x480): fish -2.5 / -1.5 %, board +2.7 / +1.7 %; ideal <= 1.1 %
        assert abs(got["err_pct"]) < 5.0, r
        assert abs(ideal["err_pct"]) < 1.5, r
        # the other band's calibration, used out of its range, still gives the length
        other = r["single@1.00" if r["distance_m"] == 0.5 else "single@0.50"]
        assert other is not None and abs(other["err_pct"]) < 6.0, r
