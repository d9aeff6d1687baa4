"""`auv-edge batch` on a local Ray cluster on loopback with 2 workers (issue 20).

Four small sim recordings (320x240, census, 8 frames, about two frames per MCAP chunk) are
reprocessed in ranges of two chunks' frames; each merged output must hold the same frame
messages, byte for byte and numbered alike, as ``auv-edge replay`` of its file. A second
run skips every range; a worker SIGKILLed in the middle of a range is restarted by Ray, the
range redone, and the output is unchanged, with every range in it once.
"""

from __future__ import annotations

import json
import os
import signal
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

ray = pytest.importorskip("ray", reason="ray is not installed (the [fleet] extra)")

from edge.cli import main  # noqa: E402
from edge.fleet.job import run_batch  # noqa: E402
from edge.fleet.ray_exec import RayExecutor  # noqa: E402
from edge.log.reader import open_recording  # noqa: E402
from edge.log.schemas import FRAME_TOPICS, LEFT_IMAGE, TF  # noqa: E402

FRAMES = 8
SMALL = {
    "camera.width": "320", "camera.height": "240", "camera.sim.realtime": "false",
    "stereo.cost": "census", "stereo.segment": "false", "stereo.max_disp": "32",
    "stereo.threads": "1", "recorder.fsync": "off", "recorder.chunk_mb": "1.0",
}  # fmt: skip


def _sets(over: dict[str, str]) -> list[str]:
    return [x for k, v in over.items() for x in ("--set", f"{k}={v}")]


@pytest.fixture(scope="module")
def recordings(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Path]]:
    """Four recordings in a folder, and each one's sequential replay."""
    root = tmp_path_factory.mktemp("fleet")
    inp, ref = root / "in", root / "ref"
    inp.mkdir()
    ref.mkdir()
    refs = {}
    for i in range(4):
        rec = inp / f"dive{i}.mcap"
        args = ["run", "--frames", str(FRAMES), "-o", str(rec), "--quiet"]
        assert main([*args, *_sets({**SMALL, "camera.sim.seed": str(10 + i)})]) == 0
        refs[rec.stem] = ref / f"dive{i}.mcap"
        assert main(["replay", str(rec), "-o", str(refs[rec.stem]), "--quiet"]) == 0
    return inp, refs


@pytest.fixture(scope="module")
def cluster() -> Iterator[None]:
    """A local Ray cluster on loopback with 2 CPUs (2 single-threaded workers)."""
    ray.init(
        num_cpus=2, include_dashboard=False, log_to_driver=False,
        _node_ip_address="127.0.0.1", configure_logging=False,
    )  # fmt: skip
    try:
        yield
    finally:
        ray.shutdown()


def _frame_messages(path: Path) -> list[tuple[str, int, int, bytes]]:
    """(topic, seq, stamp, bytes) of every frame message (images, calibration, disparity,
    points, /tf), in file order."""
    rec = open_recording(path)
    return [
        (t, m.sequence, m.log_time, bytes(m.data)) for t, _, m in rec.messages((*FRAME_TOPICS, TF))
    ]


def _assert_equal_to_replay(out: Path, refs: dict[str, Path]) -> None:
    for name, ref in refs.items():
        got, want = _frame_messages(out / f"{name}.mcap"), _frame_messages(ref)
        assert len(want) > FRAMES  # several topics per frame
        assert [g[:3] for g in got] == [w[:3] for w in want], name
        assert got == want, f"{name}: the frames differ from the replay's"
        seqs = [m.sequence for _, _, m in open_recording(out / f"{name}.mcap").messages(
            (LEFT_IMAGE,))]  # fmt: skip
        assert seqs == list(range(FRAMES))  # every frame once, numbered as the replay


def _manifest(out: Path) -> dict[str, Any]:
    return json.loads((out / "manifest.json").read_text())  # type: ignore[no-any-return]


