"""The reference firmware served on a real pty, with fault injection on the line.

    python -m firmware_interface.projector.emulator [--fault corrupt=0.01] [--fault drop=0.005]
        [--fault delay=0.01:50] [--fault reboot=30] [--fault overheat] [--fault lowbatt]
        [--link PATH] [--seed N]

prints the port path (the ``--link`` symlink if given, else ``/dev/pts/N``) as the first line
of its output, serves until SIGINT/SIGTERM, then prints one JSON line of counters.

In-process (tests, the simulated rig)::

    with serve_emulator(faults=FaultSpec(corrupt=0.01)) as emu:
        drv = ProjectorDriver(emu.port_path)
        ...; emu.state.output_on; emu.unplug(); emu.replug()

Unplug and replug are modelled on a USB-UART adapter: ``unplug()`` closes the pty master (the
host's open port fails with EIO / end of file, as a vanished ttyUSB does) and removes the
stable symlink (as udev removes ``/dev/serial/by-id/...``); ``replug()`` opens a new pty (a
new ``/dev/pts/N``, as a replugged adapter may come back as another ttyUSB) and points the
symlink at it again. The microcontroller stays powered across an unplug (its state and
watchdog run on) unless ``replug(reboot=True)``. Point the driver at ``port_path`` (the
symlink) to survive a replug; the pts path itself dies with the unplug.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import errno
import json
import os
import queue
import random
import select
import signal
import sys
import tempfile
import threading
import time
import tty
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, replace
from typing import Any

from firmware_interface.projector.firmware import (
    IDLE_FLUSH_S,
    Firmware,
    FirmwareConfig,
    FirmwareSnapshot,
)

_POLL_S = 0.005  # server loop period when idle: watchdog and thermal resolution


@dataclass(frozen=True, slots=True)
class FaultSpec:
    """Line and device faults. Probabilities are per byte (corrupt, drop; both directions)
    or per reply (delay: held back ``delay_ms``, order kept)."""

    corrupt: float = 0.0
    drop: float = 0.0
    delay: float = 0.0
    delay_ms: float = 50.0
    reboot_every_s: float = 0.0  # 0: never
    overheat: bool = False  # fast, strong heating: derating in ~2 s, cut-off in ~3 s at 100 %
    low_battery: bool = False  # battery drains 0.5 V/s: cut-off within ~6 s
    seed: int | None = None

    def __post_init__(self) -> None:
        for name in ("corrupt", "drop", "delay"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"fault {name}={getattr(self, name)} not a probability")
        if self.delay_ms < 0 or self.reboot_every_s < 0:
            raise ValueError("delay_ms and reboot_every_s must be >= 0")

    def firmware_config(self, base: FirmwareConfig | None = None) -> FirmwareConfig:
        cfg = base or FirmwareConfig()
        if self.overheat:
            cfg = replace(cfg, heat_c_at_full=90.0, thermal_tau_s=3.0)
        if self.low_battery:
            cfg = replace(cfg, battery_drain_v_per_s=0.5)
        return cfg


def parse_faults(items: Sequence[str], seed: int | None = None) -> FaultSpec:
    """FaultSpec from CLI items: ``corrupt=P drop=P delay=P[:MS] reboot=S overheat lowbatt``.

    Raises ValueError with the offending item.
    """
    kw: dict[str, Any] = {"seed": seed}
    for item in items:
        name, _, value = item.partition("=")
        try:
            if name in ("corrupt", "drop"):
                kw[name] = float(value)
            elif name == "delay":
                p, _, ms = value.partition(":")
                kw["delay"] = float(p)
                if ms:
                    kw["delay_ms"] = float(ms)
            elif name == "reboot":
                kw["reboot_every_s"] = float(value)
            elif name == "overheat" and not value:
                kw["overheat"] = True
            elif name == "lowbatt" and not value:
                kw["low_battery"] = True
            else:
                raise ValueError("unknown fault")
            FaultSpec(**kw)  # range checks, blamed on this item
        except ValueError:
            raise ValueError(
                f"bad --fault {item!r} (corrupt=P, drop=P, delay=P[:MS], reboot=S, overheat, "
                "lowbatt; P a probability)"
            ) from None
    return FaultSpec(**kw)


@dataclass(frozen=True, slots=True)
class LineCounters:
    """Bytes moved and mangled by the emulator's line (both directions)."""

    bytes_in: int
    bytes_out: int
    corrupted: int
    dropped: int
    delayed: int
    unsent: int  # bytes the pty would not take (no host reading, buffer full)
    plugs: int


