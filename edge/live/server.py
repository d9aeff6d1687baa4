"""The live view's server: the one place foxglove-sdk is imported.

    live = LiveServer(cfg.live, (H, W), max_disp=cfg.stereo.max_disp, commands=None)
    live.start()                     # the SDK on loopback, the gate on [live] host:port
    live.mailbox.put_frame(...)      # the producer's side (edge.live.mailbox)
    live.mailbox.put_message(MEASUREMENT, stamp_ns, scene_bytes)   # forwarded as recorded
    live.stats()                     # {"live": {...}} for health (any thread)
    live.close()

The SDK's server listens on 127.0.0.1 on a free port with no capabilities, so a client can
subscribe and nothing more; only :class:`~edge.live.gate.Gate` faces the network. With
``[live] allow_commands`` the server also accepts client publishing (JSON) on one topic,
``/live/recording`` (``{"on": true}``), handed to ``commands.set_recording``: the recording
switch, which never waits. The live thread takes the mailbox's latest, asks the budget which
topics are due, encodes only topics a client subscribed to and logs them; it never blocks
the producer (the runtime's record thread).
"""

from __future__ import annotations

import json
import logging
import threading
import time
from collections.abc import Callable
from functools import partial
from typing import Any, Protocol, cast

from edge.core.config import LiveConfig
from edge.core.errors import ConfigError
from edge.live.budget import Budget
from edge.live.encode import (
    FRAME_TOPICS,
    JSON_TOPICS,
    MESSAGE_TOPICS,
    LiveEncoder,
    live_rates,
    live_specs,
)
from edge.live.gate import Gate
from edge.live.mailbox import Mailbox

log = logging.getLogger("edge.live")

COMMAND_TOPIC = "/live/recording"
_TICK_S = 0.02


def _json_bytes(obj: dict[str, Any]) -> bytes:
    return json.dumps(obj).encode()


class Commands(Protocol):
    """What a live client may change, with ``[live] allow_commands`` (never waits)."""

    def set_recording(self, on: bool, reason: str) -> None: ...


class _Listener:
    """The SDK's callbacks (its threads): who subscribed to what; client commands."""

    def __init__(self, commands: Commands | None) -> None:
        self._lock = threading.Lock()
        self._subs: dict[int, set[int]] = {}  # channel id -> client ids
        self._client_topics: dict[tuple[int, int], str] = {}
        self.commands = commands
        self.refused = 0
        self.accepted = 0

    def subscribed(self, channel_id: int) -> bool:
        with self._lock:
            return bool(self._subs.get(channel_id))

    def clients(self) -> int:
        with self._lock:
            return len(set().union(*self._subs.values())) if self._subs else 0

    def on_subscribe(self, client: Any, channel: Any) -> None:
        with self._lock:
            self._subs.setdefault(channel.id, set()).add(client.id)

    def on_unsubscribe(self, client: Any, channel: Any) -> None:
        with self._lock:
            self._subs.get(channel.id, set()).discard(client.id)

    def on_client_advertise(self, client: Any, channel: Any) -> None:
        with self._lock:
            self._client_topics[(client.id, channel.id)] = channel.topic

    def on_client_unadvertise(self, client: Any, client_channel_id: int) -> None:
        with self._lock:
            self._client_topics.pop((client.id, client_channel_id), None)

    def on_message_data(self, client: Any, client_channel_id: int, data: bytes) -> None:
        with self._lock:
            topic = self._client_topics.get((client.id, client_channel_id))
        try:
            on = json.loads(data)["on"] if topic == COMMAND_TOPIC else None
        except (ValueError, KeyError, TypeError):
            on = None
        if self.commands is None or not isinstance(on, bool):
            self.refused += 1
            return
        self.accepted += 1
        self.commands.set_recording(on, "live client")


