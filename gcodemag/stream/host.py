"""Stream G-code to a printer over a serial link, and make the printer safe whenever the job stops.

The transport is pyserial's ``serial_for_url``, so the port may be a device path or a URL
(``socket://host:port``, ``rfc2217://host:port``, ``loop://``). One reader thread turns bytes into lines;
the calling thread runs the protocol (:class:`gcodemag.stream.protocol.LinkProtocol`) and blocks on a
single event queue until a line arrives, a deadline passes, or a request comes (cancel, pause, resume,
signal, key). Nothing polls in a loop.

Safety: on cancel (Ctrl-C, SIGTERM, SIGHUP, :meth:`Streamer.cancel`), a printer error, a resend loop,
an unresponsive printer or a lost link, sending stops; the profile's coil-off lines go out at once,
ahead of the window (numbered as the next lines, or after an ``M110`` resync when the numbering is
broken, or unnumbered after a reset or reconnect), then the cancel script (or ``M112`` if asked). The
last acknowledged line and layer are reported. Pausing switches the coil off and resuming restores it.
"""

from __future__ import annotations

import datetime as _dt
import os
import queue
import select
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, fields
from typing import IO, Literal

import serial

from gcodemag.errors import GcodemagError, StreamError
from gcodemag.stream.coil import DEFAULT_COIL_COMMANDS, CoilTracker
from gcodemag.stream.protocol import (
    DEFAULT_LONG_COMMANDS,
    Ack,
    LinkProtocol,
    Outgoing,
    ProtocolConfig,
    ProtocolFault,
)
from gcodemag.stream.responses import Busy, Info
from gcodemag.stream.source import SourceLine, iter_commands

__all__ = ["StreamConfig", "Progress", "StreamResult", "Streamer", "stream", "DEFAULT_CANCEL_SCRIPT"]

#: A cancel script for a Marlin printer: coil off, heaters off, fan off, lift 5 mm, motors off.
DEFAULT_CANCEL_SCRIPT = ("M5", "M104 S0", "M140 S0", "M107", "G91", "G1 Z5 F600", "G90", "M84")

_READ_WAKE_S = 0.2  # reader thread re-checks its stop flag this often while the port is silent


@dataclass(frozen=True, slots=True)
class StreamConfig:
    """Everything the streamer needs besides the G-code: link, protocol and safety settings.

    Parameters
    ----------
    port : str
        Device path or pyserial URL.
    baud : int
        Baud rate (ignored by ``socket://``).
    dialect, window, use_advanced_ok, command_buffer, max_line_bytes, long_commands, ack_timeout_s, \
keepalive_s, keepalive_margin_s, long_command_timeout_s, max_timeouts, resend_limit, resend_window_s, \
resend_settle_s, ok_after_resend, handshake_timeout_s, handshake_attempts
        See :class:`gcodemag.stream.protocol.ProtocolConfig`.
    dtr : bool or None
        Set DTR before opening; None leaves pyserial's default (asserted, which resets many boards).
    startup_wait_s : float
        After opening, wait this long for the board's ``start`` (0: go straight to the handshake).
    boot_quiet_s : float
        After ``start``, the boot banner is over when the printer has been quiet this long.
    safety_timeout_s : float
        How long to wait for the coil-off lines and cancel script to be acknowledged.
    reconnect_timeout_s : float
        After a lost link, how long to keep trying to reopen the port to switch the coil off.
    emergency_stop : bool
        After the coil-off lines, send ``M112`` instead of the cancel script.
    write_timeout_s : float
        A write blocked this long counts as a lost link.
    install_signal_handlers : bool
        Handle SIGINT/SIGTERM/SIGHUP (cancel) and SIGUSR1/SIGUSR2 (pause/resume); main thread only.
    keyboard : bool
        When stdin is a terminal, 'p' pauses, 'r' resumes, 'c' or 'q' cancels.
    progress_interval_s : float
        Least time between progress callbacks.
    """

    port: str
    baud: int = 115200
    dialect: Literal["marlin", "klipper"] = "marlin"
    window: int = 1
    use_advanced_ok: bool = True
    command_buffer: int = 4
    max_line_bytes: int = 96
    long_commands: frozenset[str] = DEFAULT_LONG_COMMANDS
    ack_timeout_s: float = 5.0
    keepalive_s: float = 2.0
    keepalive_margin_s: float = 2.0
    long_command_timeout_s: float = 120.0
    max_timeouts: int = 6
    resend_limit: int = 5
    resend_window_s: float = 30.0
    resend_settle_s: float = 0.5
    ok_after_resend: bool | None = None
    handshake_timeout_s: float = 2.0
    handshake_attempts: int = 5
    dtr: bool | None = None
    startup_wait_s: float = 3.0
    boot_quiet_s: float = 0.3
    safety_timeout_s: float = 10.0
    reconnect_timeout_s: float = 5.0
    emergency_stop: bool = False
    write_timeout_s: float = 5.0
    install_signal_handlers: bool = True
    keyboard: bool = True
    progress_interval_s: float = 0.5

    def protocol_config(self) -> ProtocolConfig:
        """The protocol part of this configuration (validated)."""
        # Every protocol option of the same name is passed on; the rest are the host's own.
        shared = {f.name: getattr(self, f.name) for f in fields(ProtocolConfig) if hasattr(self, f.name)}
        shared["long_commands"] = frozenset(c.upper() for c in self.long_commands)
        return ProtocolConfig(**shared)