class PtyEmulator:
    """Serves a ``Firmware`` on a pty. Loop: ``step()`` (one iteration) and ``run(stop)``.

    All fd work happens on the serving thread; ``unplug``/``replug``/``reboot`` called from
    other threads are queued to it and waited for (2 s at most).
    """

    def __init__(
        self,
        firmware: Firmware | None = None,
        faults: FaultSpec | None = None,
        *,
        link_path: str | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.faults = faults or FaultSpec()
        self._clock = clock
        self.firmware = firmware or Firmware(
            self.faults.firmware_config(), clock=clock, seed=self.faults.seed
        )
        self._rng = random.Random(self.faults.seed)
        self._link_path = link_path
        self._lock = threading.Lock()
        self._commands: queue.Queue[tuple[Callable[[], None], threading.Event]] = queue.Queue()
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._master: int | None = None
        self._keeper: int | None = None  # our slave fd: the master never sees a hang-up
        self.pts_path = ""
        self._tx: deque[tuple[float, bytes]] = deque()
        self._next_reboot_s = clock() + self.faults.reboot_every_s
        self._last_rx_s = clock()
        self._n = {k: 0 for k in ("bytes_in", "bytes_out", "corrupted", "dropped", "delayed")}
        self._n.update(unsent=0, plugs=0)
        self._plug()

    # ------------------------------------------------------------ public
    @property
    def port_path(self) -> str:
        """Where the host should point: the stable symlink if any, else the pts path."""
        return self._link_path or self.pts_path

    @property
    def plugged(self) -> bool:
        return self._master is not None

    @property
    def state(self) -> FirmwareSnapshot:
        with self._lock:
            return self.firmware.snapshot()

    @property
    def counters(self) -> LineCounters:
        with self._lock:
            return LineCounters(**self._n)

    def set_environment(
        self, *, led_temp_c: float | None = None, battery_v: float | None = None
    ) -> None:
        with self._lock:
            self.firmware.set_environment(led_temp_c=led_temp_c, battery_v=battery_v)

    def reboot(self) -> None:
        with self._lock:
            self.firmware.reboot()

    def unplug(self) -> None:
        """Close the pty master and remove the symlink (the host sees EIO)."""
        self._call(self._unplug)

    def replug(self, *, reboot: bool = False) -> None:
        """Open a new pty and point the symlink at it; ``reboot`` power-cycles the MCU too."""

        def do() -> None:
            if self._master is None:
                self._plug()
            if reboot:
                with self._lock:
                    self.firmware.reboot()

        self._call(do)

    def start(self) -> PtyEmulator:
        """Serve on a background thread (joined by ``stop``)."""
        if self._thread is None:
            self._stop.clear()
            self._thread = threading.Thread(
                target=self.run, args=(self._stop,), name="projector-emulator"
            )
            self._thread.start()
        return self

    def stop(self) -> None:
        """Stop serving, close the pty and remove the symlink. Idempotent."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        self._run_commands()
        self._unplug()

    def __enter__(self) -> PtyEmulator:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def run(self, stop: threading.Event) -> None:
        while not stop.is_set():
            self.step()

    # ------------------------------------------------------------ loop
    def step(self, max_wait_s: float = _POLL_S) -> None:
        """One iteration: queued commands, read + answer the host, flush due bytes, tick."""
        self._run_commands()
        now = self._clock()
        wait = max_wait_s
        if self._tx:
            wait = max(0.0, min(wait, self._tx[0][0] - now))
        data = b""
        if self._master is None:
            time.sleep(wait)
        else:
            ready, _, _ = select.select([self._master], [], [], wait)
            if ready:
                try:
                    data = os.read(self._master, 4096)
                except OSError as exc:  # EIO: no slave open; EAGAIN: spurious wake-up
                    if exc.errno not in (errno.EIO, errno.EAGAIN):
                        raise
        with self._lock:
            now = self._clock()
            if self.faults.reboot_every_s and now >= self._next_reboot_s:
                self.firmware.reboot()
                self._next_reboot_s = now + self.faults.reboot_every_s
            self._n["bytes_in"] += len(data)
            rx = self._mangle(data)
            reply = b""
            if rx:
                self._last_rx_s = now
                reply = self.firmware.receive(rx)
            elif self.firmware.rx_pending and now - self._last_rx_s >= IDLE_FLUSH_S:
                reply = self.firmware.receive(b"")  # idle flush of a partial frame
            self.firmware.tick()
            if reply:
                release = now
                if self.faults.delay and self._rng.random() < self.faults.delay:
                    release += self.faults.delay_ms / 1000
                    self._n["delayed"] += 1
                if self._tx:
                    release = max(release, self._tx[-1][0])
                self._tx.append((release, self._mangle(reply)))
            self._flush(now)

    def _mangle(self, data: bytes) -> bytes:
        f = self.faults
        if not data or (not f.corrupt and not f.drop):
            return data
        out = bytearray()
        rnd = self._rng.random
        for b in data:
            r = rnd()
            if r < f.drop:
                self._n["dropped"] += 1
            elif r < f.drop + f.corrupt:
                out.append(b ^ self._rng.randrange(1, 256))
                self._n["corrupted"] += 1
            else:
                out.append(b)
        return bytes(out)

    def _flush(self, now: float) -> None:
        while self._tx and self._tx[0][0] <= now:
            _, chunk = self._tx.popleft()
            if self._master is None:
                self._n["unsent"] += len(chunk)
                continue
            try:
                n = os.write(self._master, chunk)
            except BlockingIOError:
                n = 0
            except OSError as exc:
                if exc.errno != errno.EIO:
                    raise
                n = 0
            self._n["bytes_out"] += n
            self._n["unsent"] += len(chunk) - n

    # ------------------------------------------------------------ plugging
    def _call(self, fn: Callable[[], None]) -> None:
        thread = self._thread
        if thread is None or not thread.is_alive() or thread is threading.current_thread():
            fn()
            return
        done = threading.Event()
        self._commands.put((fn, done))
        if not done.wait(2.0):
            raise TimeoutError("emulator thread did not run the command within 2 s")

    def _run_commands(self) -> None:
        while True:
            try:
                fn, done = self._commands.get_nowait()
            except queue.Empty:
                return
            try:
                fn()
            finally:
                done.set()

    def _plug(self) -> None:
        master, slave = os.openpty()
        tty.setraw(slave)
        os.set_blocking(master, False)
        self._master, self._keeper = master, slave
        self.pts_path = os.ttyname(slave)
        self._n["plugs"] += 1
        if self._link_path:
            tmp = f"{self._link_path}.new"
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp)
            os.symlink(self.pts_path, tmp)
            os.replace(tmp, self._link_path)

    def _unplug(self) -> None:
        if self._link_path:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(self._link_path)
        for fd in (self._master, self._keeper):
            if fd is not None:
                os.close(fd)
        self._master = self._keeper = None
        self._tx.clear()


@contextlib.contextmanager
def serve_emulator(
    faults: FaultSpec | None = None,
    *,
    config: FirmwareConfig | None = None,
    link: bool = True,
    clock: Callable[[], float] = time.monotonic,
) -> Iterator[PtyEmulator]:
    """Serve a reference firmware on a pty in this process (a background thread).

    ``link`` (default): ``port_path`` is a stable symlink ``<tmpdir>/projector`` that survives
    ``unplug()``/``replug()``; else it is the ``/dev/pts/N`` path. Everything is closed and
    removed on exit.
    """
    faults = faults or FaultSpec()
    fw = Firmware(faults.firmware_config(config), clock=clock, seed=faults.seed)
    with contextlib.ExitStack() as stack:
        link_path = None
        if link:
            tmp = stack.enter_context(tempfile.TemporaryDirectory(prefix="projector-"))
            link_path = os.path.join(tmp, "projector")
        emu = PtyEmulator(fw, faults, link_path=link_path, clock=clock)
        stack.callback(emu.stop)
        emu.start()
        yield emu


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m firmware_interface.projector.emulator",
        description="Serve the reference projector firmware on a new pty.",
    )
    p.add_argument("--fault", action="append", default=[], help="e.g. corrupt=0.01 (repeatable)")
    p.add_argument("--seed", type=int, default=None, help="seed of the fault injection")
    p.add_argument("--link", default=None, help="also make this symlink to the pty")
    p.add_argument("--patterns", type=int, default=4, help="number of valid pattern ids")
    args = p.parse_args(argv)
    try:
        faults = parse_faults(args.fault, seed=args.seed)
        config = faults.firmware_config(FirmwareConfig(patterns=args.patterns))
    except ValueError as exc:
        p.error(str(exc))
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    emu = PtyEmulator(
        Firmware(config, clock=time.monotonic, seed=faults.seed), faults, link_path=args.link
    )
    print(emu.port_path, flush=True)
    try:
        emu.run(stop)
    finally:
        counters = emu.counters
        state = emu.state
        emu.stop()
    report: dict[str, Any] = {"line": dataclasses.asdict(counters)}
    report["firmware"] = {
        "executed": state.executed,
        "duplicates": state.duplicates,
        "rx_errors": state.rx_errors,
        "watchdog_trips": state.watchdog_trips,
        "boots": state.boots,
    }
    print(json.dumps(report), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