class LiveServer:
    """A Foxglove WebSocket server of the live topics of frames of ``shape`` (H, W)."""

    def __init__(
        self,
        cfg: LiveConfig,
        shape: tuple[int, int],
        *,
        max_disp: float,
        commands: Commands | None = None,
        name: str = "auv-edge",
        clock_s: Callable[[], float] = time.monotonic,
    ) -> None:
        try:
            import foxglove
            from foxglove.websocket import Capability
        except ImportError as exc:
            raise ConfigError(
                "live.enabled", f"needs foxglove-sdk (pip install 'auv-edge[live]'): {exc}"
            ) from exc
        self.cfg = cfg
        self.clock_s = clock_s
        self.specs = live_specs(cfg)
        self.mailbox = Mailbox(shape, cfg.max_points, JSON_TOPICS, MESSAGE_TOPICS)
        self.budget = Budget(cfg.max_kbps, live_rates(cfg))
        self.encoder = LiveEncoder(cfg, shape, max_disp)
        self._stats_lock = threading.Lock()  # budget counters: the live thread writes
        self._listener = _Listener(commands if cfg.allow_commands else None)
        self._ctx = foxglove.Context()
        self._channels = {
            t: foxglove.Channel(
                t, message_encoding=s.message_encoding, context=self._ctx,
                schema=foxglove.Schema(name=s.schema_name, encoding=s.schema_encoding,
                                       data=s.schema_data),
            )
            for t, s in self.specs.items()
        }  # fmt: skip
        caps = [Capability.ClientPublish] if cfg.allow_commands else []
        self._server = foxglove.start_server(
            name=name, host="127.0.0.1", port=0, context=self._ctx, capabilities=caps,
            supported_encodings=["json"] if cfg.allow_commands else None,
            server_listener=cast(Any, self._listener),  # the SDK's ServerListener protocol
            # the gate reads at once and keeps the per-client bound; a small backlog here
            message_backlog_size=64,
        )  # fmt: skip
        try:
            self.gate = Gate(
                cfg.host, cfg.port, ("127.0.0.1", self._server.port),
                max_clients=cfg.max_clients, buffer_bytes=int(cfg.client_buffer_kb * 1024),
            )  # fmt: skip
        except OSError as exc:
            self._server.stop()
            raise ConfigError(
                "live.port", f"cannot listen on {cfg.host}:{cfg.port}: {exc}"
            ) from exc
        self.port = self.gate.port
        self._stop = threading.Event()
        self._wake = threading.Event()
        self._thread = threading.Thread(target=self._run, name="live", daemon=True)
        self.errors = 0

    def start(self) -> None:
        self.gate.start()
        self._thread.start()
        log.info("live view on ws://%s:%d", self.cfg.host, self.port)

    def close(self) -> None:
        self._stop.set()
        self._wake.set()
        if self._thread.ident is not None:
            self._thread.join(timeout=10.0)
        self.gate.close()
        for ch in self._channels.values():
            ch.close()
        self._server.stop()

    def __enter__(self) -> LiveServer:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def notify(self) -> None:
        """Something new is in the mailbox (any thread; only sets an event)."""
        self._wake.set()

    def stats(self) -> dict[str, Any]:
        """Health's ``live`` figures (any thread)."""
        with self._stats_lock:
            topics = {t: {"sent": s.sent, "bytes": s.bytes, "dropped": s.dropped}
                      for t, s in self.budget.topics.items()}  # fmt: skip
            dropped_budget = self.budget.dropped
            sent_bytes = self.budget.bytes
        gate = self.gate.stats()
        return {
            "live": {
                "port": self.port,
                "clients": gate["clients"],
                "rejected": gate["rejected"],
                "bytes": sent_bytes,
                "dropped_budget": dropped_budget,
                "dropped_mailbox": self.mailbox.dropped,
                "dropped_client": gate["dropped"],
                "disconnected_slow": gate["disconnected_slow"],
                "commands_refused": self._listener.refused,
                "commands_accepted": self._listener.accepted,
                "topics": topics,
            }
        }

    # -- the live thread -----------------------------------------------------------------

    def _run(self) -> None:
        frame = None
        pending: dict[str, tuple[int, dict[str, Any]]] = {}
        encoded: dict[str, bytes] = {}  # MESSAGE_TOPICS: the latest, sent as it is
        fresh: set[str] = set()
        while not self._stop.is_set():
            self._wake.wait(_TICK_S)
            self._wake.clear()
            f = self.mailbox.take_frame()
            if f is not None:
                frame = f
                fresh = set(FRAME_TOPICS)
            for topic, stamp, obj in self.mailbox.take_json():
                pending[topic] = (stamp, obj)
            for topic, _, data in self.mailbox.take_messages():
                encoded[topic] = data
            now = self.clock_s()
            try:
                if frame is not None:
                    for topic in [t for t in FRAME_TOPICS if t in fresh]:
                        if self._serve(topic, now, partial(self.encoder.encode, topic, frame)):
                            fresh.discard(topic)
                for topic in list(pending):
                    stamp, obj = pending[topic]
                    if self._serve(topic, now, partial(_json_bytes, obj)):
                        del pending[topic]
                for topic in list(encoded):
                    if self._serve(topic, now, partial(bytes, encoded[topic])):
                        del encoded[topic]
            except Exception as exc:  # a bad frame must not end the live view
                self.errors += 1
                log.warning("live view: %s: %s", type(exc).__name__, exc)

    def _serve(self, topic: str, now: float, encode: Callable[[], bytes | None]) -> bool:
        """True when the topic's data is done with (sent, dropped or nobody listening)."""
        ch = self._channels[topic]
        if not self._listener.subscribed(ch.id()):
            return True  # nobody listens: no encoding, no budget
        with self._stats_lock:
            if not self.budget.due(topic, now):
                return False
            ok = self.budget.admit(topic, now)
        if not ok:
            return True
        data = encode()
        if data is None:
            return True
        ch.log(data)
        with self._stats_lock:
            self.budget.spent(topic, len(data))
        return True


__all__ = ["COMMAND_TOPIC", "Commands", "LiveServer"]