@dataclass(frozen=True, slots=True)
class Progress:
    """A snapshot for progress display.

    ``coil`` is the state of the last line the printer has taken. ``eta_source`` says where ``eta_s``
    comes from: ``"simulator"`` (the time estimate for the remaining lines) or ``"bytes"`` (elapsed time
    scaled by the bytes left; a rough guess), None when there is none yet.
    """

    state: str
    lines_sent: int
    lines_acked: int
    bytes_done: int
    total_bytes: int | None
    percent: float | None
    line: int | None
    layer: int | None
    z_mm: float | None
    coil: str
    eta_s: float | None
    eta_source: str | None
    elapsed_s: float
    resend_requests: int
    timeouts: int
    temperatures: tuple = ()


@dataclass(frozen=True, slots=True)
class StreamResult:
    """How a job ended.

    Attributes
    ----------
    completed : bool
        Every line was acknowledged.
    aborted : str or None
        Why the job stopped early (None when completed).
    cancelled : bool
        It stopped because it was asked to (cancel call, signal, key), not because of a fault.
    lines_sent, lines_acked : int
        File commands sent at least once, and acknowledged by the printer.
    resends : int
        Lines transmitted again after resend requests.
    resend_requests, timeouts : int
        Resend requests received; ack timeouts (each polled with M105).
    duration_s : float
        Wall time from opening the port to closing it.
    coil_state : str
        Last coil state sent to the printer: "N", "S", "off", or "unknown" when the link was lost
        with the coil possibly on.
    coil_off_confirmed : bool or None
        Whether the printer acknowledged the coil-off lines of the safety sequence (None: no safety
        sequence was needed).
    last_acked_line : int or None
        1-based input line number of the last acknowledged command.
    last_acked_layer : int or None
        Its 0-based layer.
    last_acked_z_mm : float or None
        Its layer height, when the slicer wrote one.
    advanced_ok : bool
        The firmware reported ADVANCED_OK.
    window : int
        Lines in flight that were allowed.
    coil_report : str
        What is known about the coil at the end, in words: ``"coil off, acknowledged"`` only when the
        printer acknowledged the line that switched it off; otherwise what was sent and what was not
        (``"coil-off sent, not acknowledged ..."``, ``"coil state unknown ..."``).
    """

    completed: bool
    aborted: str | None
    cancelled: bool
    lines_sent: int
    lines_acked: int
    resends: int
    resend_requests: int
    timeouts: int
    duration_s: float
    coil_state: str
    coil_off_confirmed: bool | None
    last_acked_line: int | None
    last_acked_layer: int | None
    last_acked_z_mm: float | None
    advanced_ok: bool
    window: int
    coil_report: str = ""


@dataclass(frozen=True, slots=True)
class _Sent:
    """Tag stored with every submitted line."""

    role: Literal["file", "coil_off", "cancel", "pause", "resume", "final"]
    coil_after: str
    source: SourceLine | None = None


class _Abort(Exception):
    """Internal: the job must stop. ``mode`` says how safety lines can reach the printer."""

    def __init__(self, reason: str, mode: Literal["inband", "resync", "reset", "reconnect", "raw"],
                 kind: str = "error") -> None:
        super().__init__(reason)
        self.reason = reason
        self.mode = mode
        self.kind = kind


def _mode_for(fault: ProtocolFault) -> Literal["inband", "resync", "reset"]:
    if fault.kind == "reset":
        return "reset"
    if fault.kind in ("resend_loop", "protocol"):
        return "resync"
    return "inband"


