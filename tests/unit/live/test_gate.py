"""WebSocket frames split from the server's stream; only Message Data frames may be dropped."""

from __future__ import annotations

from edge.live.gate import split_frames


def _frame(opcode: int, payload: bytes) -> bytes:
    n = len(payload)
    if n < 126:
        head = bytes([0x80 | opcode, n])
    elif n < 65536:
        head = bytes([0x80 | opcode, 126]) + n.to_bytes(2, "big")
    else:
        head = bytes([0x80 | opcode, 127]) + n.to_bytes(8, "big")
    return head + payload


def test_split_frames_of_every_length_form_and_keep_the_rest() -> None:
    a = _frame(0x2, b"\x01" + b"x" * 10)  # binary Message Data: droppable
    b = _frame(0x1, b'{"op":"advertise"}' * 10)  # text (control): never dropped
    c = _frame(0x2, b"\x01" + b"y" * 70_000)  # 64-bit length
    d = _frame(0x2, b"\x02" + b"t" * 8)  # binary Time: not data
    buf = bytearray(a + b + c + d + c[:5])
    out = split_frames(buf)
    assert [f for f, _ in out] == [a, b, c, d]
    assert [drop for _, drop in out] == [True, False, True, False]
    assert bytes(buf) == c[:5]  # an incomplete frame waits for its bytes
