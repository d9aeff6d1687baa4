"""The runtime's tap into the live view: latest-only, preallocated, overwrites counted."""

from __future__ import annotations

import numpy as np
import pytest

from edge.live.mailbox import Mailbox

H, W = 12, 16


def _put(box: Mailbox, seq: int, n: int = 10) -> None:
    col = np.full((H, W, 3), seq, np.uint8)
    disp = np.full((H, W), float(seq), np.float32)
    xyz = np.arange(3 * n, dtype=np.float32).reshape(n, 3)
    rgb = np.full((n, 3), seq, np.uint8)
    box.put_frame(col, disp, xyz, rgb, seq, 1000 + seq)


def test_latest_frame_wins_and_overwrites_are_counted() -> None:
    box = Mailbox((H, W), 100, ("/health",))
    assert box.take_frame() is None
    _put(box, 1)
    _put(box, 2)
    _put(box, 3)
    f = box.take_frame()
    assert f is not None and f.seq == 3 and f.stamp_ns == 1003
    assert int(f.colour[0, 0, 0]) == 3 and float(f.disparity[0, 0]) == 3.0
    assert box.dropped == 2
    assert box.take_frame() is None  # taken once


def test_buffers_are_preallocated_and_reused() -> None:
    box = Mailbox((H, W), 100, ())
    ids = set()
    for i in range(6):
        _put(box, i)
        f = box.take_frame()
        assert f is not None
        ids.add(id(f.colour))
    assert len(ids) <= 3  # three buffer sets, swapped, never new ones


def test_clouds_are_decimated_to_max_points() -> None:
    box = Mailbox((H, W), 7, ())
    _put(box, 1, n=100)
    f = box.take_frame()
    assert f is not None
    assert 1 <= f.n_points <= 7
    step = 100 // f.n_points + (100 % f.n_points > 0)
    np.testing.assert_array_equal(f.xyz[1], np.arange(300, dtype=np.float32).reshape(100, 3)[step])


def test_json_keeps_the_latest_per_live_topic_only() -> None:
    box = Mailbox((H, W), 1, ("/health",))
    box.put_json("/health", 1, {"fps": 1})
    box.put_json("/health", 2, {"fps": 2})
    box.put_json("/camera/capture", 3, {"seq": 1})  # not a live topic
    assert box.take_json() == [("/health", 2, {"fps": 2})]
    assert box.dropped == 1 and box.take_json() == []


def test_bad_size_is_refused() -> None:
    with pytest.raises(ValueError, match="max_points"):
        Mailbox((H, W), 0, ())
