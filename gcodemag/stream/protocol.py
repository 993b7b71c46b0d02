"""The Marlin host protocol (and Klipper's virtual-serial dialect) without any I/O.

The link state machine, a pure function of the lines fed in and the times passed in: the send window,
the resend history and the ack timeout. Lines are framed by :mod:`gcodemag.stream.wire` and the
firmware's answers parsed by :mod:`gcodemag.stream.responses`; :class:`LinkProtocol` decides what
they mean. The transport (:mod:`gcodemag.stream.transport`) only moves bytes, and the streamer
(:mod:`gcodemag.stream.streamer`) calls this.

Firmware facts this relies on (Marlin 2.x ``GCodeQueue``):

* a line is checked only if it starts with ``N``; ``M110`` is exempt from the sequence check and its own
  ``N`` parameter becomes the last line number;
* after a checksum or line-number error Marlin empties its receive buffer and asks for
  ``Resend: last+1``; lines that were still on the wire then fail with line-number errors of their own;
* ``ok`` is sent once a command is taken from the command buffer, in order; with ``ADVANCED_OK`` it reads
  ``ok N<line> P<planner free> B<buffer free>`` where B does not yet count the command being acked free;
* ``M105`` answers with ``ok T:...`` itself, which the protocol uses as a barrier: when it arrives, every
  line sent before the ``M105`` has been processed.

Units: times are seconds from any monotonic clock (``_s``), sizes are bytes.
"""

from __future__ import annotations

import re
from collections import deque
from dataclasses import dataclass
from typing import Literal

from gcodemag.errors import StreamError
from gcodemag.gcode.lexer import command_word
from gcodemag.stream.responses import (
    Busy,
    CommError,
    HeaterReading,
    Idle,
    KlipperError,
    Ok,
    PrinterError,
    Resend,
    Response,
    Start,
    TemperatureReport,
    parse_response,
)
from gcodemag.stream.wire import (
    HANDSHAKE_COMMAND,
    POLL_COMMAND,
    check_line_length,
    command_text,
    format_numbered,
    format_plain,
)

__all__ = ["DEFAULT_LONG_COMMANDS", "Dialect", "ProtocolFault", "ProtocolConfig", "Outgoing", "Ack",
           "Received", "LinkProtocol"]

#: Commands that may legitimately keep the firmware from answering for minutes (homing, probing, waits
#: for heaters, dwell, planner drain, filament change, user prompts, PID tuning, bed tramming...).
DEFAULT_LONG_COMMANDS = frozenset({
    "G4", "G28", "G29", "G33", "G34", "G35", "G76", "G425",
    "M0", "M1", "M48", "M109", "M116", "M190", "M191", "M226", "M303", "M400", "M600", "M701", "M702",
    "M1002",
})

Dialect = Literal["marlin", "klipper"]


class ProtocolFault(StreamError):
    """A condition that ends the job; the streamer then makes the printer safe.

    ``kind`` is one of ``"reset"``, ``"resend_loop"``, ``"timeout"``, ``"printer_error"``,
    ``"protocol"``, ``"handshake"``.
    """

    def __init__(self, kind: str, message: str) -> None:
        super().__init__(message)
        self.kind = kind


