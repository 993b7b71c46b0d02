"""A Marlin-like (or Klipper-like) virtual printer on a pseudo-terminal, for dry runs and tests.

It behaves like the firmware as far as a host can tell: a receive buffer of finite size, Marlin's
line-number and checksum checks with ``Resend:`` requests and a flushed receive buffer, a command buffer
of ``bufsize`` commands (``ok`` once a command is taken, ``ADVANCED_OK`` optional), a planner of
``planner_blocks`` moves that take time according to their length and feed rate, busy keepalives while a
command blocks, ``start`` and a banner when it boots (also when the port is opened, like a board reset by
DTR), coil commands with a time-stamped coil-state log, and seeded fault injection.

Everything runs in three threads (receive, firmware, transmit) that block on the pty or on a condition
variable; nothing spins. Use it in-process::

    with VirtualPrinter(EmulatorConfig(advanced_ok=True)) as printer:
        stream(lines, StreamConfig(port=printer.port))
        printer.coil_log()

Units: times in seconds (``_s``), lengths in mm, feed rates in mm/min as in G-code.
"""

from __future__ import annotations

import errno
import fcntl
import math
import os
import random
import re
import select
import struct
import termios
import threading
import time
import tty
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Literal

from gcodemag.gcode.lexer import command_word
from gcodemag.stream.coil import DEFAULT_COIL_COMMANDS, CoilTracker
from gcodemag.stream.wire import checksum

__all__ = ["Faults", "EmulatorConfig", "Accepted", "Executed", "CoilEvent", "EmulatorStats", "VirtualPrinter"]

_TIOCPKT = getattr(termios, "TIOCPKT", 0x5420)
_TIOCPKT_FLUSHREAD = 1
_LONG_SYNC = {"G28", "G29", "G33", "G34", "G35", "G76", "M48", "M303"}
_USER_WAIT = {"M0", "M1", "M600"}
_HEAT_WAIT = {"M109", "M190", "M191", "M116"}
_SYNC_FIRST = {"M3", "M4", "M5", "M400", "G4"}  # Marlin's spindle/laser and dwell synchronize the planner
_NUM_RE = re.compile(r"([A-Za-z])\s*(-?\d*\.?\d+)")


@dataclass(frozen=True, slots=True)
class Faults:
    """Faults to inject; rates are per line and drawn from the printer's seeded generator.

    Attributes
    ----------
    corrupt_rate : float
        Probability that a received line has one byte changed (as by line noise).
    lost_ok_rate : float
        Probability that the ``ok`` for a command is never sent.
    resend_without_ok_rate : float
        With ``ok_after_resend``, probability that a resend request comes without its ``ok``.
    corrupt_lines : frozenset of int
        Line numbers corrupted every time they arrive (a resend loop).
    lose_ok_lines : frozenset of int
        Line numbers whose ``ok`` is lost (once each).
    corrupt_leading_n : bool
        Let corruption hit the leading ``N`` too; Marlin then runs the line unchecked, as it would.
    reset_at_line, disconnect_at_line, hang_at_line, error_at_line : int or None
        When this line number is taken: reboot (prints ``start``), drop the link, stop answering, or
        report ``error_text`` after running it. With Klipper, which has no line numbers, the count
        of lines received stands in (the host's first line is 0).
    reconnect_after_s : float or None
        After a disconnect, make a new pty at the same ``link_path`` after this long (a USB device
        coming back); None keeps it gone.
    error_text : str or None
        The error to report; default ``Error:Printer halted. kill() called!`` (Marlin) or
        ``!! Move out of range`` (Klipper).
    """

    corrupt_rate: float = 0.0
    lost_ok_rate: float = 0.0
    resend_without_ok_rate: float = 0.0
    corrupt_lines: frozenset[int] = frozenset()
    lose_ok_lines: frozenset[int] = frozenset()
    corrupt_leading_n: bool = False
    reset_at_line: int | None = None
    disconnect_at_line: int | None = None
    hang_at_line: int | None = None
    error_at_line: int | None = None
    reconnect_after_s: float | None = None
    error_text: str | None = None