def test_batch_equals_replay_and_resumes(
    recordings: tuple[Path, dict[str, Path]],
    cluster: None,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    inp, refs = recordings
    out = tmp_path / "out"
    args = ["batch", str(inp), "-o", str(out), "--workers", "2", "--range-frames", "3"]
    assert main(args) == 0
    cap = capsys.readouterr()
    assert "frames/s" in cap.err
    _assert_equal_to_replay(out, refs)
    m = _manifest(out)
    assert len(m["ranges"]) >= 8  # more than one range per recording
    assert len({e["pid"] for e in m["ranges"].values()}) == 2  # both workers took ranges
    rows = (out / "summary.csv").read_text().splitlines()
    assert rows[0].startswith("recording,frames,ranges,reproduced")
    assert sorted(r.split(",")[:2] for r in rows[1:]) == [[n, str(FRAMES)] for n in sorted(refs)]
    assert all(r.split(",")[3] == "yes" for r in rows[1:])  # config unchanged: bit for bit
    assert "Fleet reprocessing" in (out / "report.html").read_text()

    # a re-run does nothing: every range is in the manifest with its digests
    stamps = {p.name: p.stat().st_mtime_ns for p in out.glob("*.mcap")}
    assert main(args) == 0
    err = capsys.readouterr().err
    total = len(m["ranges"])
    assert f"ranges {total}/{total}" in err.splitlines()[0]
    assert {p.name: p.stat().st_mtime_ns for p in out.glob("*.mcap")} == stamps
    assert _manifest(out)["ranges"] == m["ranges"]


class _Killing(RayExecutor):
    """A RayExecutor whose test thread SIGKILLs one worker once it has started a range."""

    def __init__(self, parts: Path) -> None:
        super().__init__(2, 1)
        self.parts = parts
        self.killed: tuple[int, str] | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def __enter__(self) -> _Killing:
        super().__enter__()
        pids = set(self.pids())  # the method the actors expose
        assert len(pids) == 2
        # single-threaded workers: one core each, the Numba kernels included
        assert ray.get([a.numba_threads.remote() for a in self.actors]) == [1, 1]

        def watch() -> None:
            while not self._stop.wait(0.01):
                for tmp in self.parts.glob("*/*.tmp-*"):
                    pid = int(tmp.name.split(".tmp-")[1].split("-")[0])
                    if pid in pids and tmp.is_dir():
                        os.kill(pid, signal.SIGKILL)
                        self.killed = (pid, f"{tmp.parent.name}/{tmp.name.split('.')[0]}")
                        return

        self._thread = threading.Thread(target=watch, name="killer")
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
        super().__exit__(*exc)


def test_worker_killed_mid_range(
    recordings: tuple[Path, dict[str, Path]], cluster: None, tmp_path: Path
) -> None:
    inp, refs = recordings
    out = tmp_path / "out"
    made: list[_Killing] = []

    def executor(plans: Any) -> _Killing:
        made.append(_Killing(out / "parts"))
        return made[0]

    rows = run_batch([inp], out, {}, executor, min_frames=3)
    ex = made[0]
    assert ex.killed is not None, "no range was seen running"
    pid, key = ex.killed
    m = _manifest(out)
    assert m["ranges"][key]["pid"] != pid  # redone by the restarted worker
    assert [r["frames"] for r in rows] == [FRAMES] * 4
    parts = sorted(p.relative_to(out / "parts") for p in (out / "parts").glob("*/*"))
    assert [str(p) for p in parts] == sorted(m["ranges"])  # each range once, no leftovers
    _assert_equal_to_replay(out, refs)


@pytest.fixture(scope="module")
def windowed(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Path]]:
    """Two recordings on the default path (segmentation, the target window whose band follows
    the frames before), and each one's sequential replay."""
    root = tmp_path_factory.mktemp("windowed")
    inp, ref = root / "in", root / "ref"
    inp.mkdir()
    ref.mkdir()
    refs = {}
    over = {**SMALL, "stereo.segment": "true"}
    for i in range(2):
        rec = inp / f"reef{i}.mcap"
        args = ["run", "--frames", str(FRAMES), "-o", str(rec), "--quiet"]
        assert main([*args, *_sets({**over, "camera.sim.seed": str(20 + i)})]) == 0
        refs[rec.stem] = ref / rec.name
        assert main(["replay", str(rec), "-o", str(refs[rec.stem]), "--quiet"]) == 0
    return inp, refs


