"""The link's handshake: ``M110 N0`` alone, then a numbered ``M105`` barrier.

The M110 goes alone, so that an ADVANCED_OK answer's ``B`` counts nothing else. Its ``ok`` is
followed by ``N1 M105``, and the handshake ends on that ``ok T:``: line 1 can only be taken after the
M110, and its answer proves the M110 has run, so no file line can be read before Marlin sets the line
number a second time (it does so when it executes M110). An attempt that draws an error is repeated
once the link has gone quiet, so late answers to it (the ``ok`` some firmware sends after a resend
request) cannot finish the next one.

:class:`Handshake` keeps only its own state; :class:`gcodemag.stream.protocol.LinkProtocol` drives
it and takes over (line 2 next, ADVANCED_OK's buffer size) once it is complete.
"""

from __future__ import annotations

from gcodemag.stream.link import Outgoing, ProtocolConfig, ProtocolFault, Received
from gcodemag.stream.responses import CommError, KlipperError, Ok, PrinterError, Resend, Response, Start
from gcodemag.stream.wire import HANDSHAKE_COMMAND, POLL_COMMAND, format_numbered, format_plain

__all__ = ["Handshake"]


class Handshake:
    """One handshake, attempt by attempt.

    ``complete`` turns True on the barrier's ``ok T:``; ``buffer_free`` is then the ``B`` of the
    M110's ADVANCED_OK answer (None: the firmware reported none).
    """

    def __init__(self, config: ProtocolConfig, numbered: bool) -> None:
        self.config = config
        self.numbered = numbered
        self.complete = False
        self.buffer_free: int | None = None
        self.tries = 0
        self._sent_s = 0.0
        self._rx_s = 0.0
        self._failed = False
        self._barrier = False  # the M110 was taken; its M105 barrier is out
        self._barrier_due = False

    def begin(self, now_s: float) -> list[Outgoing]:
        """The first attempt's ``N0 M110 N0`` (Marlin) or ``M110 N0`` (Klipper)."""
        self.tries = 0
        return self._attempt(now_s)

    def _attempt(self, now_s: float) -> list[Outgoing]:
        self.tries += 1
        self._sent_s = now_s
        self._failed = False
        self.buffer_free = None
        self._barrier = False
        self._barrier_due = False
        data = format_numbered(0, HANDSHAKE_COMMAND) if self.numbered else format_plain(HANDSHAKE_COMMAND)
        return [Outgoing(data, 0 if self.numbered else None, HANDSHAKE_COMMAND, "handshake", self.tries > 1)]

    def receive(self, response: Response, now_s: float) -> Received:
        """Take one parsed answer. Raises :class:`ProtocolFault` when the printer reports an error."""
        self._rx_s = now_s
        if isinstance(response, (Resend, CommError, Start)):
            self._failed = True
            return Received(response, note="handshake attempt failed; retrying when the link is quiet")
        if isinstance(response, (PrinterError, KlipperError)):
            raise ProtocolFault("handshake", f"the printer reported an error: {response.text}")
        if not isinstance(response, Ok) or self._failed:
            return Received(response)
        if response.temperatures and self._barrier:
            self.complete = True
            return Received(response, note="handshake complete")
        if not self._barrier:
            if self.numbered and response.line is not None and response.buffer_free is not None:
                self.buffer_free = response.buffer_free
            self._barrier = True
            self._sent_s = now_s
            self._barrier_due = True
            return Received(response, note="M110 taken")
        return Received(response)

    def due(self, now_s: float) -> list[Outgoing]:
        """The barrier once the M110 is taken, or the next attempt when this one timed out or failed.

        Raises
        ------
        ProtocolFault
            When ``handshake_attempts`` attempts went unanswered.
        """
        if self._barrier_due:
            self._barrier_due = False
            if self.numbered:
                return [Outgoing(format_numbered(1, POLL_COMMAND), 1, POLL_COMMAND, "handshake")]
            return [Outgoing(format_plain(POLL_COMMAND), None, POLL_COMMAND, "handshake")]
        # compared as sums, exactly as deadline_s computes them, so a wake-up at the deadline acts
        quiet = self._failed and now_s >= self._rx_s + self._quiet_s
        if not quiet and now_s < self._sent_s + self.config.handshake_timeout_s:
            return []
        if self.tries >= self.config.handshake_attempts:
            raise ProtocolFault("handshake", f"no answer to {HANDSHAKE_COMMAND} after {self.tries} attempts")
        return self._attempt(now_s)

    def deadline_s(self) -> float:
        """When :meth:`due` must be called next."""
        if self._barrier_due:
            return self._rx_s
        retry = self._sent_s + self.config.handshake_timeout_s
        if self._failed:
            retry = min(retry, self._rx_s + self._quiet_s)
        return retry

    @property
    def _quiet_s(self) -> float:
        return min(0.2, self.config.handshake_timeout_s / 4)
