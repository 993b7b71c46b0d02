"""The records the host link's parts exchange: its settings, its fault, and what goes out and comes back.

Shared by the state machine (:mod:`gcodemag.stream.protocol`), its handshake
(:mod:`gcodemag.stream.handshake`) and resend recovery (:mod:`gcodemag.stream.resend`). No I/O.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from gcodemag.errors import StreamError
from gcodemag.stream.responses import Response

__all__ = ["DEFAULT_LONG_COMMANDS", "Dialect", "Kind", "ProtocolFault", "ProtocolConfig", "Outgoing", "Ack",
           "Received", "Entry", "Tx"]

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
class Entry:
    """A submitted line as the history keeps it (for the link modules, not callers)."""

    command: str
    kind: Kind
    tag: object
    is_long: bool
    is_m105: bool


@dataclass(frozen=True, slots=True)
class Tx:
    """One transmission of an entry, awaiting its ``ok`` (for the link modules, not callers)."""

    n: int | None
    entry: Entry
    epoch: int
    sent_s: float
