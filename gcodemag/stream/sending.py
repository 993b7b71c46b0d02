"""Sending: numbering submitted lines, the send window, and (re)transmitting them.

A submitted line gets the next number and goes into the history; :meth:`Sending.due` transmits
what the window allows, out-of-band lines (safety, polls) ahead of it, and lines a resend rewound
to go out again. Unnumbered (Klipper) lines keep their number internally as an id in send order;
after a reset the link sends everything raw (unnumbered, untracked in the history).

:class:`Sending` is the part of :class:`gcodemag.stream.protocol.LinkProtocol` that does this; it
works on the link's history, send pointer, window and in-flight transmissions, which the state
machine owns.
"""

from __future__ import annotations

from gcodemag.gcode.lexer import command_word
from gcodemag.stream.link import Entry, Kind, Outgoing, Tx
from gcodemag.stream.wire import (
    HANDSHAKE_COMMAND,
    POLL_COMMAND,
    check_line_length,
    format_numbered,
    format_plain,
)

__all__ = ["Sending"]


class Sending:
    """Submitting and transmitting lines (a base class of the link state machine)."""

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
        entry = Entry(command, kind, tag, word in self.config.long_commands, word == POLL_COMMAND)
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
            out = self._handshake.due(now_s)
            if out and out[0].command == HANDSHAKE_COMMAND:
                self._inflight.clear()  # a new attempt
            return out
        if self.state == "raw":
            while self._raw_queue:
                entry = self._raw_queue.popleft()
                self._note_transmit(now_s)
                self._inflight.append(Tx(None, entry, self._epoch, now_s))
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
        self._inflight.append(Tx(n, entry, self._epoch, now_s))
        return Outgoing(format_numbered(n, entry.command) if self.numbered else format_plain(entry.command),
                        n if self.numbered else None, entry.command, entry.kind, again)

    def _note_transmit(self, now_s: float) -> None:
        if not self._inflight:
            self._last_activity_s = now_s  # the ack clock starts with the first line in flight

    def raw(self, command: str) -> Outgoing:
        """An unnumbered line written immediately and not tracked (M112, last-resort coil off)."""
        return Outgoing(format_plain(command.strip()), None, command.strip(), "raw")
