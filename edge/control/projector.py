"""The projector's side loop: its output on exactly while the runtime records.

:class:`ProjectorLoop` ``follow(on)`` only records the wish; the loop's ``projector-apply``
thread sends it (the driver's own thread sends keepalives, and the firmware switches off by
itself after 2 s of silence, so a crashed host never leaves it on). Its status goes to
``/projector/status`` and health once per health period (``publish``). ``port =
"emulator"`` serves the reference firmware on a pty in this process (the simulated rig's
projector). It sees only a :class:`~edge.control.report.SideReport`, never the runtime; every
call a peer's thread makes returns at once, the retries wait in the loop's own thread.
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Callable
from typing import Any

from edge.control.report import SideReport


class ProjectorLoop:
    """The projector's output follows the recording state; see the module docstring.

    ``clock_ns``: the runtime's clock (Unix ns): ``/projector/status`` is stamped with it, and
    the driver's monotonic ``stamp_ns`` is converted to it, so the recording has one clock.
    """

    def __init__(
        self,
        port: str,
        intensity_pct: float,
        pattern_id: int,
        keepalive_s: float,
        *,
        report: SideReport,
        clock_ns: Callable[[], int] = time.time_ns,
    ) -> None:
        from firmware_interface.projector import ProjectorDriver

        self.report = report
        self.clock_ns = clock_ns
        self._stack = contextlib.ExitStack()
        if port == "emulator":
            from firmware_interface.projector.emulator import serve_emulator

            emu = self._stack.enter_context(serve_emulator())
            port = emu.port_path
        self.port = port
        self.intensity_pct, self.pattern_id = float(intensity_pct), int(pattern_id)
        self.driver = ProjectorDriver(port, keepalive_s=keepalive_s)
        self._cond = threading.Condition()
        self._want: bool | None = None  # the wish (any thread)
        self._applied: bool | None = None  # what the apply thread last sent (its own)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def open(self) -> None:
        from firmware_interface.projector import ProjectorError

        try:
            self.driver.open(require=False, background=True)
        except ProjectorError as exc:
            self.report.fault("projector", str(exc))
        self._thread = threading.Thread(target=self._apply_loop, name="projector-apply",
                                        daemon=True)  # fmt: skip
        self._thread.start()

    def follow(self, recording: bool) -> None:
        """Output on while recording: a wish, applied by the loop's thread; returns at once."""
        with self._cond:
            if self._want != recording:
                self._want = recording
                self._cond.notify()

    def _apply_loop(self) -> None:
        from firmware_interface.projector import ProjectorError

        while not self._stop.is_set():
            with self._cond:
                self._cond.wait_for(
                    lambda: self._stop.is_set() or self._want != self._applied, timeout=1.0
                )
                want = self._want
            if self._stop.is_set() or want is None or want == self._applied:
                continue
            try:  # may take the driver's retries (seconds): only this thread waits
                self.driver.set_output(want, self.intensity_pct, self.pattern_id)
                self.report.fault("projector", None)
            except ProjectorError as exc:  # remembered by the driver, applied on reconnect
                self.report.fault("projector", str(exc))
            self._applied = want

    def publish(self) -> dict[str, Any]:
        """Status to ``/projector/status`` (and the projector's fault); the health summary."""
        st = self.driver.status().as_dict()
        now = self.clock_ns()
        if st.get("stamp_ns"):  # the driver's monotonic read time -> the runtime's clock
            st["stamp_ns"] = now - (time.monotonic_ns() - int(st["stamp_ns"]))
        self.report.publish("/projector/status", st, now)
        if st.get("connected"):
            self.report.fault("projector", None)
        else:
            self.report.fault("projector", f"not connected ({st.get('last_error') or self.port})")
        return {
            "connected": st.get("connected"),
            "output_on": st.get("output_on"),
            "led_temp_c": st.get("led_temp_c"),
            "faults": st.get("faults"),
        }

    def close(self) -> None:
        self._stop.set()
        with self._cond:
            self._cond.notify_all()
        if self._thread is not None:
            self._thread.join(timeout=10.0)
        try:
            self.driver.close(turn_off=True)
        finally:
            self._stack.close()


__all__ = ["ProjectorLoop"]
