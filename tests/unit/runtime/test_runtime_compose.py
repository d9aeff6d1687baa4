"""edge.runtime.compose: the one composition root (run, replay, live, doctor, the fleet
worker) and what it leaves behind when a build fails."""

from __future__ import annotations

import ast
from pathlib import Path

import cv2
import numpy as np
import pytest

from edge.camera.sources import FilesSource
from edge.core.config import Config, with_overrides
from edge.core.errors import ConfigError
from edge.runtime.compose import open_run

REPO = Path(__file__).resolve().parents[3]
ROOT = REPO / "edge" / "runtime" / "compose.py"
# what only the composition root may call: the runtime, its sink, the live view's server
BUILDERS = {"Runtime", "open_sink", "LiveServer", "attach_live"}
# the recorder's own memory steps, no runtime (bench/memory.py --steps)
ALLOWED = {"bench/memory.py": {"open_sink"}}


def _calls(path: Path) -> set[str]:
    out = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Call):
            f = node.func
            name = (
                f.id if isinstance(f, ast.Name) else f.attr if isinstance(f, ast.Attribute) else ""
            )
            if name in BUILDERS:
                out.add(name)
    return out


def test_only_the_composition_root_builds_a_runtime() -> None:
    """edge/ and bench/ build a runtime, its sink and its live view only through
    edge.runtime.compose (tests may build parts of their own)."""
    found = {
        str(p.relative_to(REPO)): calls
        for folder in ("edge", "bench")
        for p in sorted((REPO / folder).rglob("*.py"))
        if p != ROOT and (calls := _calls(p))
    }
    assert found == ALLOWED
    assert _calls(ROOT) == BUILDERS  # and the root does build each of them


class _Tracked(FilesSource):
    """The real files source, counting its closes."""

    closes = 0

    def close(self) -> None:
        self.closes += 1
        super().close()


def _pairs(folder: Path, shape: tuple[int, int] = (60, 80)) -> Path:
    (folder / "left").mkdir(parents=True)
    (folder / "right").mkdir()
    img = np.random.default_rng(0).integers(0, 256, shape, np.uint8)
    cv2.imwrite(str(folder / "left" / "0.png"), img)
    cv2.imwrite(str(folder / "right" / "0.png"), np.roll(img, -4, axis=1))
    return folder


def test_a_failed_build_leaves_no_file_and_closes_a_given_source(tmp_path: Path) -> None:
    src = _Tracked(_pairs(tmp_path / "pairs"))
    # 96 disparities do not fit the folder's 80 px wide frames: the pipeline is refused
    cfg = with_overrides(Config(), {"stereo.cost": "census", "stereo.max_disp": 96,
                                    "projector.port": "", "live.enabled": True})  # fmt: skip
    out = tmp_path / "run.mcap"
    with pytest.raises(ConfigError, match=r"stereo\.max_disp"):
        open_run(cfg, output=out, source=src)
    assert src.closes == 1
    assert list(tmp_path.glob("*.mcap")) == []  # the sink was opened, and removed


def test_a_built_run_records_through_its_sink(tmp_path: Path) -> None:
    src = _Tracked(_pairs(tmp_path / "pairs"))
    cfg = with_overrides(Config(), {"stereo.cost": "census", "stereo.max_disp": 16,
                                    "stereo.segment": False, "projector.port": ""})  # fmt: skip
    run = open_run(cfg, output=tmp_path / "run.mcap", source=src)
    assert run.live is None and run.sink is not None and run.runtime.source is src
    summary = run.run()
    assert summary.frames_processed == summary.frames_recorded == 1
    assert summary.files == [str(tmp_path / "run.mcap")]
    assert src.closes >= 1  # the runtime closed it at the end
