"""Stream G-code to a printer over a serial link, and make the printer safe whenever the job stops.

The scheduling loop: the calling thread runs the protocol (:class:`gcodemag.stream.protocol.LinkProtocol`)
and blocks on a single event queue until a line arrives (the reader thread of
:class:`gcodemag.stream.transport.SerialTransport` posts them), a deadline passes, or a request comes
(:meth:`Streamer.cancel`, :meth:`~Streamer.pause`, :meth:`~Streamer.resume`, from any thread or a
signal handler; :mod:`gcodemag.stream.events`). Nothing polls in a loop. Pausing switches the coil
off and resuming restores it, at the duty it had (:mod:`gcodemag.stream.pausing`). Stopping is
:mod:`gcodemag.stream.safety`'s job.

The streamer installs no signal handlers and never reads the terminal: the ``gcodemag stream``
command maps Ctrl-C, signals and keys to these requests (:mod:`gcodemag.cli.terminal`), and a
notebook calls them itself (a Ctrl-C there raises KeyboardInterrupt, which stops the job safely).
"""

from __future__ import annotations

import queue
import time
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from typing import IO

from gcodemag.errors import GcodemagError, StreamError
from gcodemag.coil import DEFAULT_COIL_COMMANDS, CoilTracker
from gcodemag.stream.config import DEFAULT_CANCEL_SCRIPT, StreamConfig
from gcodemag.stream.connection import Connection
from gcodemag.stream.events import Events
from gcodemag.stream.link import Ack, Outgoing, ProtocolFault
from gcodemag.stream.pausing import Pausing
from gcodemag.stream.progress import Progress
from gcodemag.stream.protocol import LinkProtocol
from gcodemag.stream.responses import Busy, Info
from gcodemag.stream.safety import Abort, SafetySequence, mode_for
from gcodemag.stream.source import SourceLine, iter_commands
from gcodemag.stream.status import JobStatus, Sent, StreamResult
from gcodemag.stream.transport import LinkLost, SerialTransport, WireLog

__all__ = ["Streamer", "stream"]


class Streamer(Events, Connection, Pausing, SafetySequence):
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
        self._coil = CoilTracker(coil_commands, coil_variables)
        self.cancel_script = tuple(line for line in cancel_script if line.strip())
        self._time_remaining_s = time_remaining_s
        self.total_bytes = total_bytes
        self._on_progress = on_progress
        self._on_message = on_message
        self._wire = WireLog(wire_log)
        self._events: queue.SimpleQueue = queue.SimpleQueue()
        self._proto = LinkProtocol(config.protocol)
        self._link = SerialTransport(config.port, config.baud, config.dtr, config.write_timeout_s, self._events)
        self._t0 = time.monotonic()
        self._state = "connecting"
        self._paused = False
        self._pause_requested = False
        self._pause_deferred = 0
        self._coil_at_pause = "off"
        self._duty_at_pause = 0.0
        self._hurry = False
        self._status = JobStatus()
        self._last_progress_s = 0.0
        self._source_done = False
        self._ran = False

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
        self._wire.restart(self._t0)
        source = iter_commands(lines)
        aborted: str | None = None
        confirmed: bool | None = None
        try:
            self._log("#", f"gcodemag stream to {self.config.port} ({self.config.protocol.dialect}, "
                      f"{self.config.baud} baud)")
            try:
                self._connect()
            except Abort as stop:
                # nothing was sent yet: there is nothing to make safe
                aborted = stop.reason
                self._status.cancelled = stop.kind == "cancel"
                self._message(f"stopped before the job started: {stop.reason}")
                return self._result(aborted, None)
            self._state = "streaming"
            try:
                self._stream(source)
            except Abort as stop:
                aborted = stop.reason
                self._status.cancelled = stop.kind == "cancel"
                confirmed = self._make_safe(stop)
            except KeyboardInterrupt:
                aborted = "interrupted (KeyboardInterrupt)"
                self._status.cancelled = True
                confirmed = self._make_safe(Abort(aborted, "inband", "cancel"))
            except Exception as err:
                # a bug or a failing callback must still leave the coil off before it propagates
                self._make_safe(Abort(f"internal error: {err!r}", "inband"))
                raise
            return self._result(aborted, confirmed)
        finally:
            self._link.close()
            self._wire.flush()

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
                    raise Abort(f"input error: {err}", "inband", "input") from None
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
                    proto.submit("M105", Sent("final", self._coil.state), kind="poll", oob=True)
                    continue
                self._state = "done"
                self._progress(force=True)
                self._message(f"done: {self._status.lines_acked} lines acknowledged")
                return
            self._wait(proto.deadline_s())

    def _submit_file_line(self, src: SourceLine) -> None:
        self._coil.feed(src.command)
        try:
            self._proto.submit(src.command, Sent("file", self._coil.state, src))
        except StreamError as err:
            raise Abort(f"line {src.index + 1}: {err.message}", "inband", "input") from None
        self._status.sent(self._now())

    def _submit_coil(self, state: str, role: str, duty_r: float = 1.0) -> None:
        """The profile's lines for ``state`` at ``duty_r``, out of band: they go ahead of the window."""
        for line in self._coil.commands_for(state, duty_r):
            self._coil.feed(line)
            self._proto.submit(line, Sent(role, self._coil.state), kind="safety", oob=True)

    def _receive(self, text: str, at_s: float) -> None:
        self._log("<", text, at_s)
        try:
            got = self._proto.receive(text, at_s)
        except ProtocolFault as fault:
            raise Abort(fault.message, mode_for(fault), fault.kind) from None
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
        if not isinstance(tag, Sent):
            return
        self._status.acked(tag)

    def _flush_due(self) -> None:
        deadline = self._proto.deadline_s()
        if deadline is not None and self._now() >= deadline:
            # lines may have arrived while this thread was busy: read them before calling a timeout
            self._drain_events()
        try:
            outs = self._proto.due(self._now())
        except ProtocolFault as fault:
            raise Abort(fault.message, mode_for(fault), fault.kind) from None
        for out in outs:
            self._write(out)

    def _write(self, out: Outgoing) -> None:
        try:
            self._link.write(out.data)
        except LinkLost as err:
            raise Abort(err.message, "reconnect", "disconnect") from None
        self._log(">", out.text)
        if self._state == "stopping" and out.command == self._coil.commands_for("off")[-1]:
            self._status.coil_off_written = True

    # -- progress, messages, log ------------------------------------------------------------------

    def _now(self) -> float:
        return time.monotonic()

    def _message(self, text: str) -> None:
        self._log("#", text)
        if self._on_message is not None:
            self._on_message(text)

    def _log(self, arrow: str, text: str, at_s: float | None = None) -> None:
        self._wire.write(arrow, text, at_s)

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
        return self._status.progress(self._state, now, now - self._t0, self.total_bytes, self._time_remaining_s,
                                     self._proto)

    def _result(self, aborted: str | None, confirmed: bool | None) -> StreamResult:
        return self._status.result(aborted, confirmed, self._coil.state, self._now() - self._t0, self._proto)


def stream(lines: Iterable[str], config: StreamConfig, **options) -> StreamResult:
    """Stream ``lines`` with a new :class:`Streamer`; ``options`` are its keyword arguments."""
    return Streamer(config, **options).run(lines)
