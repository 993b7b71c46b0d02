"""Resend recovery: what a Marlin ``Resend:`` request means, and leaving a broken numbering behind.

After a checksum or line-number error Marlin empties its receive buffer and asks for
``Resend: last+1``; lines that were still on the wire then fail with line-number errors of their
own, which must not each cause another rewind. The same line asked for ``resend_limit`` times within
``resend_window_s`` is a resend loop: the job ends, and the coil-off goes out after an ``M110``
resync (:meth:`ResendRecovery.resync`).

:class:`ResendRecovery` is the part of :class:`gcodemag.stream.protocol.LinkProtocol` that does this;
it works on the link's history, send pointer and in-flight transmissions (``_history``,
``_send_ptr``, ``_inflight``, ``_acked_n``...), which the state machine owns.
"""

from __future__ import annotations

from collections import deque

from gcodemag.stream.link import ProtocolFault, Received
from gcodemag.stream.responses import Resend
from gcodemag.stream.wire import POLL_COMMAND

__all__ = ["ResendRecovery"]


class ResendRecovery:
    """Resend requests, rewinds and resyncs (a base class of the link state machine)."""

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
