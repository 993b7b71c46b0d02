"""A Marlin-like (or Klipper-like) virtual printer on a pseudo-terminal, for dry runs and tests.

It behaves like the firmware as far as a host can tell: a receive buffer of finite size, Marlin's
line-number and checksum checks with ``Resend:`` requests and a flushed receive buffer, a command buffer
of ``bufsize`` commands (``ok`` once a command is taken, ``ADVANCED_OK`` optional), a planner of
``planner_blocks`` moves that take time according to their length and feed rate, busy keepalives while a
command blocks, ``start`` and a banner when it boots (also when the port is opened, like a board reset by
DTR), coil commands with a time-stamped coil-state log, and seeded fault injection.

Its parts: :mod:`~gcodemag.emulate.link` (the pty and the transmit queue),
:mod:`~gcodemag.emulate.connection` (a pty per connection, its receive thread, drops and reconnects),
:mod:`~gcodemag.emulate.receive` (receive buffer, checks, command buffer; framing in
:mod:`~gcodemag.emulate.framing`), :mod:`~gcodemag.emulate.firmware` (running commands; timing in
:mod:`~gcodemag.emulate.motion`) and :mod:`~gcodemag.emulate.faults`. This module starts them, runs the
threads and answers the observers.

Everything runs in three threads (receive, firmware, transmit) that block on the pty or on a condition
variable; nothing spins. Use it in-process::

    with VirtualPrinter(EmulatorConfig(advanced_ok=True)) as printer:
        stream(lines, StreamConfig(port=printer.port))
        printer.coil_log()

Units: times in seconds (``_s``), lengths in mm, feed rates in mm/min as in G-code.
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable

from gcodemag.emulate.config import EmulatorConfig
from gcodemag.emulate.connection import PtyConnection
from gcodemag.emulate.faults import FaultInjector
from gcodemag.emulate.firmware import Firmware
from gcodemag.emulate.link import PtyLink, Transmitter
from gcodemag.emulate.receive import CommandQueue
from gcodemag.emulate.records import Accepted, CoilLogEntry, EmulatorStats, Executed, RunState, new_counters

__all__ = ["VirtualPrinter"]


class VirtualPrinter(PtyConnection):
    """The virtual printer. :meth:`start` it, point a streamer at :attr:`port`, :meth:`stop` it.

    Parameters
    ----------
    config : EmulatorConfig
    """

    def __init__(self, config: EmulatorConfig | None = None) -> None:
        self.config = config = config or EmulatorConfig()
        self._cv = threading.Condition(threading.RLock())
        self._run = RunState(t0=time.monotonic())
        self._counters = new_counters()
        self._threads: list[threading.Thread] = []
        self._link: PtyLink | None = None
        self._links: list[PtyLink] = []  # every pty made, closed at stop()
        faults = FaultInjector(config.faults, config.seed, self._counters)
        self._out = Transmitter(config.link_delay_s, self._run)
        self._queue = CommandQueue(config, self._run, self._counters, faults, self._cv, self._out.emit,
                                   self._kill, self._on_line_fault)
        self._firmware = Firmware(config, self._run, self._counters, faults, self._queue, self._cv,
                                  self._out.emit, self._kill, self._reconnect_if_due)

    # -- lifecycle --------------------------------------------------------------------------------

    def start(self) -> str:
        """Create the pty and start the threads; returns the port path to open."""
        self._run.t0 = time.monotonic()
        self._new_link()
        for target, name in ((self._firmware_loop, "firmware"), (self._transmit_loop, "transmit")):
            thread = threading.Thread(target=target, name=f"virtual-printer-{name}", daemon=True)
            thread.start()
            self._threads.append(thread)
        return self.port

    def stop(self) -> None:
        """Stop all threads and close the pty."""
        with self._cv:
            self._run.stopping = True
            self._cv.notify_all()
        self._out.wake()
        link = self._link
        if link is not None:
            link.close()
        for thread in self._threads:
            thread.join(timeout=2.0)
        for old in self._links:
            old.close()
            old.close_pipe()
        if self.config.link_path and os.path.islink(self.config.link_path):
            os.unlink(self.config.link_path)

    def __enter__(self) -> VirtualPrinter:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def port(self) -> str:
        """The path a host opens: ``link_path`` if given, else the pty's slave device."""
        if self.config.link_path:
            return self.config.link_path
        return self._link.path if self._link is not None else ""

    # -- observation (any thread) -----------------------------------------------------------------

    def accepted(self) -> list[Accepted]:
        """Lines taken into the command buffer, in order (numbered and unnumbered)."""
        with self._cv:
            return list(self._queue.accepted)

    def executed(self) -> list[Executed]:
        """Commands run, in order."""
        with self._cv:
            return list(self._firmware.executed)

    def lost_oks(self) -> list[Executed]:
        """Commands whose ``ok`` was dropped by fault injection, in order."""
        with self._cv:
            return list(self._firmware.lost_oks)

    def coil_log(self) -> list[CoilLogEntry]:
        """Coil state changes with their time; starts with the state at boot ("off")."""
        with self._cv:
            return list(self._firmware.coil_log)

    @property
    def coil_state(self) -> str:
        with self._cv:
            return self._firmware.coil.state

    def stats(self) -> EmulatorStats:
        with self._cv:
            return EmulatorStats(**self._counters)

    def wait_for(self, predicate: Callable[[VirtualPrinter], bool], timeout_s: float) -> bool:
        """Block until ``predicate(printer)`` is true or ``timeout_s`` passes; returns the predicate."""
        with self._cv:
            return self._cv.wait_for(lambda: predicate(self), timeout=timeout_s)

    # -- requests (any thread) --------------------------------------------------------------------

    def reset(self) -> None:
        """Reboot now, as a reset button would."""
        with self._cv:
            self._run.reboot_at = time.monotonic()
            self._cv.notify_all()

    def disconnect(self, reconnect_after_s: float | None = None) -> None:
        """Drop the link (the host sees I/O errors); optionally bring a new pty up at ``link_path``."""
        with self._cv:
            self._drop_link(reconnect_after_s)

    def _on_line_fault(self, fault: str) -> None:
        """An injected fault at a line: reboot, drop the link (:mod:`~gcodemag.emulate.connection`) or hang."""
        if fault == "reset":
            self._run.reboot_at = time.monotonic()
        elif fault == "disconnect":
            self._drop_link(self.config.faults.reconnect_after_s)
        else:
            self._run.hung = True

    # -- the firmware's main loop -----------------------------------------------------------------

    def _firmware_loop(self) -> None:
        run = self._run
        with self._cv:
            while not run.stopping:
                self._queue.deliver()
                now = time.monotonic()
                if self._reconnect_if_due():
                    continue
                if run.reboot_at is not None and now >= run.reboot_at:
                    self._boot()
                    continue
                if run.banner_at is not None and now >= run.banner_at:
                    run.banner_at = None
                    self._out.emit("start", "echo:Marlin gcodemag virtual printer", "echo: Last Updated: emulator",
                                   f"echo:BUFSIZE {self.config.bufsize} ADVANCED_OK {int(self.config.advanced_ok)}")
                    continue
                if not run.halted:
                    self._queue.intake()
                    commands = self._queue.commands
                    if commands:
                        epoch = run.epoch
                        cmd = commands[0]
                        self._firmware.execute(cmd, epoch)
                        if epoch == run.epoch and commands and commands[0] is cmd:
                            commands.popleft()
                        self._cv.notify_all()
                        continue
                self._cv.wait(self._next_timer(now))

    def _next_timer(self, now: float) -> float | None:
        run = self._run
        times = [t for t in (run.reconnect_at, run.reboot_at, run.banner_at, self._queue.next_inbound)
                 if t is not None]
        return max(0.0, min(times) - now) if times else None

    def _boot(self) -> None:
        run = self._run
        run.reboot_at = None
        run.epoch += 1
        self._counters["boots"] += 1
        self._queue.clear()
        self._firmware.boot()
        run.killed = False
        run.hung = False
        run.booting_until = time.monotonic() + self.config.boot_delay_s
        run.banner_at = run.booting_until
        self._cv.notify_all()

    def _kill(self) -> None:
        self._run.killed = True
        self._queue.commands.clear()
        self._queue.flush_rx()
        self._firmware.halt()
        if self.config.dialect == "klipper":
            self._out.emit("!! Shutdown due to M112 command", "// Klipper state: Shutdown")
        else:
            self._out.emit("Error:Printer halted. kill() called!")
        self._cv.notify_all()