@dataclass(frozen=True, slots=True)
class ProtocolConfig:
    """Protocol settings (all plain values; the profile supplies most of them).

    Parameters
    ----------
    dialect : {"marlin", "klipper"}
        Marlin numbers and checksums every line and resends on request; Klipper's virtual serial acks
        every line with ``ok`` and ignores numbers, so lines go out bare.
    window : int
        Lines allowed unacknowledged when the firmware gives no ``B`` field (1 = ping-pong).
    use_advanced_ok : bool
        Size the window from ADVANCED_OK's ``B`` field when the firmware reports it.
    command_buffer : int
        The firmware's command buffer (Marlin BUFSIZE); ``window`` may not exceed it.
    max_line_bytes : int
        Marlin MAX_CMD_SIZE: a formatted line must be shorter than this.
    long_commands : frozenset of str
        Command words that may keep the firmware from answering for minutes (homing, heating, dwell,
        planner drain, user prompts): while one is in flight the ack timeout does not apply; the wait
        follows the firmware's busy keepalive instead (see ``keepalive_s``).
    ack_timeout_s : float
        Silence (no ``ok``, resend or busy keepalive) after which the link is polled with ``M105``.
    keepalive_s : float
        The firmware's busy keepalive interval: Marlin sends ``echo:busy: processing`` (or ``paused
        for user``/``for input``) this often while a command blocks (``M113 S<s>``; Marlin's default
        ``DEFAULT_KEEPALIVE_INTERVAL`` is 2 s). An ``M113 S<s>`` sent through the link updates it.
        0: the firmware sends none.
    keepalive_margin_s : float
        Slack on top of ``keepalive_s``: with a long command in flight, silence longer than
        ``keepalive_s + keepalive_margin_s`` means its ``ok`` was lost (or the printer died), and
        the link is polled with ``M105`` and recovered like any other line.
    long_command_timeout_s : float
        The upper bound for a firmware that has sent no busy keepalive on this link (or when
        ``keepalive_s`` is 0): a long command is polled once at ``keepalive_s + keepalive_margin_s``
        (an idle printer answers at once when only the ``ok`` was lost); if that poll is not answered
        either, the next polls come this far apart, and ``max_timeouts`` of them end the job.
    max_timeouts : int
        Consecutive polls without any ack or keepalive before the printer is declared unresponsive.
    resend_limit : int
        Requests for the same line within ``resend_window_s`` that make a resend loop.
    resend_window_s : float
        See ``resend_limit``.
    resend_settle_s : float
        After a resend request is ignored as an echo of lines already in flight, how long to wait for
        the line's ``ok`` before polling.
    ok_after_resend : bool or None
        Whether the firmware sends ``ok`` after ``Resend:`` (Marlin 1.1 does, 2.x does not). None (or
        True) takes the next bare ``ok`` after a resend request for that one; a numbered ``M105``
        after each resend corrects the count when the guess was wrong. Only matters without
        ADVANCED_OK.
    handshake_timeout_s : float
        Wait for the ``ok`` to ``M110 N0`` before sending it again.
    handshake_attempts : int
        ``M110 N0`` attempts before giving up.
    history_margin : int
        Acknowledged lines kept for resends beyond the window.
    """

    dialect: Dialect = "marlin"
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
    history_margin: int = 64

    def __post_init__(self) -> None:
        # command words are compared upper-case (command_word names them so)
        object.__setattr__(self, "long_commands", frozenset(c.upper() for c in self.long_commands))
        if self.dialect not in ("marlin", "klipper"):
            raise StreamError(f"unknown dialect {self.dialect!r} (expected 'marlin' or 'klipper')")
        if self.command_buffer < 1:
            raise StreamError(f"command_buffer must be at least 1, not {self.command_buffer}")
        if not 1 <= self.window <= self.command_buffer:
            raise StreamError(
                f"window must be between 1 and the command buffer ({self.command_buffer}), "
                f"not {self.window}")
        if self.max_line_bytes < 8:
            raise StreamError(f"max_line_bytes must be at least 8, not {self.max_line_bytes}")
        if self.keepalive_s < 0 or self.keepalive_margin_s < 0:
            raise StreamError("keepalive_s and keepalive_margin_s must not be negative")
        for name in ("ack_timeout_s", "resend_window_s", "handshake_timeout_s", "long_command_timeout_s"):
            if getattr(self, name) <= 0:
                raise StreamError(f"{name} must be positive, not {getattr(self, name)}")
        if self.resend_settle_s < 0:
            raise StreamError(f"resend_settle_s must not be negative, not {self.resend_settle_s}")
        if self.resend_limit < 1 or self.max_timeouts < 1 or self.handshake_attempts < 1:
            raise StreamError("resend_limit, max_timeouts and handshake_attempts must be at least 1")


Kind = Literal["line", "poll", "handshake", "safety", "resync", "raw"]


@dataclass(frozen=True, slots=True)
class Outgoing:
    """Bytes to write now. ``n`` is None for unnumbered lines; ``retransmission`` for resends."""

    data: bytes
    n: int | None
    command: str
    kind: Kind
    retransmission: bool = False

    @property
    def text(self) -> str:
        return self.data.decode(errors="replace").rstrip("\n")


@dataclass(frozen=True, slots=True)
class Ack:
    """A line the firmware has taken: its number (None if unnumbered), command, kind and tag."""

    n: int | None
    command: str
    kind: Kind
    tag: object


@dataclass(frozen=True, slots=True)
class Received:
    """What one received line did: the parsed response and the lines it acknowledged."""

    response: Response
    acked: tuple[Ack, ...] = ()
    note: str | None = None


@dataclass(frozen=True, slots=True)
class _Entry:
    command: str
    kind: Kind
    tag: object
    is_long: bool
    is_m105: bool


@dataclass(frozen=True, slots=True)
class _Tx:
    n: int | None
    entry: _Entry
    epoch: int
    sent_s: float


