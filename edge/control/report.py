"""What a side loop may tell the runtime: :class:`SideReport`.

The side loops (the projector, edge.control.projector; the vehicle link, edge.runtime.side)
never see the runtime. What they may *tell* it is a ``SideReport``: ``publish`` a JSON
message to the recording, set or clear a named ``fault`` in health; both only append to a
queue (thread-safe, never wait).
"""

from __future__ import annotations

from typing import Any, Protocol


class SideReport(Protocol):
    """What a side loop may tell the runtime (both calls only queue; thread-safe)."""

    def publish(self, topic: str, obj: dict[str, Any], stamp_ns: int | None = None) -> None: ...

    def fault(self, key: str, message: str | None) -> None: ...


__all__ = ["SideReport"]