@pytest.mark.parametrize(("workers", "range_frames"), [(1, 16), (2, 3)])
def test_batch_of_windowed_recordings_equals_their_replays(
    windowed: tuple[Path, dict[str, Path]], cluster: None, tmp_path: Path,
    workers: int, range_frames: int,
) -> None:  # fmt: skip
    """Issue 25 item 3: one worker's kept pipeline through both recordings (its band from the
    first must not reach the second), and ranges cut in the middle of a recording (their
    first frames' band came from frames of another range): message for message the replay."""
    inp, refs = windowed
    out = tmp_path / "out"
    args = ["batch", str(inp), "-o", str(out), "--workers", str(workers),
            "--range-frames", str(range_frames), "--quiet"]  # fmt: skip
    assert main(args) == 0
    _assert_equal_to_replay(out, refs)
    ranges = _manifest(out)["ranges"]
    if range_frames >= FRAMES:
        assert len(ranges) == 2  # one a recording, one after the other on the one worker
    else:
        assert len(ranges) > 2  # cut at chunks (about 2 frames each): every frame has its hint
    assert all(e["identical"] == e["frames"] and not e["different"] for e in ranges.values())


def test_batch_of_a_measured_recording_equals_its_replay(cluster: None, tmp_path: Path) -> None:
    """A recording made with ``measure.live`` (its stereo searched the grown mask): the
    worker's kept pipeline is built for it, so the batch output is its replay message for
    message, /stereo/measurement included (a pipeline of the other kind is refused)."""
    from edge.log.schemas import MEASUREMENT

    inp, ref = tmp_path / "in", tmp_path / "ref"
    inp.mkdir()
    ref.mkdir()
    rec = inp / "fish.mcap"
    over = {**SMALL, "stereo.segment": "true", "measure.live": "true"}
    assert main(["run", "--frames", str(FRAMES), "-o", str(rec), "--quiet", *_sets(over)]) == 0
    assert main(["replay", str(rec), "-o", str(ref / rec.name), "--quiet"]) == 0
    out = tmp_path / "out"
    assert main(["batch", str(inp), "-o", str(out), "--workers", "1", "--quiet"]) == 0
    _assert_equal_to_replay(out, {rec.stem: ref / rec.name})
    counts = open_recording(out / rec.name).message_counts()
    assert counts.get(MEASUREMENT) == FRAMES


def test_batch_measure_writes_each_recordings_csvs_and_a_fleet_summary(
    recordings: tuple[Path, dict[str, Path]],
    cluster: None,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    """``--measure`` on two recordings: each output's two CSVs beside it, equal to
    ``auv-edge measure`` of that output (one function), and the fleet's per-target table
    (each recording's targets, named) in measure-summary.csv and the report."""
    import csv

    from edge.fleet.job import measure_summary_fields
    from edge.measure.table import FRAME_COLUMNS

    inp, _ = recordings
    out = tmp_path / "out"
    two = [inp / "dive0.mcap", inp / "dive1.mcap"]
    args = ["batch", *map(str, two), "-o", str(out), "--workers", "2", "--measure"]
    assert main(args) == 0
    cap = capsys.readouterr()
    assert f"measured   {out / 'measure-summary.csv'}" in cap.out
    with open(out / "measure-summary.csv", newline="") as f:
        reader = csv.DictReader(f)
        assert tuple(reader.fieldnames or ()) == measure_summary_fields()
        summary = list(reader)
    n_targets = 0
    for name in ("dive0", "dive1"):
        frames_csv = out / f"{name}-measure.csv"
        targets_csv = out / f"{name}-measure-targets.csv"
        assert frames_csv.read_text().splitlines()[0] == ",".join(FRAME_COLUMNS)
        ref = tmp_path / "ref" / f"{name}.csv"
        assert main(["measure", str(out / f"{name}.mcap"), "-o", str(ref), "--quiet"]) == 0
        assert frames_csv.read_bytes() == ref.read_bytes()
        assert targets_csv.read_bytes() == ref.with_name(f"{name}-targets.csv").read_bytes()
        with open(targets_csv, newline="") as f:
            mine = list(csv.DictReader(f))
        assert [{k: v for k, v in r.items() if k != "recording"} for r in summary
                if r["recording"] == name] == mine  # fmt: skip
        n_targets += len(mine)
    assert len(summary) == n_targets > 0, "no target measured in either recording"
    page = (out / "report.html").read_text()
    assert "<h2>Target measurement</h2>" in page and f"<p>{n_targets} targets</p>" in page