class LinkProtocol:
    """Host side of the link: what to send, when, and what each response means.

    Usage: :meth:`begin` (handshake), then repeatedly :meth:`submit` new commands while
    :meth:`ready_for_new`, write everything :meth:`due` returns, and feed every received line to
    :meth:`receive`. Wait no longer than :meth:`deadline_s`. Fatal conditions raise
    :class:`ProtocolFault`.

    Parameters
    ----------
    config : ProtocolConfig
    """

    def __init__(self, config: ProtocolConfig) -> None:
        self.config = config
        self.numbered = config.dialect == "marlin"
        self.state: Literal["new", "handshake", "ready", "raw"] = "new"
        self.advanced_ok = False
        self.capacity: int | None = None  # learned from B: BUFSIZE as the firmware reports it
        self.aborting = False
        # history[n]: what line n says (pruned below the acknowledged lines); send_ptr: next to transmit
        self._history: dict[int, _Entry] = {}
        self._next_n = 1
        self._send_ptr = 1
        self._high_water = 1  # first number never transmitted
        self._force_until = 0  # entries up to here ignore the window (safety lines, a fresh poll)
        self._safety_ns: set[int] = set()  # out-of-band lines: they keep jumping the window after a rewind
        self._hold_from: int | None = None  # resync: entries from here wait for the barrier
        self._resync_n: int | None = None  # the M110 line of a resync
        self._last_resend: int | None = None
        self._floor = 1  # lowest number a resend may go back to
        self._inflight: deque[_Tx] = deque()
        self._epoch = 0
        self._rewind_n: int | None = None
        self._stale = 0
        self._settle_at_s: float | None = None
        self._resend_log: deque[tuple[int, float]] = deque()
        self._pending_error: CommError | None = None
        self._after_resend = False  # a resend request came and its ok (if any) has not been seen
        self._barrier_after_resend = False
        self._m105_has_temps = False
        self._acked_n = 0
        self._last_activity_s = 0.0
        self._timeouts_in_row = 0
        self._handshake_sent_s = 0.0
        self._handshake_rx_s = 0.0
        self._handshake_tries = 0
        self._handshake_failed = False
        self._handshake_b: int | None = None
        self._handshake_barrier = False  # the M110 was taken; its M105 barrier is out
        self._barrier_due = False
        self._raw_queue: deque[_Entry] = deque()
        # counters
        self.resend_requests = 0
        self.retransmissions = 0
        self.suppressed_resends = 0
        self.timeouts = 0
        self.polls = 0
        self.last_temperatures: tuple[HeaterReading, ...] = ()
        self.last_busy: str | None = None
        self.busy_seen = False  # the firmware has sent a busy keepalive on this link: it has the feature
        self._keepalive_s = config.keepalive_s  # follows M113 S<s> sent through the link

    # -- state -------------------------------------------------------------------------------------

    @property
    def window(self) -> int:
        """Lines allowed in flight now."""
        if self.state == "handshake":
            return 1
        if self.advanced_ok and self.config.use_advanced_ok and self.capacity:
            return self.capacity
        return self.config.window

    @property
    def in_flight(self) -> int:
        """Transmissions awaiting their ``ok``."""
        return len(self._inflight)

    @property
    def acked_n(self) -> int:
        """Highest line number known taken by the firmware."""
        return self._acked_n

    @property
    def idle(self) -> bool:
        """Nothing in flight and nothing waiting to be (re)transmitted."""
        return not self._inflight and self._send_ptr >= self._next_n and not self._raw_queue

    @property
    def recovering(self) -> bool:
        """A resend is being worked off (or a resync barrier is pending)."""
        return self._send_ptr < self._high_water or self._hold_from is not None

    def ready_for_new(self) -> bool:
        """True when a new file line may be submitted (handshake done, window open, no resend)."""
        if self.state not in ("ready", "raw") or self.aborting:
            return False
        if self._raw_queue or self._hold_from is not None or self._send_ptr < self._high_water:
            return False  # resends go first
        queued = self._next_n - self._send_ptr
        return len(self._inflight) + queued < self.window

    # -- handshake ---------------------------------------------------------------------------------

    def begin(self, now_s: float) -> list[Outgoing]:
        """Start the handshake: ``N0 M110 N0`` (Marlin) or ``M110 N0`` (Klipper), then ``M105``.

        The M110 goes alone, so that an ADVANCED_OK answer's ``B`` counts nothing else. Its ``ok`` is
        followed by ``N1 M105``, and the handshake ends on that ``ok T:``: line 1 can only be taken
        after the M110, and its answer proves the M110 has run, so no file line can be read before
        Marlin sets the line number a second time (it does so when it executes M110). An attempt
        that draws an error is repeated once the link has gone quiet, so late answers to it (the
        ``ok`` some firmware sends after a resend request) cannot finish the next one.
        """
        self.state = "handshake"
        self._handshake_tries = 0
        return self._handshake_tx(now_s)

    def _handshake_tx(self, now_s: float) -> list[Outgoing]:
        self._handshake_tries += 1
        self._handshake_sent_s = now_s
        self._handshake_failed = False
        self._handshake_b = None
        self._handshake_barrier = False
        self._barrier_due = False
        self._inflight.clear()
        data = format_numbered(0, HANDSHAKE_COMMAND) if self.numbered else format_plain(HANDSHAKE_COMMAND)
        return [Outgoing(data, 0 if self.numbered else None, HANDSHAKE_COMMAND, "handshake",
                         self._handshake_tries > 1)]

    def _handshake_receive(self, response: Response, now_s: float) -> Received:
        self._handshake_rx_s = now_s
        if isinstance(response, (Resend, CommError, Start)):
            self._handshake_failed = True
            return Received(response, note="handshake attempt failed; retrying when the link is quiet")
        if isinstance(response, (PrinterError, KlipperError)):
            raise ProtocolFault("handshake", f"the printer reported an error: {response.text}")
        if not isinstance(response, Ok) or self._handshake_failed:
            return Received(response)
        if response.temperatures and self._handshake_barrier:
            self.state = "ready"
            self._inflight.clear()
            if self.numbered:
                # line 1 was the barrier: it stays in the history in case Marlin asks for it again
                self._history[1] = _Entry(POLL_COMMAND, "poll", None, False, True)
                self._next_n = self._send_ptr = self._high_water = 2
                self._acked_n = 1
                if self._handshake_b is not None:
                    self.advanced_ok = True
                    self.capacity = self._handshake_b + 1
            self._last_activity_s = now_s
            return Received(response, note="handshake complete")
        if not self._handshake_barrier:
            if self.numbered and response.line is not None and response.buffer_free is not None:
                self._handshake_b = response.buffer_free
            self._handshake_barrier = True
            self._handshake_sent_s = now_s
            self._barrier_due = True
            return Received(response, note="M110 taken")
        return Received(response)

    def _handshake_due(self, now_s: float) -> list[Outgoing]:
        if self._barrier_due:
            self._barrier_due = False
            if self.numbered:
                return [Outgoing(format_numbered(1, POLL_COMMAND), 1, POLL_COMMAND, "handshake")]
            return [Outgoing(format_plain(POLL_COMMAND), None, POLL_COMMAND, "handshake")]
        # compared as sums, exactly as deadline_s computes them, so a wake-up at the deadline acts
        quiet = self._handshake_failed and now_s >= self._handshake_rx_s + self._handshake_quiet_s
        if not quiet and now_s < self._handshake_sent_s + self.config.handshake_timeout_s:
            return []
        if self._handshake_tries >= self.config.handshake_attempts:
            raise ProtocolFault("handshake", f"no answer to {HANDSHAKE_COMMAND} after "
                                f"{self._handshake_tries} attempts")
        return self._handshake_tx(now_s)

    @property
    def _handshake_quiet_s(self) -> float:
        return min(0.2, self.config.handshake_timeout_s / 4)

    # -- sending -----------------------------------------------------------------------------------

    def submit(self, command: str, tag: object = None, *, kind: Kind = "line", oob: bool = False) -> int:
        """Queue a command for transmission and return its line number (an id when unnumbered).

        ``oob`` (out of band) lets it, and everything queued before it, ignore the window: safety
        lines must go out even when the firmware's buffer is full.

        Raises
        ------
        StreamError
            If the formatted line exceeds ``max_line_bytes``.
        """
        command = command.strip()
        word = command_word(command)
        entry = _Entry(command, kind, tag, word in self.config.long_commands, word == POLL_COMMAND)
        if word == "M113":
            self._follow_m113(command)
        if self.state == "raw":
            check_line_length(format_plain(command), self.config.max_line_bytes, command)
            self._raw_queue.append(entry)
            return -1
        n = self._next_n
        wire = format_numbered(n, command) if self.numbered else format_plain(command)
        check_line_length(wire, self.config.max_line_bytes, command)
        self._history[n] = entry
        self._next_n = n + 1
        if oob:
            self._force_until = n
            if kind != "poll":
                self._safety_ns.add(n)
        return n

    def due(self, now_s: float) -> list[Outgoing]:
        """Everything to write now: handshake retries, polls on timeout, (re)transmissions.

        Raises
        ------
        ProtocolFault
            On a handshake that never completes or a printer that stopped answering.
        """
        out: list[Outgoing] = []
        if self.state == "handshake":
            return self._handshake_due(now_s)
        if self.state == "raw":
            while self._raw_queue:
                entry = self._raw_queue.popleft()
                self._note_transmit(now_s)
                self._inflight.append(_Tx(None, entry, self._epoch, now_s))
                out.append(Outgoing(format_plain(entry.command), None, entry.command, "raw"))
            return out
        deadline = self.deadline_s()
        if deadline is not None and now_s >= deadline:
            self._on_timeout(now_s)
        for _ in range(2):
            if self._barrier_after_resend and self._send_ptr >= self._next_n:
                # plain oks carry no line number: after a resend a numbered M105 settles the count
                self._barrier_after_resend = False
                self.submit(POLL_COMMAND, None, kind="poll", oob=True)
            while self._send_ptr < self._next_n:
                n = self._send_ptr
                if self._hold_from is not None and n >= self._hold_from:
                    break
                if n > self._force_until and len(self._inflight) >= self.window:
                    break
                out.append(self._transmit(n, now_s))
        return out

    def _transmit(self, n: int, now_s: float) -> Outgoing:
        entry = self._history[n]
        again = n < self._high_water
        if again:
            self.retransmissions += 1
        self._high_water = max(self._high_water, n + 1)
        self._send_ptr = n + 1
        self._note_transmit(now_s)
        # unnumbered (Klipper) lines still carry n internally, as an id in send order
        self._inflight.append(_Tx(n, entry, self._epoch, now_s))
        return Outgoing(format_numbered(n, entry.command) if self.numbered else format_plain(entry.command),
                        n if self.numbered else None, entry.command, entry.kind, again)

    def _follow_m113(self, command: str) -> None:
        # Marlin gcode/host/M113.cpp: S<seconds> sets host_keepalive_interval, capped at 60; S0 disables
        m = re.search(r"\bS\s*(\d+)", command_text(command).upper())
        if m:
            self._keepalive_s = float(min(int(m.group(1)), 60))

    def _note_transmit(self, now_s: float) -> None:
        if not self._inflight:
            self._last_activity_s = now_s  # the ack clock starts with the first line in flight

    def raw(self, command: str) -> Outgoing:
        """An unnumbered line written immediately and not tracked (M112, last-resort coil off)."""
        return Outgoing(format_plain(command.strip()), None, command.strip(), "raw")

    # -- timeouts ----------------------------------------------------------------------------------

    def deadline_s(self) -> float | None:
        """When :meth:`due` must be called next even if nothing arrives (None: no deadline)."""
        if self.state == "handshake":
            if self._barrier_due:
                return self._handshake_rx_s
            retry = self._handshake_sent_s + self.config.handshake_timeout_s
            if self._handshake_failed:
                retry = min(retry, self._handshake_rx_s + self._handshake_quiet_s)
            return retry
        if self.state != "ready" or not self._inflight:
            return self._settle_at_s
        deadline = self._ack_deadline()
        if self._settle_at_s is not None:
            deadline = self._settle_at_s if deadline is None else min(deadline, self._settle_at_s)
        return deadline

    def _on_timeout(self, now_s: float) -> None:
        settle = self._settle_at_s is not None and now_s >= self._settle_at_s
        ack_limit = self._ack_deadline()
        self._settle_at_s = None
        if ack_limit is not None and now_s >= ack_limit:
            self.timeouts += 1
            self._timeouts_in_row += 1
            if self._timeouts_in_row > self.config.max_timeouts:
                raise ProtocolFault("timeout", f"the printer stopped answering: {self._timeouts_in_row - 1} "
                                    f"polls with {POLL_COMMAND} went unanswered")
        elif not settle:
            return
        if self._hold_from is not None:
            self._rewind(self._floor, stale=0)
            self._last_activity_s = now_s
            return
        if self._send_ptr < self._next_n:
            # resends are waiting for the window: the first of them, pushed past the window, probes
            # as well as an M105 would (taken or refused, the answer is definite) and floods nothing
            self._stale = 0
            self._force_until = max(self._force_until, self._send_ptr)
            self._last_activity_s = now_s
            return
        self._append_poll(now_s)

    def _ack_deadline(self) -> float | None:
        if not self._inflight:
            return None
        return self._last_activity_s + self._ack_limit_s()

    def _ack_limit_s(self) -> float:
        """How long the link may stay silent before it is polled.

        A long command follows the firmware's busy keepalive. Marlin (gcode/gcode.cpp,
        ``GcodeSuite::host_keepalive``) prints ``busy: processing`` / ``paused for user`` /
        ``paused for input`` every ``host_keepalive_interval`` seconds while ``busy_state`` is not
        ``NOT_BUSY``, i.e. while a command handler blocks (``planner.synchronize()`` for M400, homing,
        heater waits, dwell); the interval is set by M113 (gcode/host/M113.cpp, at most 60 s). So
        while busy lines keep coming the wait goes on (each one moves ``_last_activity_s``); once
        none has come for an interval plus a margin, the command has ended and its ``ok`` was lost,
        or the printer is gone: poll. A firmware that never sent a busy line may simply not have the
        feature (HOST_KEEPALIVE_FEATURE off, Klipper): it is polled once at the same point (an idle
        printer answers at once), then only every ``long_command_timeout_s``.
        """
        if not any(tx.entry.is_long for tx in self._inflight):
            return self.config.ack_timeout_s
        keepalive = self._keepalive_s
        if keepalive > 0 and (self.busy_seen or self._timeouts_in_row == 0):
            return keepalive + self.config.keepalive_margin_s
        return self.config.long_command_timeout_s

    def _append_poll(self, now_s: float) -> None:
        # A numbered M105 is a probe: accepted, its "ok T:" proves every earlier line was taken;
        # rejected, the error says exactly which line the firmware wants. It is never a duplicate.
        self.polls += 1
        self._stale = 0  # anything still on the wire arrives before the poll does
        self.submit(POLL_COMMAND, None, kind="poll", oob=True)
        self._last_activity_s = now_s

    # -- receiving ---------------------------------------------------------------------------------

    def receive(self, text: str, now_s: float) -> Received:
        """Feed one line received from the firmware.

        Raises
        ------
        ProtocolFault
            On a printer reset, a printer error, a resend loop or a request for a line never sent.
        """
        response = parse_response(text)
        if self.state == "handshake":
            return self._handshake_receive(response, now_s)
        after_resend, self._after_resend = self._after_resend, False
        if isinstance(response, Ok):
            if response.line is not None or response.temperatures:
                self._after_resend = after_resend  # not a bare ok: the resend's own may still come
                return self._on_ok(response, now_s, False)
            return self._on_ok(response, now_s, after_resend)
        if after_resend and not isinstance(response, Resend):
            self._after_resend = True  # keep waiting for the next bare ok
        if isinstance(response, Resend):
            return self._on_resend(response, now_s)
        if isinstance(response, CommError):
            self._pending_error = response
            return Received(response)
        if isinstance(response, Busy):
            self.last_busy = response.reason
            self.busy_seen = True
            self._last_activity_s = now_s
            self._timeouts_in_row = 0
            return Received(response)
        if isinstance(response, TemperatureReport):
            self.last_temperatures = response.temperatures
            return Received(response)
        if isinstance(response, Start):
            if self.state == "ready":
                raise ProtocolFault("reset", "the printer reset (it printed 'start') in the middle of the job")
            return Received(response)
        if isinstance(response, PrinterError):
            if self.state == "ready":
                raise ProtocolFault("printer_error", f"the printer reported an error: {response.text}")
            return Received(response)
        if isinstance(response, KlipperError):
            if self.state == "ready":
                raise ProtocolFault("printer_error", f"Klipper reported an error: !! {response.text}")
            return Received(response)
        if isinstance(response, Idle) and self._inflight and self.state == "ready":
            # the firmware says its buffer is empty while we wait for an ok: poll now
            self._settle_at_s = now_s
            return Received(response, note="printer idle while lines are in flight")
        return Received(response)

    def _on_ok(self, ok: Ok, now_s: float, after_resend: bool) -> Received:
        if ok.temperatures:
            self.last_temperatures = ok.temperatures
        if self.state == "new":
            return Received(ok)
        if self.state == "raw":
            return Received(ok, self._pop_head(now_s))
        if self.advanced_ok and ok.buffer_free is not None:
            self.capacity = max(self.capacity or 1, ok.buffer_free + 1)
        if ok.temperatures and any(tx.entry.is_m105 for tx in self._inflight):
            self._m105_has_temps = True
            return Received(ok, self._pop_through_m105(now_s))
        if self.numbered and ok.line is not None and (self.advanced_ok or ok.line >= self._acked_n):
            return Received(ok, self._ack_through(ok.line, now_s))
        if self.numbered and self.advanced_ok:
            # with ADVANCED_OK every ok for a numbered line names it; a bare one answers a resend
            if self._inflight and self._inflight[0].n is None:
                return Received(ok, self._pop_head(now_s))
            return Received(ok, note="ok without a line number ignored")
        if self._resync_n is not None:
            return Received(ok, note="ok before the resync barrier ignored")
        if after_resend and self._swallow_resend_ok():
            return Received(ok, note="ok after the resend request")
        if self._inflight and self._inflight[0].entry.is_m105 and self._m105_has_temps:
            return Received(ok, note="extra ok ignored (M105 answers with temperatures)")
        return Received(ok, self._pop_head(now_s))

    def _swallow_resend_ok(self) -> bool:
        # Marlin 1.1 sends an ok after "Resend:", 2.x does not, and a host cannot tell the two apart
        # for certain. Without a setting the next bare ok is taken for the resend's own: if that was
        # wrong, one ok too few was counted, which only holds the window shut until the numbered
        # M105 that follows every resend in plain mode answers; counting one too many would let
        # more lines out than the firmware has room for.
        cfg = self.config.ok_after_resend
        return True if cfg is None else cfg

    def _pop_head(self, now_s: float) -> tuple[Ack, ...]:
        if not self._inflight:
            return ()
        tx = self._inflight.popleft()
        return self._acked([tx], now_s)

    def _pop_through_m105(self, now_s: float) -> tuple[Ack, ...]:
        popped = []
        while self._inflight:
            tx = self._inflight.popleft()
            popped.append(tx)
            if tx.entry.is_m105:
                break
        return self._acked(popped, now_s)

    def _ack_through(self, n: int, now_s: float) -> tuple[Ack, ...]:
        popped = [tx for tx in self._inflight if tx.n is not None and tx.n <= n]
        self._inflight = deque(tx for tx in self._inflight if tx.n is None or tx.n > n)
        return self._acked(popped, now_s, through=n)

    def _acked(self, txs: list[_Tx], now_s: float, through: int | None = None) -> tuple[Ack, ...]:
        acks: list[Ack] = []
        top = through
        for tx in txs:
            if tx.n is None:
                acks.append(Ack(None, tx.entry.command, tx.entry.kind, tx.entry.tag))
            elif top is None or tx.n > top:
                top = tx.n
        if top is not None and top > self._acked_n:
            # taking line n implies taking every line before it (the firmware keeps order)
            for n in range(self._acked_n + 1, top + 1):
                entry = self._history.get(n)
                if entry is not None:
                    acks.append(Ack(n, entry.command, entry.kind, entry.tag))
            self._acked_n = top
            self._prune()
        if txs or acks:
            self._last_activity_s = now_s
            self._timeouts_in_row = 0
        if self._hold_from is not None and self._acked_n >= self._hold_from - 1:
            self._hold_from = None
            self._resync_n = None
        if self._rewind_n is not None and self._acked_n >= self._rewind_n:
            self._settle_at_s = None
        if not self._inflight:
            self._settle_at_s = None
        return tuple(acks)

    def _prune(self) -> None:
        keep_from = self._acked_n - max(self.config.history_margin, 4 * self.window)
        for n in [k for k in self._history if k < keep_from]:
            del self._history[n]

    def _on_resend(self, resend: Resend, now_s: float) -> Received:
        error, self._pending_error = self._pending_error, None
        self.resend_requests += 1
        self._last_activity_s = now_s
        if self.state != "ready" or not self.numbered:
            return Received(resend, note="resend request ignored (unnumbered link)")
        # below the floor (after a resync) the firmware still counts in the old numbering, and the
        # M110 at the floor is taken whatever number it expects
        r = max(resend.line, self._floor)
        self._last_resend = r
        if r > self._high_water:
            raise ProtocolFault("protocol", f"the printer asked for line {resend.line}, but only lines up to "
                                f"{self._high_water - 1} were sent")
        if r not in self._history and r < self._next_n:
            raise ProtocolFault("protocol", f"the printer asked for line {resend.line}, which is no longer in "
                                "the resend history")
        if self.advanced_ok and r <= self._acked_n and any(
                self._history[k].kind not in ("poll", "resync") for k in range(r, self._acked_n + 1)
                if k in self._history):
            # sending taken commands again would run them twice. (Asking again for a poll or an M110
            # is harmless: executing an M110 late sets Marlin's number back by the lines read since.)
            raise ProtocolFault("protocol", f"the printer asked for line {resend.line} after acknowledging line "
                                f"{self._acked_n}; was it reset?")
        ahead = [tx for tx in self._inflight if tx.n is not None and tx.n >= r]
        if r >= self._send_ptr and not ahead:
            # it wants exactly the next line we would send: a duplicate or an echo was rejected
            self._send_ptr = max(self._send_ptr, r)
            self._after_resend = True
            self._want_barrier(r)
            return Received(resend, note=f"resend of line {r} needs no action")
        kind = error.kind if error is not None else "other"
        copy_in_flight = any(tx.n == r and tx.epoch == self._epoch for tx in self._inflight)
        if kind == "line_number" and r == self._rewind_n and self._stale > 0 and copy_in_flight:
            # a line that was already on the wire when we rewound: our fresh copy is behind it
            self._stale -= 1
            self.suppressed_resends += 1
            if self._settle_at_s is None:
                self._settle_at_s = now_s + self.config.resend_settle_s
            self._after_resend = True
            return Received(resend, note=f"resend of line {r} caused by a line already in flight; not repeated")
        self._check_loop(r, now_s)
        self._rewind(r, stale=max(0, len(ahead) - 1))
        self._after_resend = True
        self._want_barrier(r)
        return Received(resend, note=f"resending from line {r}")

    def _rewind(self, r: int, stale: int) -> None:
        if self._resync_n is not None and r <= self._resync_n:
            self._inflight.clear()  # the barrier goes again with the M110
        else:
            self._inflight = deque(tx for tx in self._inflight if tx.n is None or tx.n < r)
        self._stale = stale
        self._epoch += 1
        self._rewind_n = r
        self._send_ptr = r
        self._settle_at_s = None
        # resent polls wait their turn in the window like any line; only safety lines jump it
        self._force_until = max((k for k in self._safety_ns if k >= r), default=0)

    def _want_barrier(self, r: int) -> None:
        # plain oks carry no line number, so after a resend the count may be off by one either
        # way; a numbered M105 behind the resent lines settles it (one already there will do)
        if self.advanced_ok or self._resync_n is not None:
            return
        if any(self._history[k].kind == "poll" for k in range(r, self._next_n) if k in self._history):
            return
        self._barrier_after_resend = True

    def _check_loop(self, r: int, now_s: float) -> None:
        log = self._resend_log
        log.append((r, now_s))
        while log and log[0][1] < now_s - self.config.resend_window_s:
            log.popleft()
        count = sum(1 for n, _ in log if n == r)
        if count >= self.config.resend_limit:
            raise ProtocolFault("resend_loop", f"resend loop: line {r} was requested {count} times within "
                                f"{self.config.resend_window_s:g} s")

    # -- stopping ----------------------------------------------------------------------------------

    def begin_abort(self) -> None:
        """Stop taking file lines; safety lines follow with ``oob=True``."""
        self.aborting = True
        self._timeouts_in_row = 0  # the safety lines get their own round of polls

    def resync(self, now_s: float) -> None:
        """Leave a broken numbering behind (after a resend loop): ``N<j> M110 N<j>`` with a fresh j,
        then ``N<j+1> M105`` as a barrier; lines submitted afterwards wait for the barrier's answer.

        ``M110`` is exempt from Marlin's sequence check, so it is taken whatever line the firmware
        expects, and the numbered barrier can only be taken after it. Marlin sets the number once
        more when it *executes* the M110; lines held until the barrier has run cannot be counted
        twice by that: at worst the first of them is refused and sent again.
        """
        self.aborting = True
        j = self._next_n
        stale = sum(1 for tx in self._inflight if tx.n is not None)
        # the firmware never took the line it kept asking for, nor anything after it: those numbers
        # are abandoned, and must not count as acknowledged when the barrier answers
        abandon_from = self._last_resend if self._last_resend is not None else self._send_ptr
        for n in range(max(abandon_from, self._acked_n + 1), j):
            self._history.pop(n, None)
        self._inflight.clear()
        self._send_ptr = j
        self._floor = j
        self._resync_n = j
        self.submit(f"M110 N{j}", None, kind="resync", oob=True)
        self.submit(POLL_COMMAND, None, kind="resync", oob=True)
        self._hold_from = j + 2
        self._epoch += 1
        self._rewind_n = j
        self._stale = stale
        self._resend_log.clear()
        self._settle_at_s = None
        self._last_activity_s = now_s
        self._timeouts_in_row = 0

    def to_raw(self, now_s: float) -> None:
        """Send everything unnumbered from now on (after a reset the numbering is unknown)."""
        self.state = "raw"
        self.aborting = True
        self._inflight.clear()
        self._raw_queue.clear()
        self._send_ptr = self._next_n
        self._hold_from = None
        self._resync_n = None
        self._settle_at_s = None
        self._last_activity_s = now_s
