"""Fixed slots and the drop-oldest / blocking queues between the runtime's threads."""

from __future__ import annotations

import dataclasses
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from edge.core.config import PointsConfig
from edge.core.memory import pin_malloc
from edge.runtime.pool import SlotPool, SlotQueue
from edge.stereo.points import PointCloudBuilder


def points_builder(shape: tuple[int, int], **kw: float) -> PointCloudBuilder:
    """A builder with the ``[points]`` settings, ``kw`` replacing some."""
    return PointCloudBuilder(shape, **dataclasses.asdict(dataclasses.replace(PointsConfig(), **kw)))


def test_pool_hands_out_fixed_slots() -> None:
    pool = SlotPool(3, (4, 5), 10)
    got = [pool.get(0.01) for _ in range(3)]
    assert all(s is not None for s in got)
    assert pool.get(0.01) is None  # exhausted: nothing new is allocated
    ids = {id(s.left) for s in got if s}
    assert got[0] is not None
    got[0].seq = 7
    pool.put(got[0])
    again = pool.get(0.01)
    assert again is got[0] and again.seq == -1 and id(again.left) in ids
    # grey left and right, RGB left, float32 disparity, float32 xyz and uint8 rgb of 10 points
    assert pool.nbytes == 3 * (4 * 5 * 2 + 4 * 5 * 3 + 4 * 5 * 4 + 10 * 3 * 4 + 10 * 3)


def _rss_anon_kib() -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("RssAnon:"):
            return int(line.split()[1])
    pytest.skip("no RssAnon in /proc/self/status (Linux >= 4.5)")


def test_the_slots_and_the_cloud_buffers_are_resident_from_the_start() -> None:
    """Issue 25: a cloud fills the front of ``xyz``/``rgb``; with their pages backed on first
    write, each new largest cloud grew the RSS, slot after slot, for the whole run (on
    main: +10 MB here, the 8 slots and the builder at 640x480). Filling every buffer after
    construction adds nothing (< 1 MiB)."""
    # large blocks as fresh mmaps, as in the runtime (else a buffer could reuse heap pages
    # an earlier test left resident)
    pin_malloc()
    shape = (480, 640)
    builder = points_builder(shape, stride=2)
    pool = SlotPool(8, shape, builder.xyz.shape[0])
    before = _rss_anon_kib()
    for a in (builder.xyz, builder.rgb):
        a[:] = 1
    for s in pool.slots:
        for a in (s.left, s.right, s.colour, s.xyz, s.rgb, s.disparity):
            a[:] = 1
    grown = _rss_anon_kib() - before
    assert grown < 1024, f"RssAnon grew {grown} KiB filling buffers allocated at start-up"


def test_drop_oldest_queue_counts_and_recycles() -> None:
    pool = SlotPool(4, (2, 2), 1)
    q = SlotQueue(2, pool, drop_oldest=True)
    slots = [pool.get(0.01) for _ in range(3)]
    for i, s in enumerate(slots):
        assert s is not None
        s.seq = i
        assert q.put(s)
    assert q.dropped == 1 and len(q) == 2
    first = q.get(0.01)
    assert first is not None and first.seq == 1  # 0 was dropped, back in the pool
    assert pool.get(0.01) is not None and pool.get(0.01) is not None  # 0 and the 4th


@pytest.mark.realtime
def test_blocking_queue_waits_and_closes() -> None:
    pool = SlotPool(3, (2, 2), 1)
    q = SlotQueue(1, pool, drop_oldest=False)
    a, b = pool.get(0.01), pool.get(0.01)
    assert a is not None and b is not None
    assert q.put(a)
    t0 = time.monotonic()
    assert not q.put(b, timeout_s=0.1)  # full: waits, then gives up, drops nothing
    assert time.monotonic() - t0 >= 0.09 and q.dropped == 0
    threading.Timer(0.05, lambda: q.get(1.0)).start()
    assert q.put(b, timeout_s=2.0)
    q.close()
    assert q.get(0.5) is b
    assert q.get(0.5) is None and q.closed


def test_points_hand_computed_and_outliers() -> None:
    h, w = 6, 8
    disp = np.full((h, w), 10.0, np.float32)
    disp[3, 4] = 40.0  # a lone speck: its neighbours disagree
    disp[0, 0] = np.nan
    grey = np.arange(h * w, dtype=np.uint8).reshape(h, w)
    pc = points_builder((h, w), stride=1, max_depth_m=5.0, min_neighbours=3)
    n = pc.build(disp, grey, focal_px=100.0, cx=3.5, cy=2.5, baseline_m=0.1)
    assert n == h * w - 2
    z = pc.xyz[:n, 2]
    assert np.allclose(z, 1.0)  # f B / d = 100 * 0.1 / 10
    # pixel (x=1, y=0) is the first point: X = (1 - 3.5) * 1 / 100
    assert pc.xyz[0, 0] == pytest.approx(-0.025) and pc.xyz[0, 1] == pytest.approx(-0.025)
    assert tuple(pc.rgb[0]) == (1, 1, 1)
    pc2 = points_builder((h, w), stride=1, min_neighbours=0, max_depth_m=0.5)
    assert pc2.build(disp, grey, 100.0, 3.5, 2.5, 0.1) == 1  # only the speck is near
    with pytest.raises(ValueError, match="must be"):
        pc.build(disp[:, :4], grey, 100.0, 3.5, 2.5, 0.1)
