"""WebSocket frames split from the server's stream; only Message Data frames may be dropped."""

from __future__ import annotations

import socket

from edge.live.gate import Gate, split_frames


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


def _recv_exactly(sock: socket.socket, n: int, timeout_s: float = 10.0) -> bytes:
    sock.settimeout(timeout_s)
    buf = bytearray()
    while len(buf) < n:
        chunk = sock.recv(n - len(buf))
        if not chunk:
            break
        buf += chunk
    return bytes(buf)


def test_a_message_larger_than_the_client_bound_still_reaches_a_client_that_reads() -> None:
    """Issue 26: a 16-bit disparity of a 1280x960 camera at the live view's scale 0.5 is
    614 KB, over the default bound of 512 KB: the gate dropped every one as it arrived,
    so a client that kept up never saw one. The newest frame is kept, the older ones go."""
    up = socket.create_server(("127.0.0.1", 0))
    gate = Gate("127.0.0.1", 0, up.getsockname(), max_clients=1, buffer_bytes=512 * 1024)
    gate.start()
    client = srv = None
    try:
        client = socket.create_connection(("127.0.0.1", gate.port), timeout=10.0)
        up.settimeout(10.0)
        srv, _ = up.accept()
        hello = b"HTTP/1.1 101 Switching Protocols\r\n\r\n"
        big = _frame(0x2, b"\x01" + bytes(range(256)) * (640 * 480 * 2 // 256))  # 614 KB
        srv.sendall(hello + big)
        got = _recv_exactly(client, len(hello) + len(big))
        assert got == hello + big, f"received {len(got)} of {len(hello) + len(big)} bytes"
        assert gate.stats()["dropped"] == 0
        assert gate.stats()["disconnected_slow"] == 0
    finally:
        for s in (client, srv, up):
            if s is not None:
                s.close()
        gate.close()