class _Reader(threading.Thread):
    """Reads the port, splits lines, posts them with their arrival time."""

    def __init__(self, ser: serial.SerialBase, events: queue.SimpleQueue, generation: int) -> None:
        super().__init__(name="gcodemag-serial-reader", daemon=True)
        self.ser = ser
        self.events = events
        self.generation = generation
        self.stopping = threading.Event()

    def run(self) -> None:
        buf = b""
        while not self.stopping.is_set():
            try:
                data = self.ser.read(1)
                if data:
                    waiting = self.ser.in_waiting
                    if waiting:
                        data += self.ser.read(waiting)
            except (serial.SerialException, OSError, TypeError, AttributeError) as err:
                # TypeError/AttributeError: pyserial's fd vanished under a concurrent close
                if not self.stopping.is_set():
                    self.events.put(("lost", self.generation, str(err) or type(err).__name__))
                return
            if not data:
                continue
            now_s = time.monotonic()
            buf += data
            *lines, buf = buf.split(b"\n")
            if lines:
                texts = [line.rstrip(b"\r").decode("utf-8", "replace") for line in lines]
                self.events.put(("rx", self.generation, now_s, texts))

    def stop(self) -> None:
        self.stopping.set()
        cancel = getattr(self.ser, "cancel_read", None)
        if cancel is not None:
            try:
                cancel()
            except (serial.SerialException, OSError):
                pass  # the port is gone already; the read ends by itself
        self.join(timeout=2.0)


class _Keyboard(threading.Thread):
    """'p' pause, 'r' resume, 'c'/'q' cancel, read from a terminal in cbreak mode."""

    def __init__(self, fd: int, events: queue.SimpleQueue) -> None:
        super().__init__(name="gcodemag-keyboard", daemon=True)
        self.fd = fd
        self.events = events
        self._stop_r, self._stop_w = os.pipe()

    def run(self) -> None:
        while True:
            ready, _, _ = select.select([self.fd, self._stop_r], [], [])
            if self._stop_r in ready:
                return
            try:
                keys = os.read(self.fd, 64).decode(errors="ignore").lower()
            except OSError:
                return
            for key in keys:
                if key == "p":
                    self.events.put(("pause",))
                elif key == "r":
                    self.events.put(("resume",))
                elif key in "cq":
                    self.events.put(("cancel", "cancelled from the keyboard"))

    def stop(self) -> None:
        os.write(self._stop_w, b"x")
        self.join(timeout=1.0)
        os.close(self._stop_r)
        os.close(self._stop_w)


