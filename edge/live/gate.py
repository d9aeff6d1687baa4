"""The live view's only listening socket: a client limit and a bounded queue per client.

The Foxglove server (edge.live.server) listens on loopback only; the gate listens on
``[live] host:port`` and relays each accepted connection to it byte for byte, except that it
splits the server's WebSocket stream into frames (RFC 6455: server frames are unmasked) and
keeps at most ``buffer_bytes`` unsent per client besides the frame in flight and the newest
one: beyond that the oldest whole Message Data frames (binary, opcode byte 0x01 of the
Foxglove protocol) are dropped and counted, so a client that stops reading costs a bounded
buffer and loses old data, never the runtime's memory. Control messages (text: advertise,
status; pings) are never dropped; a client whose unsent control messages alone pass twice
the bound is disconnected. Connections beyond
``max_clients`` get ``HTTP 503`` and are closed before the WebSocket handshake.

One thread, one selector; it only moves bytes.
"""

from __future__ import annotations

import selectors
import socket
import threading
from dataclasses import dataclass, field

_READ = 256 * 1024
_SNDBUF = 64 * 1024
_MAX_FROM_CLIENT = 1 << 20  # a client's unsent requests (subscribe, ...): far more than real
_BUSY = b"HTTP/1.1 503 Service Unavailable\r\nContent-Length: 0\r\nConnection: close\r\n\r\n"


def split_frames(buf: bytearray) -> list[tuple[bytes, bool]]:
    """Remove the complete WebSocket frames at the start of ``buf``: (frame, droppable) each,
    droppable = a final binary frame whose payload starts with 0x01 (Foxglove Message Data)."""
    out = []
    while len(buf) >= 2:
        b0, b1 = buf[0], buf[1]
        n, head = b1 & 0x7F, 2
        if n == 126:
            if len(buf) < 4:
                break
            n, head = int.from_bytes(buf[2:4], "big"), 4
        elif n == 127:
            if len(buf) < 10:
                break
            n, head = int.from_bytes(buf[2:10], "big"), 10
        if b1 & 0x80:
            head += 4  # masked (a server never masks, but the length stays right)
        if len(buf) < head + n:
            break
        frame = bytes(buf[: head + n])
        del buf[: head + n]
        droppable = b0 == 0x82 and n > 0 and not b1 & 0x80 and frame[head] == 0x01
        out.append((frame, droppable))
    return out


@dataclass
class _Conn:
    client: socket.socket
    up: socket.socket
    to_up: bytearray = field(default_factory=bytearray)
    from_up: bytearray = field(default_factory=bytearray)
    handshake: bool = True  # the HTTP upgrade response comes first, unframed
    out: list[tuple[bytes, bool]] = field(default_factory=list)
    out_bytes: int = 0
    sent: int = 0  # bytes of out[0] already sent