@dataclass(frozen=True, slots=True)
class EmulatorConfig:
    """The virtual printer's firmware settings.

    Attributes
    ----------
    dialect : {"marlin", "klipper"}
        Klipper: every line acked with ``ok``, no numbers or checksums checked, ``!!`` errors.
    bufsize : int
        Marlin BUFSIZE (command buffer slots).
    planner_blocks : int
        Marlin BLOCK_BUFFER_SIZE.
    advanced_ok : bool
        Answer ``ok N<line> P<planner free> B<buffer free>``.
    ok_after_resend : bool
        Send ``ok`` after ``Resend:`` (Marlin 1.1; Marlin 2.x does not).
    max_cmd_bytes : int
        Marlin MAX_CMD_SIZE: longer lines are cut to ``max_cmd_bytes - 1`` characters.
    rx_buffer_bytes : int
        Receive buffer; bytes arriving when it is full are lost (counted in the stats).
    parse_s : float
        Time to parse and run each command (the firmware's per-line cost).
    link_delay_s : float
        Delay before each response reaches the host (USB: 1-2 ms round trip in all).
    wire_delay_s : float
        Delay before the host's bytes reach the receive buffer: lines sent before an error can then
        still arrive after the buffer was flushed, as on a real link.
    time_scale : float
        Factor on move durations (0: moves take no time).
    keepalive_s : float or None
        Busy keepalive interval (Marlin M113, 2 s); None: no keepalives.
    boot_delay_s : float
        Boot time before ``start``; bytes arriving meanwhile are lost.
    reset_on_open : bool
        Reboot when the host opens the port (as DTR resets most boards).
    home_s, heat_s, user_wait_s : float
        Duration of homing/probing, heater waits, and user prompts (M0/M1/M600, cut short by M108).
    coil_commands : mapping
        The coil line templates to recognise ("N", "S", "off"), at any duty
        (:class:`gcodemag.coilstate.CoilMatcher` does the matching).
    coil_variables : mapping
        The profile's ``[variables]`` the templates use.
    link_path : str or None
        Also make a symlink to the pty here (like /dev/serial/by-id/...); it survives reconnects.
    seed : int
        Seed for fault injection.
    faults : Faults
    """

    dialect: Literal["marlin", "klipper"] = "marlin"
    bufsize: int = 4
    planner_blocks: int = 16
    advanced_ok: bool = False
    ok_after_resend: bool = True
    max_cmd_bytes: int = 96
    rx_buffer_bytes: int = 128
    parse_s: float = 0.0
    link_delay_s: float = 0.0
    wire_delay_s: float = 0.0
    time_scale: float = 1.0
    keepalive_s: float | None = 2.0
    boot_delay_s: float = 0.05
    reset_on_open: bool = True
    home_s: float = 0.5
    heat_s: float = 0.5
    user_wait_s: float = 1.0
    coil_commands: Mapping[str, Sequence[str]] = field(default_factory=lambda: dict(DEFAULT_COIL_COMMANDS))
    coil_variables: Mapping[str, object] = field(default_factory=dict)
    link_path: str | None = None
    seed: int = 0
    faults: Faults = Faults()


@dataclass(frozen=True, slots=True)
class Accepted:
    """A line taken into the command buffer: its number (None if unnumbered) and command."""

    n: int | None
    command: str
    t_s: float


@dataclass(frozen=True, slots=True)
class Executed:
    """A command run by the firmware."""

    n: int | None
    command: str
    t_s: float


@dataclass(frozen=True, slots=True)
class CoilEvent:
    """The coil entering a state at ``t_s`` (seconds since start), and why; ``duty_r`` 0-1."""

    t_s: float
    state: str
    n: int | None
    command: str
    reason: Literal["command", "boot"] = "command"
    duty_r: float = 0.0


@dataclass(frozen=True, slots=True)
class EmulatorStats:
    """Counters as the printer saw them.

    ``max_in_flight`` is the most host lines ever held at once: complete lines in the receive buffer
    plus commands in the command buffer not yet answered with ``ok``. ``links`` counts the ptys made
    (more than one after a reconnect).
    """

    max_in_flight: int
    rx_overflow_bytes: int
    lines_accepted: int
    errors: int
    resend_requests: int
    oks_sent: int
    oks_lost: int
    corrupted: int
    flushed_lines: int
    boots: int
    keepalives: int
    links: int


@dataclass(slots=True)
class _Cmd:
    n: int | None
    command: str
    index: int  # the line number (Marlin) or the count of lines received from 0 (Klipper): faults use it