class Streamer:
    """Sends G-code lines to a printer and keeps the coil safe.

    Parameters
    ----------
    config : StreamConfig
    coil_commands : mapping of str to sequence of str
        The profile's coil line templates for "N", "S" and "off" (``{duty}``, ``{duty_r}`` and
        variables allowed; plain lines too). Coil commands in the input are recognised at any duty.
    coil_variables : mapping, optional
        The profile's ``[variables]`` used by the templates (pins, ports).
    cancel_script : sequence of str
        Lines sent after the coil-off lines when a job is stopped.
    time_remaining_s : callable, optional
        ``time_remaining_s(line_index) -> float``: the simulator's time for the lines after the given
        0-based input line; used for the ETA. Without it the ETA is scaled from bytes.
    total_bytes : int, optional
        Size of the input, for percentages (the CLI passes the file size).
    on_progress : callable, optional
        Called with a :class:`Progress` at most every ``progress_interval_s`` and on state changes.
    on_message : callable, optional
        Called with one line of text for notable events (resends, pauses, why a job stopped).
    wire_log : text file, optional
        Receives every line sent (``>``) and received (``<``) and events (``#``), time-stamped.

    Examples
    --------
    >>> streamer = Streamer(StreamConfig(port="/dev/ttyUSB0"))       # doctest: +SKIP
    >>> result = streamer.run(open("part.gcode"))                   # doctest: +SKIP
    """

    def __init__(self, config: StreamConfig, *, coil_commands: Mapping[str, Sequence[str]] = DEFAULT_COIL_COMMANDS,
                 coil_variables: Mapping[str, object] | None = None,
                 cancel_script: Sequence[str] = DEFAULT_CANCEL_SCRIPT,
                 time_remaining_s: Callable[[int], float] | None = None, total_bytes: int | None = None,
                 on_progress: Callable[[Progress], None] | None = None,
                 on_message: Callable[[str], None] | None = None, wire_log: IO[str] | None = None) -> None:
        self.config = config
        self._protocol_config = config.protocol_config()
        self._coil = CoilTracker(coil_commands, coil_variables)
        self.cancel_script = tuple(line for line in cancel_script if line.strip())
        self._time_remaining_s = time_remaining_s
        self.total_bytes = total_bytes
        self._on_progress = on_progress
        self._on_message = on_message
        self._wire_log = wire_log
        self._events: queue.SimpleQueue = queue.SimpleQueue()
        self._proto = LinkProtocol(self._protocol_config)
        self._ser: serial.SerialBase | None = None
        self._reader: _Reader | None = None
        self._generation = 0
        self._t0 = time.monotonic()
        self._wall0 = _dt.datetime.now()
        self._state = "connecting"
        self._paused = False
        self._pause_requested = False
        self._pause_deferred = 0
        self._coil_at_pause = "off"
        self._duty_at_pause = 0.0
        self._hurry = False
        self._lines_sent = 0
        self._lines_acked = 0
        self._last_acked: SourceLine | None = None
        self._coil_acked = "off"
        self._first_send_s: float | None = None
        self._last_progress_s = 0.0
        self._source_done = False
        self._ran = False
        self._coil_lost = False
        self._coil_off_written = False  # a coil-off line of the safety sequence reached the port
        self._cancelled = False
        self._acked_roles: dict[str, int] = {}

    # -- requests (any thread, or a signal handler) -----------------------------------------------

    def cancel(self, reason: str = "cancelled") -> None:
        """Stop the job safely. Safe to call from any thread."""
        self._events.put(("cancel", reason))

    def pause(self) -> None:
        """Stop sending and switch the coil off. Safe to call from any thread."""
        self._events.put(("pause",))

    def resume(self) -> None:
        """Restore the coil state and carry on. Safe to call from any thread."""
        self._events.put(("resume",))

    # -- main entry -------------------------------------------------------------------------------

    def run(self, lines: Iterable[str]) -> StreamResult:
        """Stream ``lines`` (any iterable of G-code lines, a generator included) and return the result.

        Raises
        ------
        StreamError
            Before anything was sent: the port cannot be opened or the printer does not answer the
            handshake. Failures during the job do not raise; they are in the result.
        """
        if self._ran:
            raise StreamError("a Streamer runs once; make a new one for the next job")
        self._ran = True
        self._t0 = time.monotonic()
        self._wall0 = _dt.datetime.now()
        source = iter_commands(lines)
        aborted: str | None = None
        confirmed: bool | None = None
        restore = self._install_handlers()
        try:
            self._log("#", f"gcodemag stream to {self.config.port} ({self.config.dialect}, {self.config.baud} baud)")
            try:
                self._connect()
            except _Abort as stop:
                # nothing was sent yet: there is nothing to make safe
                aborted = stop.reason
                self._cancelled = stop.kind == "cancel"
                self._message(f"stopped before the job started: {stop.reason}")
                return self._result(aborted, None)
            self._state = "streaming"
            try:
                self._stream(source)
            except _Abort as stop:
                aborted = stop.reason
                self._cancelled = stop.kind == "cancel"
                confirmed = self._make_safe(stop)
            except KeyboardInterrupt:
                aborted = "interrupted (KeyboardInterrupt)"
                self._cancelled = True
                confirmed = self._make_safe(_Abort(aborted, "inband", "cancel"))
            except Exception as err:
                # a bug or a failing callback must still leave the coil off before it propagates
                self._make_safe(_Abort(f"internal error: {err!r}", "inband"))
                raise
            return self._result(aborted, confirmed)
        finally:
            self._close()
            restore()
            if self._wire_log is not None:
                self._wire_log.flush()

    # -- connection -------------------------------------------------------------------------------

    def _open(self) -> None:
        cfg = self.config
        try:
            ser = serial.serial_for_url(cfg.port, baudrate=cfg.baud, timeout=_READ_WAKE_S,
                                        write_timeout=cfg.write_timeout_s, do_not_open=True)
            if cfg.dtr is not None:
                ser.dtr = cfg.dtr
            ser.open()
        except (serial.SerialException, OSError, ValueError) as err:
            raise StreamError(f"cannot open {cfg.port}: {err}") from None
        self._generation += 1
        self._ser = ser
        self._reader = _Reader(ser, self._events, self._generation)
        self._reader.start()
        self._log("#", f"port {cfg.port} open")

    def _close(self) -> None:
        if self._reader is not None:
            self._reader.stop()
            self._reader = None
        if self._ser is not None:
            try:
                self._ser.close()
            except (serial.SerialException, OSError):
                pass  # closing a port that already vanished
            self._ser = None

    def _connect(self) -> None:
        self._open()
        if self.config.startup_wait_s > 0:
            self._await_boot(self.config.startup_wait_s, need_start=True)
        for out in self._proto.begin(self._now()):
            self._write(out)
        while self._proto.state == "handshake":
            try:
                outs = self._proto.due(self._now())
            except ProtocolFault as fault:
                raise StreamError(f"the printer on {self.config.port} does not answer: {fault.message}") from None
            for out in outs:
                self._write(out)
            self._wait(self._proto.deadline_s())
        mode = "ADVANCED_OK, window %d" % self._proto.window if self._proto.advanced_ok else \
            "window %d" % self._proto.window
        self._message(f"connected to {self.config.port} ({mode})")

    def _await_boot(self, limit_s: float, *, need_start: bool) -> None:
        """Wait for ``start`` (if ``need_start``) and then for the banner to end, within ``limit_s``."""
        deadline = self._now() + limit_s
        seen_start = not need_start
        last_rx = self._now()
        while True:
            now = self._now()
            if now >= deadline:
                return
            if seen_start and now - last_rx >= self.config.boot_quiet_s:
                return
            until = deadline if not seen_start else min(deadline, last_rx + self.config.boot_quiet_s)
            for lines in self._wait_raw(until - now):
                last_rx = self._now()
                if any(line.strip().lower() == "start" for line in lines):
                    seen_start = True

    # -- the job ----------------------------------------------------------------------------------

    def _stream(self, source: Iterator[SourceLine]) -> None:
        proto = self._proto
        final_checked = False
        while True:
            self._apply_pause_requests()
            while not self._paused and proto.ready_for_new() and not self._source_done:
                if self._pause_requested:
                    break
                try:
                    src = next(source)
                except StopIteration:
                    self._source_done = True
                    break
                except GcodemagError as err:
                    raise _Abort(f"input error: {err}", "inband", "input") from None
                self._submit_file_line(src)
            self._flush_due()
            if self._source_done and not self._paused and proto.idle:
                if self._coil.state != "off":
                    self._message(f"the file ends with the coil {self._coil.state}: switching it off")
                    self._submit_coil("off", "final")
                    continue
                if not final_checked and proto.numbered and not proto.advanced_ok:
                    # plain oks are only counted; an M105 barrier proves the printer took everything
                    final_checked = True
                    proto.submit("M105", _Sent("final", self._coil.state), kind="poll", oob=True)
                    continue
                self._state = "done"
                self._progress(force=True)
                self._message(f"done: {self._lines_acked} lines acknowledged")
                return
            self._wait(proto.deadline_s())

    def _submit_file_line(self, src: SourceLine) -> None:
        self._coil.feed(src.command)
        try:
            self._proto.submit(src.command, _Sent("file", self._coil.state, src))
        except StreamError as err:
            raise _Abort(f"line {src.index + 1}: {err.message}", "inband", "input") from None
        self._lines_sent += 1
        if self._first_send_s is None:
            self._first_send_s = self._now()

    def _submit_coil(self, state: str, role: str, duty_r: float = 1.0) -> None:
        """The profile's lines for ``state`` at ``duty_r``, out of band: they go ahead of the window."""
        for line in self._coil.commands_for(state, duty_r):
            self._coil.feed(line)
            self._proto.submit(line, _Sent(role, self._coil.state), kind="safety", oob=True)

    def _apply_pause_requests(self) -> None:
        if self._pause_requested and not self._paused:
            # a multi-line coil command is finished first, so that its pins end consistent
            if self._coil.mid_sequence and self._pause_deferred < 8 and not self._source_done:
                self._pause_deferred += 1
                return
            self._pause_requested = False
            self._pause_deferred = 0
            self._paused = True
            self._state = "paused"
            self._coil_at_pause = self._coil.state
            self._duty_at_pause = self._coil.duty_r
            self._submit_coil("off", "pause")
            where = self._where()
            self._message(f"paused after {where}; coil off (was {self._coil_at_pause})")
            self._progress(force=True)

    def _resume(self) -> None:
        if self._pause_requested and not self._paused:
            self._pause_requested = False
            return
        if not self._paused:
            return
        self._paused = False
        self._state = "streaming"
        if self._coil_at_pause in ("N", "S"):
            self._submit_coil(self._coil_at_pause, "resume", self._duty_at_pause)
            self._message(f"resumed; coil {self._coil_at_pause} restored at duty {self._duty_at_pause:.3g}")
        else:
            self._message("resumed")
        self._progress(force=True)

    # -- waiting and events -----------------------------------------------------------------------

    def _wait(self, deadline_s: float | None) -> None:
        """Block until an event arrives or the deadline (or the next progress tick) passes."""
        now = self._now()
        limit = None if deadline_s is None else max(0.0, deadline_s - now)
        if self._on_progress is not None and self._state in ("streaming", "paused"):
            tick = self.config.progress_interval_s
            limit = tick if limit is None else min(limit, tick)
        try:
            event = self._events.get(timeout=limit) if limit is None or limit > 0 else self._events.get_nowait()
        except queue.Empty:
            self._progress()
            return
        self._handle(event)
        while True:
            try:
                event = self._events.get_nowait()
            except queue.Empty:
                break
            self._handle(event)
        self._progress()

    def _drain_events(self) -> None:
        while True:
            try:
                event = self._events.get_nowait()
            except queue.Empty:
                return
            self._handle(event)

    def _wait_raw(self, timeout_s: float) -> list[list[str]]:
        """Wait for received lines without feeding the protocol (boot banner); honours cancel."""
        batches = []
        try:
            event = self._events.get(timeout=max(0.0, timeout_s))
        except queue.Empty:
            return batches
        pending = [event]
        while True:
            try:
                pending.append(self._events.get_nowait())
            except queue.Empty:
                break
        for ev in pending:
            if ev[0] == "rx" and ev[1] == self._generation:
                for text in ev[3]:
                    self._log("<", text, ev[2])
                batches.append(ev[3])
            elif ev[0] == "lost" and ev[1] == self._generation:
                raise _Abort(f"link lost: {ev[2]}", "reconnect", "disconnect")
            elif ev[0] in ("cancel", "signal"):
                self._handle(ev)
        return batches

    def _handle(self, event: tuple) -> None:
        kind = event[0]
        if kind == "rx":
            if event[1] != self._generation:
                return
            first: _Abort | None = None
            for text in event[3]:
                # the rest of the batch still counts (Klipper acks the line it refused with "!!")
                try:
                    self._receive(text, event[2])
                except _Abort as stop:
                    first = first or stop
            if first is not None:
                raise first
        elif kind == "lost":
            if event[1] == self._generation:
                raise _Abort(f"link lost: {event[2]}", "reconnect", "disconnect")
        elif kind == "cancel":
            self._request_cancel(event[1])
        elif kind == "signal":
            signum = event[1]
            if signum in (signal.SIGUSR1,):
                self._request_pause()
            elif signum in (signal.SIGUSR2,):
                self._resume()
            else:
                self._request_cancel(f"interrupted by {signal.Signals(signum).name}")
        elif kind == "pause":
            self._request_pause()
        elif kind == "resume":
            self._resume()

    def _request_cancel(self, reason: str) -> None:
        if self._state in ("stopping",):
            self._hurry = True
            self._message("second cancel: sending the coil-off line raw and leaving")
            return
        raise _Abort(reason, "inband", "cancel")

    def _request_pause(self) -> None:
        if self._state == "streaming" and not self._paused:
            self._pause_requested = True

    def _receive(self, text: str, at_s: float) -> None:
        self._log("<", text, at_s)
        try:
            got = self._proto.receive(text, at_s)
        except ProtocolFault as fault:
            raise _Abort(fault.message, _mode_for(fault), fault.kind) from None
        for ack in got.acked:
            self._on_ack(ack)
        response = got.response
        if got.note:
            self._log("#", got.note)
        if isinstance(response, Busy) and response.reason.lower() != "processing":
            self._message(f"printer busy: {response.reason}")
        elif isinstance(response, Info) and self._state != "connecting":
            self._message(f"printer: {response.text}")

    def _on_ack(self, ack: Ack) -> None:
        tag = ack.tag
        if not isinstance(tag, _Sent):
            return
        self._coil_acked = tag.coil_after
        self._acked_roles[tag.role] = self._acked_roles.get(tag.role, 0) + 1
        if tag.role == "file" and tag.source is not None:
            self._lines_acked += 1
            self._last_acked = tag.source

    def _flush_due(self) -> None:
        deadline = self._proto.deadline_s()
        if deadline is not None and self._now() >= deadline:
            # lines may have arrived while this thread was busy: read them before calling a timeout
            self._drain_events()
        try:
            outs = self._proto.due(self._now())
        except ProtocolFault as fault:
            raise _Abort(fault.message, _mode_for(fault), fault.kind) from None
        for out in outs:
            self._write(out)

    def _write(self, out: Outgoing) -> None:
        if self._ser is None:
            raise _Abort("link lost", "reconnect", "disconnect")
        try:
            self._ser.write(out.data)
        except (serial.SerialException, OSError) as err:
            raise _Abort(f"link lost while writing: {err}", "reconnect", "disconnect") from None
        self._log(">", out.text)
        if self._state == "stopping" and out.command == self._coil.commands_for("off")[-1]:
            self._coil_off_written = True

    # -- stopping safely --------------------------------------------------------------------------

    def _make_safe(self, stop: _Abort) -> bool:
        """Coil off, then cancel script (or M112). Returns whether the coil-off was acknowledged."""
        self._state = "stopping"
        self._log("#", f"stopping: {stop.reason}")
        self._message(f"stopping: {stop.reason}; last acknowledged: {self._where()}")
        mode = stop.mode
        if mode == "reconnect":
            if not self._reconnect():
                self._message(f"could not reach the printer again within {self.config.reconnect_timeout_s:g} s; "
                              f"the coil may still be {self._coil.state}")
                self._coil_lost = self._coil.state != "off"
                return False
            mode = "raw"
        elif mode == "reset":
            try:
                self._await_boot(min(3.0, self.config.safety_timeout_s), need_start=False)
            except _Abort:
                pass  # a link lost or a second cancel here: the raw lines below are still tried
            mode = "raw"
        confirmed = self._safety_sequence(mode)
        if not confirmed and mode != "raw" and not self._hurry and self._ser is not None:
            self._message("coil-off not acknowledged; sending it again unnumbered")
            confirmed = self._safety_sequence("raw")
        if self._hurry and not confirmed:
            self._raw_coil_off()
        self._state = "aborted"
        self._message(("coil off acknowledged" if confirmed else "coil off NOT acknowledged by the printer")
                      + f"; stopped after {self._where()}")
        return confirmed

    def _raw_coil_off(self) -> None:
        for line in self._coil.commands_for("off"):
            try:
                self._write(self._proto.raw(line))
            except _Abort:
                return

    def _safety_sequence(self, mode: str) -> bool:
        """Submit coil-off and cancel lines and wait for them; True once the coil-off is acknowledged."""
        proto = self._proto
        now = self._now()
        if mode == "raw":
            proto.to_raw(now)
        elif mode == "resync":
            proto.resync(now)
        else:
            proto.begin_abort()
        wanted = self._acked_roles.get("coil_off", 0) + len(self._coil.commands_for("off"))
        self._submit_coil("off", "coil_off")
        if not self.config.emergency_stop:
            for line in self.cancel_script:
                self._coil.feed(line)
                try:
                    # only the coil-off jumps the window; the rest may wait for room like any line
                    proto.submit(line, _Sent("cancel", self._coil.state), kind="safety")
                except StreamError as err:
                    self._message(f"cancel script line skipped: {err.message}")

        def coil_off_acked() -> bool:
            return self._acked_roles.get("coil_off", 0) >= wanted

        deadline = self._now() + self.config.safety_timeout_s
        while self._now() < deadline:
            try:
                self._flush_due()
            except _Abort as again:
                self._log("#", f"during the safety sequence: {again.reason}")
                break
            if coil_off_acked() and self.config.emergency_stop:
                break
            if coil_off_acked() and (proto.idle or self._hurry):
                return True
            if self._hurry:
                return False
            wake = proto.deadline_s()
            try:
                self._wait(deadline if wake is None else min(deadline, wake))
            except _Abort as again:
                self._log("#", f"during the safety sequence: {again.reason}")
                if again.mode == "reconnect":
                    self._coil_lost = not coil_off_acked()
                    return coil_off_acked()
        if self.config.emergency_stop and self._ser is not None:
            try:
                self._write(proto.raw("M112"))
                self._message("M112 sent")
            except _Abort:
                self._message("M112 could not be sent: the link is gone")
        return coil_off_acked()

    def _reconnect(self) -> bool:
        self._close()
        deadline = self._now() + self.config.reconnect_timeout_s
        while self._now() < deadline and not self._hurry:
            try:
                self._open()
            except StreamError:
                try:
                    event = self._events.get(timeout=0.1)  # also the pause between attempts
                except queue.Empty:
                    continue
                if event[0] == "cancel" or (event[0] == "signal"
                                            and event[1] not in (signal.SIGUSR1, signal.SIGUSR2)):
                    self._hurry = True
                continue
            self._message(f"reconnected to {self.config.port}")
            try:
                self._await_boot(min(self.config.startup_wait_s, 3.0), need_start=True)
            except _Abort:
                return False
            return True
        return False

    # -- progress, messages, log ------------------------------------------------------------------

    def _now(self) -> float:
        return time.monotonic()

    def _where(self) -> str:
        src = self._last_acked
        if src is None:
            return "no line yet"
        text = f"line {src.index + 1} ({src.command!r})"
        if src.layer is not None:
            text += f", layer {src.layer}"
        if src.z_mm is not None:
            text += f" at Z {src.z_mm:g} mm"
        return text

    def _message(self, text: str) -> None:
        self._log("#", text)
        if self._on_message is not None:
            self._on_message(text)

    def _log(self, arrow: str, text: str, at_s: float | None = None) -> None:
        if self._wire_log is None:
            return
        at = self._now() if at_s is None else at_s
        rel = at - self._t0
        wall = (self._wall0 + _dt.timedelta(seconds=rel)).isoformat(timespec="milliseconds")
        self._wire_log.write(f"{wall} {rel:11.6f} {arrow} {text}\n")

    def _progress(self, force: bool = False) -> None:
        if self._on_progress is None:
            return
        now = self._now()
        if not force and now - self._last_progress_s < self.config.progress_interval_s:
            return
        self._last_progress_s = now
        self._on_progress(self.progress())

    def progress(self) -> Progress:
        """A snapshot of where the job is."""
        now = self._now()
        src = self._last_acked
        done = src.bytes_end if src is not None else 0
        total = self.total_bytes
        percent = None if not total else min(100.0, 100.0 * done / total)
        eta, eta_source = None, None
        if src is not None and self._time_remaining_s is not None:
            eta, eta_source = float(self._time_remaining_s(src.index)), "simulator"
        elif src is not None and total and done and self._first_send_s is not None:
            eta, eta_source = (now - self._first_send_s) * (total - done) / done, "bytes"
        if self._state == "done":
            eta = 0.0
            percent = None if percent is None else 100.0  # trailing comments are never acknowledged
        return Progress(
            state=self._state, lines_sent=self._lines_sent, lines_acked=self._lines_acked, bytes_done=done,
            total_bytes=total, percent=percent, line=None if src is None else src.index + 1,
            layer=None if src is None else src.layer, z_mm=None if src is None else src.z_mm,
            coil=self._coil_acked, eta_s=eta, eta_source=eta_source, elapsed_s=now - self._t0,
            resend_requests=self._proto.resend_requests, timeouts=self._proto.timeouts,
            temperatures=self._proto.last_temperatures)

    def _result(self, aborted: str | None, confirmed: bool | None) -> StreamResult:
        src = self._last_acked
        coil = self._coil.state
        if aborted is not None and not confirmed and self._coil_lost:
            coil = "unknown"
        return StreamResult(
            completed=aborted is None, aborted=aborted, cancelled=self._cancelled, lines_sent=self._lines_sent,
            lines_acked=self._lines_acked, resends=self._proto.retransmissions,
            resend_requests=self._proto.resend_requests, timeouts=self._proto.timeouts,
            duration_s=self._now() - self._t0, coil_state=coil, coil_off_confirmed=confirmed,
            last_acked_line=None if src is None else src.index + 1,
            last_acked_layer=None if src is None else src.layer,
            last_acked_z_mm=None if src is None else src.z_mm,
            advanced_ok=self._proto.advanced_ok, window=self._proto.window,
            coil_report=self._coil_report(aborted, confirmed))

    def _coil_report(self, aborted: str | None, confirmed: bool | None) -> str:
        # Only an acknowledgement proves the printer ran a line; say no more than is known.
        if aborted is None:
            return f"coil {self._coil_acked}, acknowledged"
        if confirmed:
            return "coil off, acknowledged"
        if confirmed is None:
            return f"coil {self._coil_acked}: nothing was sent"
        if self._coil_off_written:
            return f"coil-off sent, not acknowledged (last acknowledged coil state: {self._coil_acked})"
        return (f"coil state unknown: no coil-off could be sent (last acknowledged coil state: "
                f"{self._coil_acked}); switch it off at the printer")

    # -- signals and keyboard ---------------------------------------------------------------------

    def _install_handlers(self) -> Callable[[], None]:
        undo: list[Callable[[], None]] = []
        if self.config.install_signal_handlers and threading.current_thread() is threading.main_thread():
            def on_signal(signum: int, frame: object) -> None:
                # SimpleQueue.put is reentrant, so this is safe whatever the main thread was doing
                self._events.put(("signal", signum))

            wanted = [signal.SIGINT, signal.SIGTERM, signal.SIGUSR1, signal.SIGUSR2]
            if hasattr(signal, "SIGHUP"):
                wanted.append(signal.SIGHUP)
            for signum in wanted:
                previous = signal.signal(signum, on_signal)
                undo.append(lambda s=signum, p=previous: signal.signal(s, p))
        if self.config.keyboard and sys.stdin is not None and sys.stdin.isatty():
            try:
                import termios
                import tty
                fd = sys.stdin.fileno()
                saved = termios.tcgetattr(fd)
                tty.setcbreak(fd)
            except (ImportError, OSError, ValueError):
                pass  # no terminal control here: the keys are simply not available
            else:
                keys = _Keyboard(fd, self._events)
                keys.start()
                undo.append(lambda: termios.tcsetattr(fd, termios.TCSADRAIN, saved))
                undo.append(keys.stop)

        def restore() -> None:
            for step in reversed(undo):
                step()

        return restore


def stream(lines: Iterable[str], config: StreamConfig, **options) -> StreamResult:
    """Stream ``lines`` with a new :class:`Streamer`; ``options`` are its keyword arguments."""
    return Streamer(config, **options).run(lines)
