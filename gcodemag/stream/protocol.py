"""The Marlin host protocol (and Klipper's virtual-serial dialect) without any I/O.

The link state machine, a pure function of the lines fed in and the times passed in: the send window,
the resend history and the ack timeout. Lines are framed by :mod:`gcodemag.stream.wire` and the
firmware's answers parsed by :mod:`gcodemag.stream.responses`; :class:`LinkProtocol` decides what
they mean, with its handshake in :mod:`gcodemag.stream.handshake`, its numbering, window and
(re)transmission in :mod:`gcodemag.stream.sending`, its resend recovery in
:mod:`gcodemag.stream.resend`, its ``ok`` handling in :mod:`gcodemag.stream.acks` and its ack
timeouts (and M113 keepalive) in :mod:`gcodemag.stream.timeouts` (the records they share, settings included, are in
:mod:`gcodemag.stream.link`). The transport (:mod:`gcodemag.stream.transport`) only moves bytes, and
the streamer (:mod:`gcodemag.stream.streamer`) calls this.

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

from collections import deque
from typing import Literal

from gcodemag.stream.acks import Acknowledgements
from gcodemag.stream.handshake import Handshake
from gcodemag.stream.link import Entry, Outgoing, ProtocolConfig, ProtocolFault, Received, Tx
from gcodemag.stream.resend import ResendRecovery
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
from gcodemag.stream.sending import Sending
from gcodemag.stream.timeouts import AckTimeouts
from gcodemag.stream.wire import POLL_COMMAND

__all__ = ["LinkProtocol"]


class LinkProtocol(Sending, Acknowledgements, ResendRecovery, AckTimeouts):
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
        self._history: dict[int, Entry] = {}
        self._next_n = 1
        self._send_ptr = 1
        self._high_water = 1  # first number never transmitted
        self._force_until = 0  # entries up to here ignore the window (safety lines, a fresh poll)
        self._safety_ns: set[int] = set()  # out-of-band lines: they keep jumping the window after a rewind
        self._hold_from: int | None = None  # resync: entries from here wait for the barrier
        self._resync_n: int | None = None  # the M110 line of a resync
        self._last_resend: int | None = None
        self._floor = 1  # lowest number a resend may go back to
        self._inflight: deque[Tx] = deque()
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
        self._handshake = Handshake(config, self.numbered)
        self._raw_queue: deque[Entry] = deque()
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

    # -- handshake (gcodemag.stream.handshake) -----------------------------------------------------

    def begin(self, now_s: float) -> list[Outgoing]:
        """Start the handshake: ``N0 M110 N0`` (Marlin) or ``M110 N0`` (Klipper), then ``M105``
        (see :mod:`gcodemag.stream.handshake`)."""
        self.state = "handshake"
        self._inflight.clear()
        return self._handshake.begin(now_s)

    def _handshake_receive(self, response: Response, now_s: float) -> Received:
        got = self._handshake.receive(response, now_s)
        if self._handshake.complete:
            self.state = "ready"
            self._inflight.clear()
            if self.numbered:
                # line 1 was the barrier: it stays in the history in case Marlin asks for it again
                self._history[1] = Entry(POLL_COMMAND, "poll", None, False, True)
                self._next_n = self._send_ptr = self._high_water = 2
                self._acked_n = 1
                if self._handshake.buffer_free is not None:
                    self.advanced_ok = True
                    self.capacity = self._handshake.buffer_free + 1
            self._last_activity_s = now_s
        return got

    # -- timeouts ----------------------------------------------------------------------------------

    def deadline_s(self) -> float | None:
        """When :meth:`due` must be called next even if nothing arrives (None: no deadline)."""
        if self.state == "handshake":
            return self._handshake.deadline_s()
        if self.state != "ready" or not self._inflight:
            return self._settle_at_s
        deadline = self._ack_deadline()
        if self._settle_at_s is not None:
            deadline = self._settle_at_s if deadline is None else min(deadline, self._settle_at_s)
        return deadline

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

    # -- stopping ----------------------------------------------------------------------------------

    def begin_abort(self) -> None:
        """Stop taking file lines; safety lines follow with ``oob=True``."""
        self.aborting = True
        self._timeouts_in_row = 0  # the safety lines get their own round of polls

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
