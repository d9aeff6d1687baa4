"""The runtime gives back the shared libraries' start-up pages (issue 26 item 4): after the
first frame, libllvmlite's clean pages (55-100 MB that importing Numba and loading the
kernels made resident, never used again) are no longer in the process's RSS."""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np
import pytest

from edge.core.config import Config, with_overrides
from edge.runtime.compose import build_runtime

SMALL = {
    "camera.width": 160, "camera.height": 120, "stereo.max_disp": 48,
    "camera.sim.realtime": False, "stereo.cost": "census", "stereo.segment": False,
    "recorder.enabled": False,
}  # fmt: skip


def _lib_private_kib(name: str) -> int:
    total, cur = 0, False
    with open("/proc/self/smaps") as fh:
        for line in fh:
            head = line.split()
            if "-" in head[0] and not head[0].endswith(":"):
                cur = len(head) > 5 and name in head[5]
            elif cur and head[0] in ("Private_Clean:", "Private_Dirty:"):
                total += int(head[1])  # pages no other process maps: the ones it can release
    return total


@pytest.mark.skipif(not Path("/proc/self/smaps").exists(), reason="needs Linux /proc")
def test_after_the_first_frame_llvms_pages_are_not_resident() -> None:
    import numba

    @numba.njit(cache=False)
    def _touch(a: np.ndarray) -> float:
        return float(a.sum())

    _touch(np.ones(3))  # a compile: LLVM's pages resident, as after any start-up
    resident = _lib_private_kib("libllvmlite")
    if resident < 10 * 1024:
        pytest.skip(f"libllvmlite: {resident} KiB private (another process shares its pages)")
    seen: list[int] = []
    rt = build_runtime(with_overrides(Config(), SMALL), frames=4)
    rt.on_frame.append(lambda slot: seen.append(_lib_private_kib("libllvmlite")))
    s = rt.run(threading.Event())
    assert s.frames_processed == 4 and not s.faults
    after = _lib_private_kib("libllvmlite")
    # on_frame runs before the release of frame 1: the kernels' loading shows there
    assert after < max(4 * 1024, resident / 8), (resident, seen, after)


def test_a_workspace_too_small_for_the_frames_is_a_config_error_not_a_traceback() -> None:
    """Issue 26 item 2: at a size the workspace cannot hold, the matcher's ValueError went
    up through `auv-edge run` as a traceback; now a ConfigError names the section and the
    frames (the CLI prints it as one line)."""
    from edge.core.errors import ConfigError

    over = {**SMALL, "camera.width": 640, "camera.height": 480, "stereo.max_disp": 256,
            "stereo.workspace_mb": 8.0}  # fmt: skip
    with pytest.raises(ConfigError, match=r"stereo: cannot match 640x480 frames: .*workspace"):
        build_runtime(with_overrides(Config(), over), frames=1)