class _Link:
    """One pty pair; closing and writing are serialised so a closed fd is never reused by mistake."""

    def __init__(self, link_path: str | None) -> None:
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        # packet mode: the host flushing its input (pyserial does on open) shows up as a status byte
        fcntl.ioctl(self.master, _TIOCPKT, struct.pack("i", 1))
        os.set_blocking(self.master, False)
        self.path = os.ttyname(self.slave)
        self.lock = threading.Lock()
        self.open = True
        self.stop_r, self.stop_w = os.pipe()
        if link_path:
            tmp = f"{link_path}.tmp{os.getpid()}"
            if os.path.lexists(tmp):
                os.unlink(tmp)
            os.symlink(self.path, tmp)
            os.replace(tmp, link_path)

    def write(self, data: bytes) -> None:
        with self.lock:
            view = memoryview(data)
            give_up = time.monotonic() + 1.0
            while self.open and view:
                try:
                    sent = os.write(self.master, view)
                except BlockingIOError:
                    if time.monotonic() > give_up:
                        return  # the host stopped reading; a real UART would drop it too
                    select.select([], [self.master], [], 0.05)
                    continue
                except OSError:
                    return
                view = view[sent:]

    def close(self) -> None:
        with self.lock:
            if not self.open:
                return
            self.open = False
            for fd in (self.master, self.slave):
                try:
                    os.close(fd)
                except OSError:
                    pass  # already gone
        try:
            os.write(self.stop_w, b"x")
        except OSError:
            pass  # the receive thread has already closed its end