class Gate:
    """Relays clients of ``host:port`` (``port`` 0: any free one, see :attr:`port`) to the
    server at ``upstream``; at most ``max_clients``; ``buffer_bytes`` unsent per client."""

    def __init__(
        self,
        host: str,
        port: int,
        upstream: tuple[str, int],
        *,
        max_clients: int,
        buffer_bytes: int,
    ) -> None:
        self.upstream = upstream
        self.max_clients = max_clients
        self.buffer_bytes = buffer_bytes
        self._listen = socket.create_server((host, port))
        self._listen.setblocking(False)
        self.port: int = self._listen.getsockname()[1]
        self._wake_r, self._wake_w = socket.socketpair()
        self._sel = selectors.DefaultSelector()
        self._conns: list[_Conn] = []
        self._stop = False
        self._lock = threading.Lock()  # the counters: the gate writes, health reads
        self.counts = {"clients": 0, "rejected": 0, "dropped": 0, "disconnected_slow": 0}
        self._thread = threading.Thread(target=self._run, name="live-gate", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def close(self) -> None:
        self._stop = True
        try:
            self._wake_w.send(b"x")
        except OSError:
            pass
        if self._thread.ident is not None:
            self._thread.join(timeout=10.0)
        for c in list(self._conns):
            self._drop(c)
        for s in (self._listen, self._wake_r, self._wake_w):
            s.close()
        self._sel.close()

    def stats(self) -> dict[str, int]:
        with self._lock:
            return dict(self.counts)

    def _count(self, key: str, n: int = 1) -> None:
        with self._lock:
            self.counts[key] += n

    # -- the thread ----------------------------------------------------------------------

    def _run(self) -> None:
        sel = self._sel
        sel.register(self._listen, selectors.EVENT_READ, None)
        sel.register(self._wake_r, selectors.EVENT_READ, None)
        while not self._stop:
            for key, ev in sel.select(timeout=0.5):
                sock = key.fileobj
                if sock is self._listen:
                    self._accept()
                elif sock is self._wake_r:
                    return
                else:
                    conn: _Conn = key.data
                    if conn not in self._conns:
                        continue
                    try:
                        self._service(conn, sock, ev)  # type: ignore[arg-type]
                    except OSError:
                        self._drop(conn)

    def _accept(self) -> None:
        try:
            client, _ = self._listen.accept()
        except OSError:
            return
        if len(self._conns) >= self.max_clients:
            self._count("rejected")
            try:
                client.send(_BUSY)
            except OSError:
                pass
            client.close()
            return
        try:
            up = socket.create_connection(self.upstream, timeout=5.0)
        except OSError:
            client.close()
            return
        for s in (client, up):
            s.setblocking(False)
            s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        # a small kernel buffer towards the client: a slow client shows at once in the
        # gate's own bounded queue (and the tether's latency stays low)
        client.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, _SNDBUF)
        conn = _Conn(client, up)
        self._conns.append(conn)
        with self._lock:
            self.counts["clients"] = len(self._conns)
        self._sel.register(client, selectors.EVENT_READ, conn)
        self._sel.register(up, selectors.EVENT_READ, conn)

    def _drop(self, conn: _Conn) -> None:
        if conn in self._conns:
            self._conns.remove(conn)
        for s in (conn.client, conn.up):
            try:
                self._sel.unregister(s)
            except (KeyError, ValueError):
                pass
            s.close()
        with self._lock:
            self.counts["clients"] = len(self._conns)

    def _service(self, conn: _Conn, sock: socket.socket, ev: int) -> None:
        if sock is conn.client:
            if ev & selectors.EVENT_READ:
                data = sock.recv(_READ)
                if not data:
                    raise OSError("client closed")
                conn.to_up += data
                if len(conn.to_up) > _MAX_FROM_CLIENT:
                    raise OSError("client floods requests")
            if ev & selectors.EVENT_WRITE:
                self._send_client(conn)
        else:
            if ev & selectors.EVENT_READ:
                data = sock.recv(_READ)
                if not data:
                    raise OSError("server closed")
                self._from_server(conn, data)
            if ev & selectors.EVENT_WRITE and conn.to_up:
                n = sock.send(conn.to_up)
                del conn.to_up[:n]
        self._send_client(conn)
        if conn.to_up:
            n = conn.up.send(conn.to_up)
            del conn.to_up[:n]
        self._sel.modify(
            conn.client, selectors.EVENT_READ | (selectors.EVENT_WRITE * bool(conn.out)), conn
        )
        self._sel.modify(
            conn.up, selectors.EVENT_READ | (selectors.EVENT_WRITE * bool(conn.to_up)), conn
        )

    def _from_server(self, conn: _Conn, data: bytes) -> None:
        buf = conn.from_up
        buf += data
        if conn.handshake:
            end = buf.find(b"\r\n\r\n")
            if end < 0:
                return
            self._queue(conn, bytes(buf[: end + 4]), False)
            del buf[: end + 4]
            conn.handshake = False
        for frame, droppable in split_frames(buf):
            self._queue(conn, frame, droppable)
        # the oldest data first; never the frame being sent (out[0] once started), nor the
        # newest: one message larger than the bound alone (a 16-bit disparity of a 1280x960
        # camera) still reaches a client that keeps up, and a slow one gets the latest
        i = 1 if conn.sent else 0
        dropped = 0
        while conn.out_bytes > self.buffer_bytes and i < len(conn.out) - 1:
            if conn.out[i][1]:
                conn.out_bytes -= len(conn.out.pop(i)[0])
                dropped += 1
            else:
                i += 1
        if dropped:
            self._count("dropped", dropped)
        if sum(len(f) for f, droppable in conn.out if not droppable) > 2 * self.buffer_bytes:
            self._count("disconnected_slow")
            raise OSError("slow client: control messages alone exceed the buffer")

    def _queue(self, conn: _Conn, frame: bytes, droppable: bool) -> None:
        conn.out.append((frame, droppable))
        conn.out_bytes += len(frame)

    def _send_client(self, conn: _Conn) -> None:
        while conn.out:
            head = conn.out[0][0]
            try:
                n = conn.client.send(memoryview(head)[conn.sent :])
            except BlockingIOError:
                return
            conn.sent += n
            if conn.sent < len(head):
                return
            conn.out.pop(0)
            conn.out_bytes -= len(head)
            conn.sent = 0


__all__ = ["Gate", "split_frames"]
