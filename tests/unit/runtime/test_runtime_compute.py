"""The runtime's frame work is the frame pipeline's (issue 27 item 1): ``FrameCompute.compute``
is process, copy into the slot, publish, in at most 25 lines, and edge.runtime.compute
rectifies nothing, builds no points, reads nothing back from the stereo pipeline and runs
no band loop of its own (edge.frame does)."""

from __future__ import annotations

import ast
import inspect

import edge.runtime.compute as compute
from edge.runtime.compute import FrameCompute


def test_compute_is_a_handful_of_lines() -> None:
    lines = inspect.getsource(FrameCompute.compute).splitlines()
    assert len(lines) <= 25, f"FrameCompute.compute has {len(lines)} lines"


def test_the_runtime_runs_no_stage_of_its_own() -> None:
    tree = ast.parse(inspect.getsource(compute))
    modules = {n.module or "" for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
    modules |= {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    stages = ("edge.geometry", "edge.stereo", "edge.infer")
    assert not [m for m in modules if m.startswith(stages)], modules
    assert "edge.frame" in modules
    used = {n.attr for n in ast.walk(tree) if isinstance(n, ast.Attribute)}
    used |= {n.id for n in ast.walk(tree) if isinstance(n, ast.Name)}
    own = {"rectify", "rectify_left", "last_mask", "last_window", "masked_median",
           "PointCloudBuilder", "BandSelector", "BandRectifier"}  # fmt: skip
    assert not used & own, used & own