class VirtualPrinter:
    """The virtual printer. :meth:`start` it, point a streamer at :attr:`port`, :meth:`stop` it.

    Parameters
    ----------
    config : EmulatorConfig
    """

    def __init__(self, config: EmulatorConfig | None = None) -> None:
        self.config = config or EmulatorConfig()
        self._cv = threading.Condition(threading.RLock())
        self._out_cv = threading.Condition()
        self._out: deque[tuple[float, int, bytes]] = deque()
        self._rng = random.Random(self.config.seed)
        self._tracker = CoilTracker(self.config.coil_commands, self.config.coil_variables)
        self._t0 = time.monotonic()
        self._stopping = False
        self._threads: list[threading.Thread] = []
        self._link: _Link | None = None
        self._links: list[_Link] = []  # every pty made, closed at stop()
        self._link_gen = 0
        self._reconnect_at: float | None = None
        # firmware state
        self._rx = bytearray()
        self._rx_lines = 0
        self._inbound: deque[tuple[float, int, bytes]] = deque()
        self._blocking = False  # in a blocking command: Marlin reads no new commands meanwhile
        self._ring: deque[_Cmd] = deque()
        self._planner: deque[float] = deque()
        self._last_n = 0
        self._epoch = 0
        self._reboot_at: float | None = None
        self._booting_until = 0.0
        self._banner_at: float | None = None
        self._killed = False
        self._hung = False
        self._user_continue = False
        self._keepalive_s = self.config.keepalive_s
        self._pos = {"X": 0.0, "Y": 0.0, "Z": 0.0, "E": 0.0}
        self._relative = False
        self._relative_e = False
        self._feed_mm_min = 1500.0
        self._temps = {"T": [20.0, 0.0], "B": [20.0, 0.0]}
        self._lost_once: set[int] = set()
        self._klipper_lines = 0
        # logs
        self._accepted: list[Accepted] = []
        self._executed: list[Executed] = []
        self._lost_oks: list[Executed] = []
        self._coil_log: list[CoilEvent] = [CoilEvent(0.0, "off", None, "", "boot")]
        self._stats = dict(max_in_flight=0, rx_overflow_bytes=0, lines_accepted=0, errors=0, resend_requests=0,
                           oks_sent=0, oks_lost=0, corrupted=0, flushed_lines=0, boots=0, keepalives=0, links=0)

    # -- lifecycle --------------------------------------------------------------------------------

    def start(self) -> str:
        """Create the pty and start the threads; returns the port path to open."""
        self._t0 = time.monotonic()
        self._new_link()
        for target, name in ((self._firmware_loop, "firmware"), (self._transmit_loop, "transmit")):
            thread = threading.Thread(target=target, name=f"virtual-printer-{name}", daemon=True)
            thread.start()
            self._threads.append(thread)
        return self.port

    def stop(self) -> None:
        """Stop all threads and close the pty."""
        with self._cv:
            self._stopping = True
            self._cv.notify_all()
        with self._out_cv:
            self._out_cv.notify_all()
        link = self._link
        if link is not None:
            link.close()
        for thread in self._threads:
            thread.join(timeout=2.0)
        for old in self._links:
            old.close()
            for fd in (old.stop_r, old.stop_w):
                try:
                    os.close(fd)
                except OSError:
                    pass  # closed before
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
            return list(self._accepted)

    def executed(self) -> list[Executed]:
        """Commands run, in order."""
        with self._cv:
            return list(self._executed)

    def lost_oks(self) -> list[Executed]:
        """Commands whose ``ok`` was dropped by fault injection, in order."""
        with self._cv:
            return list(self._lost_oks)

    def coil_log(self) -> list[CoilEvent]:
        """Coil state changes with their time; starts with the state at boot ("off")."""
        with self._cv:
            return list(self._coil_log)

    @property
    def coil_state(self) -> str:
        with self._cv:
            return self._tracker.state

    def stats(self) -> EmulatorStats:
        with self._cv:
            return EmulatorStats(**self._stats)

    def wait_for(self, predicate: Callable[[VirtualPrinter], bool], timeout_s: float) -> bool:
        """Block until ``predicate(printer)`` is true or ``timeout_s`` passes; returns the predicate."""
        with self._cv:
            return self._cv.wait_for(lambda: predicate(self), timeout=timeout_s)

    # -- requests (any thread) --------------------------------------------------------------------

    def reset(self) -> None:
        """Reboot now, as a reset button would."""
        with self._cv:
            self._reboot_at = time.monotonic()
            self._cv.notify_all()

    def disconnect(self, reconnect_after_s: float | None = None) -> None:
        """Drop the link (the host sees I/O errors); optionally bring a new pty up at ``link_path``."""
        with self._cv:
            self._drop_link(reconnect_after_s)

    # -- pty --------------------------------------------------------------------------------------

    def _now(self) -> float:
        return time.monotonic()

    def _t(self) -> float:
        return time.monotonic() - self._t0

    def _new_link(self) -> None:
        link = _Link(self.config.link_path)
        self._links.append(link)
        with self._cv:
            self._link = link
            self._link_gen += 1
            self._stats["links"] += 1
            gen = self._link_gen
            self._cv.notify_all()
        thread = threading.Thread(target=self._receive_loop, args=(link, gen), name="virtual-printer-receive",
                                  daemon=True)
        thread.start()
        self._threads.append(thread)

    def _drop_link(self, reconnect_after_s: float | None) -> None:
        link = self._link
        if link is not None:
            link.close()
        if self.config.link_path and os.path.islink(self.config.link_path):
            # an unplugged USB device loses its by-id link too; a stale one could lead a host to
            # whatever pty gets the old number next
            os.unlink(self.config.link_path)
        self._link_gen += 1  # pending output for the old link is dropped
        self._rx.clear()
        self._rx_lines = 0
        self._inbound.clear()
        if reconnect_after_s is not None:
            self._reconnect_at = self._now() + reconnect_after_s
        self._cv.notify_all()

    def _receive_loop(self, link: _Link, gen: int) -> None:
        while True:
            try:
                ready, _, _ = select.select([link.master, link.stop_r], [], [])
            except (OSError, ValueError):
                break
            if link.stop_r in ready or not link.open:
                break
            try:
                data = os.read(link.master, 4096)
            except BlockingIOError:
                continue
            except OSError as err:
                if err.errno in (errno.EIO, errno.EBADF):
                    break
                raise
            if not data:
                break
            with self._cv:
                if gen != self._link_gen or self._stopping:
                    break
                if data[0] != 0:
                    if data[0] & _TIOCPKT_FLUSHREAD and self.config.reset_on_open \
                            and self.config.dialect == "marlin":
                        self._reboot_at = self._now()  # the host opened the port: DTR reset
                        self._cv.notify_all()
                    continue
                if self.config.wire_delay_s > 0:
                    self._inbound.append((self._now() + self.config.wire_delay_s, gen, data[1:]))
                    self._cv.notify_all()
                else:
                    self._on_bytes(data[1:])

    def _on_bytes(self, data: bytes) -> None:
        now = self._now()
        if now < self._booting_until or self._reboot_at is not None:
            return  # the bootloader does not listen
        # bytes come in one by one on a real UART and the firmware drains complete lines as they
        # arrive, so a chunk is taken line by line rather than dumped into the buffer at once
        for piece in data.splitlines(keepends=True):
            room = self.config.rx_buffer_bytes - len(self._rx)
            if len(piece) > room:
                self._stats["rx_overflow_bytes"] += len(piece) - max(room, 0)
                piece = piece[:max(room, 0)]
            if not piece:
                continue
            start = len(self._rx)
            self._rx += piece
            if not piece.endswith(b"\n"):
                continue
            self._rx_lines += 1
            if self.config.dialect == "marlin":
                line_start = self._rx.rfind(b"\n", 0, start) + 1
                self._emergency_parse(bytes(self._rx[line_start:]))
            self._note_in_flight()
            if not (self._blocking or self._killed or self._hung or self._banner_at is not None):
                # a command's parse time is short next to a line's arrival, so the firmware moves
                # lines into its command buffer as they come, except while a command blocks
                self._intake()
        self._cv.notify_all()

    def _note_in_flight(self) -> None:
        in_flight = self._rx_lines + len(self._ring)
        if in_flight > self._stats["max_in_flight"]:
            self._stats["max_in_flight"] = in_flight

    def _deliver(self) -> float | None:
        """Move bytes that have crossed the wire into the receive buffer; return the next due time."""
        now = self._now()
        while self._inbound and self._inbound[0][0] <= now:
            _, gen, data = self._inbound.popleft()
            if gen == self._link_gen:
                self._on_bytes(data)
        return self._inbound[0][0] if self._inbound else None

    def _emergency_parse(self, chunk: bytes) -> None:
        # Marlin's EMERGENCY_PARSER acts on M112/M108 as they arrive, ahead of the queue
        for raw in chunk.split(b"\n")[:-1]:
            text = raw.decode("latin-1").strip()
            text = re.sub(r"^N\d+\s*", "", text).split("*", 1)[0].strip().upper()
            if text == "M112":
                self._kill()
            elif text == "M108":
                self._user_continue = True

    # -- output -----------------------------------------------------------------------------------

    def _emit(self, *lines: str) -> None:
        data = "".join(line + "\n" for line in lines).encode()
        with self._out_cv:
            self._out.append((self._now() + self.config.link_delay_s, self._link_gen, data))
            self._out_cv.notify()

    def _transmit_loop(self) -> None:
        while True:
            with self._out_cv:
                while True:
                    if self._stopping:
                        return
                    now = self._now()
                    if self._out and self._out[0][0] <= now:
                        break
                    self._out_cv.wait(None if not self._out else self._out[0][0] - now)
                batch = []
                while self._out and self._out[0][0] <= now:
                    batch.append(self._out.popleft())
            link, gen = self._link, self._link_gen
            data = b"".join(d for _, g, d in batch if g == gen)
            if link is not None and data:
                link.write(data)

    # -- the firmware -----------------------------------------------------------------------------

    def _firmware_loop(self) -> None:
        with self._cv:
            while not self._stopping:
                self._deliver()
                now = self._now()
                if self._reconnect_at is not None and now >= self._reconnect_at:
                    self._reconnect_at = None
                    self._cv.release()
                    try:
                        self._new_link()
                    finally:
                        self._cv.acquire()
                    continue
                if self._reboot_at is not None and now >= self._reboot_at:
                    self._boot()
                    continue
                if self._banner_at is not None and now >= self._banner_at:
                    self._banner_at = None
                    self._emit("start", "echo:Marlin gcodemag virtual printer", "echo: Last Updated: emulator",
                               f"echo:BUFSIZE {self.config.bufsize} ADVANCED_OK {int(self.config.advanced_ok)}")
                    continue
                if not (self._killed or self._hung or self._banner_at is not None):
                    self._intake()
                    if self._ring:
                        epoch = self._epoch
                        cmd = self._ring[0]
                        self._execute(cmd, epoch)
                        if epoch == self._epoch and self._ring and self._ring[0] is cmd:
                            self._ring.popleft()
                        self._cv.notify_all()
                        continue
                self._cv.wait(self._next_timer(now))

    def _next_timer(self, now: float) -> float | None:
        inbound = self._inbound[0][0] if self._inbound else None
        times = [t for t in (self._reconnect_at, self._reboot_at, self._banner_at, inbound) if t is not None]
        return max(0.0, min(times) - now) if times else None

    def _boot(self) -> None:
        self._reboot_at = None
        self._epoch += 1
        self._stats["boots"] += 1
        self._rx.clear()
        self._rx_lines = 0
        self._inbound.clear()
        self._ring.clear()
        self._planner.clear()
        self._last_n = 0
        self._killed = False
        self._hung = False
        self._relative = self._relative_e = False
        self._keepalive_s = self.config.keepalive_s
        self._tracker = CoilTracker(self.config.coil_commands, self.config.coil_variables)
        self._coil_log.append(CoilEvent(self._t(), "off", None, "", "boot"))
        self._booting_until = self._now() + self.config.boot_delay_s
        self._banner_at = self._booting_until
        self._cv.notify_all()

    def _kill(self) -> None:
        self._killed = True
        self._ring.clear()
        self._rx.clear()
        self._rx_lines = 0
        self._planner.clear()
        if self.config.dialect == "klipper":
            self._emit("!! Shutdown due to M112 command", "// Klipper state: Shutdown")
        else:
            self._emit("Error:Printer halted. kill() called!")
        self._cv.notify_all()

    # intake: receive buffer -> command buffer

    def _intake(self) -> None:
        cap = self.config.bufsize if self.config.dialect == "marlin" else 1 << 30
        while len(self._ring) < cap and self._rx_lines:
            raw, _, rest = bytes(self._rx).partition(b"\n")
            self._rx[:] = rest
            self._rx_lines -= 1
            raw = raw.rstrip(b"\r")[: self.config.max_cmd_bytes - 1]
            text = raw.decode("latin-1").lstrip(" ")
            if not text:
                continue
            if self.config.dialect == "klipper":
                index = self._klipper_lines
                self._klipper_lines += 1
                self._accept(None, _strip_number(text), index)
                if not self._line_faults(index):
                    break
                continue
            text = self._maybe_corrupt(text)
            if not self._check_marlin(text):
                break

    def _maybe_corrupt(self, text: str) -> str:
        faults = self.config.faults
        n = _leading_n(text)
        listed = n is not None and n in faults.corrupt_lines
        if not listed and not (faults.corrupt_rate and self._rng.random() < faults.corrupt_rate):
            return text
        first = 0 if faults.corrupt_leading_n else 1
        if len(text) <= first:
            return text
        pos = self._rng.randrange(first, len(text))
        choices = [c for c in "0123456789GMNXYZEF *" if c != text[pos]]
        self._stats["corrupted"] += 1
        return text[:pos] + self._rng.choice(choices) + text[pos + 1:]

    def _check_marlin(self, text: str) -> bool:
        if not text.startswith("N"):
            self._accept(None, text.split("*", 1)[0].strip(), -1)
            return True
        is_m110 = "M110" in text
        npos = 0
        if is_m110:
            second = text.find("N", text.find("M110") + 4)
            if second >= 0:
                npos = second
        digits = re.match(r"-?\d+", text[npos + 1:])
        n = int(digits.group(0)) if digits else 0
        if n != self._last_n + 1 and not is_m110:
            self._line_error("Line Number is not Last Line Number+1, Last Line: ")
            return False
        star = text.rfind("*")
        if star < 0:
            self._line_error("No Checksum with line number, Last Line: ")
            return False
        digits = re.match(r"\d+", text[star + 1:])
        if digits is None or int(digits.group(0)) != checksum(text[:star].encode("latin-1")):
            self._line_error("checksum mismatch, Last Line: ")
            return False
        self._last_n = n
        body = re.sub(r"^N-?\d+\s*", "", text[:star]).strip()
        line_n = _leading_n(text)
        self._accept(line_n, body, line_n if line_n is not None else -1)
        return self._line_faults(line_n)

    def _line_faults(self, index: int | None) -> bool:
        """Faults tied to taking a line; False when reading must stop."""
        faults = self.config.faults
        if index is None:
            return True
        if index == faults.reset_at_line:
            self._reboot_at = self._now()
            return False
        if index == faults.disconnect_at_line:
            self._drop_link(faults.reconnect_after_s)
            return False
        if index == faults.hang_at_line:
            self._hung = True
            return False
        return True

    def _line_error(self, message: str) -> None:
        self._stats["errors"] += 1
        self._stats["resend_requests"] += 1
        flushed = self._rx.count(b"\n")
        self._stats["flushed_lines"] += flushed
        self._rx.clear()
        self._rx_lines = 0
        lines = [f"Error:{message}{self._last_n}", f"Resend: {self._last_n + 1}"]
        faults = self.config.faults
        if self.config.ok_after_resend and not (
                faults.resend_without_ok_rate and self._rng.random() < faults.resend_without_ok_rate):
            lines.append("ok")
        self._emit(*lines)

    def _accept(self, n: int | None, command: str, index: int) -> None:
        self._ring.append(_Cmd(n, command, index))
        self._accepted.append(Accepted(n, command, self._t()))
        self._stats["lines_accepted"] += 1
        self._cv.notify_all()

    # execution

    def _wait_until(self, end: float, epoch: int, busy: str | None = "processing") -> bool:
        """Let time pass until ``end`` with keepalives; False if rebooted or stopped meanwhile.

        With ``busy`` set the command blocks (planner full, homing, heating, user prompt): no new
        lines are read meanwhile and keepalives go out every ``keepalive_s``.
        """
        next_ka = self._now() + self._keepalive_s if self._keepalive_s else None
        self._blocking = busy is not None
        try:
            while True:
                inbound = self._deliver()
                if self._stopping or epoch != self._epoch or self._killed:
                    return False
                now = self._now()
                if busy == "paused for user" and self._user_continue:
                    self._user_continue = False
                    return True
                if now >= end:
                    return True
                if busy and next_ka is not None and now >= next_ka:
                    self._emit(f"echo:busy: {busy}")
                    self._stats["keepalives"] += 1
                    next_ka += self._keepalive_s
                wake = end if next_ka is None or not busy else min(end, next_ka)
                timers = [t for t in (self._reboot_at, self._reconnect_at, inbound) if t is not None]
                if timers:
                    wake = min(wake, min(timers))
                self._cv.wait(max(0.0, wake - now))
                if self._reboot_at is not None and self._now() >= self._reboot_at:
                    return False
                if self._reconnect_at is not None and self._now() >= self._reconnect_at:
                    self._reconnect_at = None
                    self._cv.release()
                    try:
                        self._new_link()
                    finally:
                        self._cv.acquire()
        finally:
            self._blocking = False

    def _sync(self, epoch: int) -> bool:
        end = self._planner[-1] if self._planner else self._now()
        ok = self._wait_until(end, epoch)
        self._expire_blocks()
        return ok

    def _expire_blocks(self) -> None:
        now = self._now()
        while self._planner and self._planner[0] <= now:
            self._planner.popleft()

    def _plan(self, duration_s: float, epoch: int) -> bool:
        self._expire_blocks()
        while len(self._planner) >= self.config.planner_blocks:
            if not self._wait_until(self._planner[0], epoch):
                return False
            self._expire_blocks()
        start = max(self._now(), self._planner[-1] if self._planner else 0.0)
        self._planner.append(start + duration_s * self.config.time_scale)
        return True

    def _execute(self, cmd: _Cmd, epoch: int) -> None:
        if self.config.parse_s > 0:
            if not self._wait_until(self._now() + self.config.parse_s, epoch, busy=None):
                return
        word = command_word(cmd.command)
        params = {m.group(1).upper(): float(m.group(2)) for m in _NUM_RE.finditer(cmd.command[len(word):])}
        reply_ok = True
        if word in _SYNC_FIRST and not self._sync(epoch):
            return
        if word in ("G0", "G1", "G2", "G3"):
            if not self._plan(self._move_time_s(word, params), epoch):
                return
        elif word == "G4":
            dwell_s = params.get("P", 0.0) / 1000.0 + params.get("S", 0.0)
            if not self._wait_until(self._now() + dwell_s, epoch):
                return
        elif word in _LONG_SYNC:
            if not (self._sync(epoch) and self._wait_until(self._now() + self.config.home_s, epoch)):
                return
            if word == "G28":
                for axis in "XYZ":
                    self._pos[axis] = 0.0
        elif word in _HEAT_WAIT:
            if "S" in params or "R" in params:
                self._temps["B" if word in ("M190",) else "T"][1] = params.get("S", params.get("R", 0.0))
            if not self._wait_until(self._now() + self.config.heat_s, epoch):
                return
            for value in self._temps.values():
                value[0] = value[1] if value[1] > 0 else 20.0
        elif word in _USER_WAIT:
            if not self._sync(epoch):
                return
            self._user_continue = False
            if not self._wait_until(self._now() + self.config.user_wait_s, epoch, busy="paused for user"):
                return
        elif word in ("M104", "M140"):
            target = params.get("S", 0.0)
            self._temps["T" if word == "M104" else "B"] = [target if target > 0 else 20.0, target]
        elif word == "G90":
            self._relative = self._relative_e = False
        elif word == "G91":
            self._relative = self._relative_e = True
        elif word == "M82":
            self._relative_e = False
        elif word == "M83":
            self._relative_e = True
        elif word == "G92":
            for axis in "XYZE":
                if axis in params:
                    self._pos[axis] = params[axis]
        elif word == "M110" and self.config.dialect == "marlin":
            if "N" in params:
                self._last_n = int(params["N"])  # Marlin sets it again when the M110 runs
        elif word == "M113" and "S" in params:
            self._keepalive_s = params["S"] or None
        elif word == "M112":
            self._kill()
            return
        elif word == "M105":
            reply_ok = False
            self._emit(self._temperature_ok())
        elif word == "M115":
            self._emit("FIRMWARE_NAME:gcodemag virtual printer PROTOCOL_VERSION:1.0",
                       f"Cap:ADVANCED_OK:{int(self.config.advanced_ok)}")
        elif self.config.dialect == "marlin" and (not word or word[0] not in "GMT" or not word[1:2].isdigit()):
            self._emit(f'echo:Unknown command: "{cmd.command}"')
        self._executed.append(Executed(cmd.n, cmd.command, self._t()))
        state = self._tracker.feed(cmd.command)
        last = self._coil_log[-1]
        if state is not None and (state, self._tracker.duty_r) != (last.state, last.duty_r):
            self._coil_log.append(CoilEvent(self._t(), state, cmd.n, cmd.command, duty_r=self._tracker.duty_r))
        faults = self.config.faults
        if cmd.index == faults.error_at_line:
            text = faults.error_text
            if self.config.dialect == "klipper":
                self._emit(text or "!! Move out of range: 0.000 0.000 500.000 [0.000]")
            else:
                self._emit(text or "Error:Printer halted. kill() called!")
                if text is None or "halted" in text.lower():
                    self._killed = True
                    return
        if reply_ok:
            self._ok(cmd)

    def _ok(self, cmd: _Cmd) -> None:
        faults = self.config.faults
        lost = cmd.index in faults.lose_ok_lines and cmd.index not in self._lost_once
        if lost:
            self._lost_once.add(cmd.index)
        if lost or (faults.lost_ok_rate and self._rng.random() < faults.lost_ok_rate):
            self._stats["oks_lost"] += 1
            self._lost_oks.append(Executed(cmd.n, cmd.command, self._t()))
            return
        self._stats["oks_sent"] += 1
        if self.config.dialect == "marlin" and self.config.advanced_ok:
            self._expire_blocks()
            planner_free = max(0, self.config.planner_blocks - 1 - len(self._planner))
            number = f" N{cmd.n}" if cmd.n is not None else ""
            self._emit(f"ok{number} P{planner_free} B{self.config.bufsize - len(self._ring)}")
        else:
            self._emit("ok")

    def _temperature_ok(self) -> str:
        (t_now, t_set), (b_now, b_set) = self._temps["T"], self._temps["B"]
        if self.config.dialect == "klipper":
            return f"ok B:{b_now:.1f} /{b_set:.1f} T0:{t_now:.1f} /{t_set:.1f}"
        return f"ok T:{t_now:.2f} /{t_set:.2f} B:{b_now:.2f} /{b_set:.2f} @:0 B@:0"

    def _move_time_s(self, word: str, params: dict[str, float]) -> float:
        if "F" in params and params["F"] > 0:
            self._feed_mm_min = params["F"]
        start = dict(self._pos)
        for axis in "XYZ":
            if axis in params:
                self._pos[axis] = start[axis] + params[axis] if self._relative else params[axis]
        if "E" in params:
            self._pos["E"] = start["E"] + params["E"] if self._relative_e else params["E"]
        dx, dy, dz = (self._pos[a] - start[a] for a in "XYZ")
        if word in ("G2", "G3") and ("I" in params or "J" in params):
            length = _arc_length(dx, dy, params.get("I", 0.0), params.get("J", 0.0), word == "G2")
            length = math.hypot(length, dz)
        else:
            length = math.sqrt(dx * dx + dy * dy + dz * dz)
        if length == 0.0:
            length = abs(self._pos["E"] - start["E"])
        return length / (self._feed_mm_min / 60.0)


def _strip_number(text: str) -> str:
    text = re.sub(r"^N\d+\s*", "", text.strip())
    star = text.rfind("*")
    if star >= 0 and text[star + 1:].strip().isdigit():
        text = text[:star]
    return text.strip()


def _leading_n(text: str) -> int | None:
    m = re.match(r"N(-?\d+)", text)
    return int(m.group(1)) if m else None


def _arc_length(dx: float, dy: float, i: float, j: float, clockwise: bool) -> float:
    radius = math.hypot(i, j)
    start = math.atan2(-j, -i)
    end = math.atan2(dy - j, dx - i)
    sweep = start - end if clockwise else end - start
    if sweep <= 0:
        sweep += 2 * math.pi
    return radius * sweep
