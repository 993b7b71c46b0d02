"""Ack timeouts: how long the link may stay silent, and what a silence means.

An ordinary line is polled with a numbered ``M105`` after ``ack_timeout_s`` without an ``ok``; a long
command (homing, heating, dwell, planner drain) follows the firmware's busy keepalive instead (see
:meth:`AckTimeouts._ack_limit_s`). ``max_timeouts`` unanswered polls in a row end the job.

:class:`AckTimeouts` is the part of :class:`gcodemag.stream.protocol.LinkProtocol` that does this;
it works on the link's in-flight transmissions and send pointer, which the state machine owns.
"""

from __future__ import annotations

import re

from gcodemag.stream.link import ProtocolFault
from gcodemag.stream.wire import POLL_COMMAND, command_text

__all__ = ["AckTimeouts"]


class AckTimeouts:
    """Timeouts and polls (a base class of the link state machine)."""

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

    def _follow_m113(self, command: str) -> None:
        # Marlin gcode/host/M113.cpp: S<seconds> sets host_keepalive_interval, capped at 60; S0 disables
        m = re.search(r"\bS\s*(\d+)", command_text(command).upper())
        if m:
            self._keepalive_s = float(min(int(m.group(1)), 60))

    def _append_poll(self, now_s: float) -> None:
        # A numbered M105 is a probe: accepted, its "ok T:" proves every earlier line was taken;
        # rejected, the error says exactly which line the firmware wants. It is never a duplicate.
        self.polls += 1
        self._stale = 0  # anything still on the wire arrives before the poll does
        self.submit(POLL_COMMAND, None, kind="poll", oob=True)
        self._last_activity_s = now_s
