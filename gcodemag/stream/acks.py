"""Acknowledgements: which lines an ``ok`` takes off the link.

Marlin sends one ``ok`` per command taken from its buffer, in order. With ADVANCED_OK it names the
line (``ok N12 P15 B3``), and taking line n implies taking every line before it; a plain ``ok`` is
only counted, and after a resend request it may or may not belong to the request (Marlin 1.1 sends
one, 2.x does not). ``M105`` answers ``ok T:...`` itself, so its answer is a barrier: every line sent
before it has been taken.

:class:`Acknowledgements` is the part of :class:`gcodemag.stream.protocol.LinkProtocol` that does
this; it works on the link's in-flight transmissions, history and counters, which the state machine
owns.
"""

from __future__ import annotations

from collections import deque

from gcodemag.stream.link import Ack, Received, Tx
from gcodemag.stream.responses import Ok

__all__ = ["Acknowledgements"]


class Acknowledgements:
    """``ok`` handling (a base class of the link state machine)."""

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

    def _acked(self, txs: list[Tx], now_s: float, through: int | None = None) -> tuple[Ack, ...]:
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
