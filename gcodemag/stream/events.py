"""The streamer's event queue: requests from other threads, received lines, a lost link.

Everything that happens to a job arrives on one :class:`queue.SimpleQueue`: the transport's reader
thread posts received lines (``rx``) and a lost link (``lost``); :meth:`Events.cancel`,
:meth:`~Events.pause` and :meth:`~Events.resume` post requests from any thread or a signal handler
(``SimpleQueue.put`` is reentrant). The scheduling loop blocks on the queue until an event or its
next deadline, so nothing polls in a loop. Lines from a link that was since reopened (an older
``generation``) are dropped.

:class:`Events` is the part of :class:`gcodemag.stream.streamer.Streamer` that does this; it uses
the streamer's queue (``_events``), link (``_link``), state and steps (``_receive``,
``_request_pause``, ``_resume``, ``_progress``, ``_message``).
"""

from __future__ import annotations

import queue

from gcodemag.stream.safety import Abort

__all__ = ["Events"]


class Events:
    """Requests, waiting and event dispatch (a base class of the streamer)."""

    # -- requests (any thread, or a signal handler) ----------------------------------------------

    def cancel(self, reason: str = "cancelled") -> None:
        """Stop the job safely. Safe to call from any thread."""
        self._events.put(("cancel", reason))

    def pause(self) -> None:
        """Stop sending and switch the coil off. Safe to call from any thread."""
        self._events.put(("pause",))

    def resume(self) -> None:
        """Restore the coil state and carry on. Safe to call from any thread."""
        self._events.put(("resume",))

    # -- waiting and dispatch ---------------------------------------------------------------------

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

    def _handle(self, event: tuple) -> None:
        kind = event[0]
        if kind == "rx":
            if event[1] != self._link.generation:
                return
            first: Abort | None = None
            for text in event[3]:
                # the rest of the batch still counts (Klipper acks the line it refused with "!!")
                try:
                    self._receive(text, event[2])
                except Abort as stop:
                    first = first or stop
            if first is not None:
                raise first
        elif kind == "lost":
            if event[1] == self._link.generation:
                raise Abort(f"link lost: {event[2]}", "reconnect", "disconnect")
        elif kind == "cancel":
            self._request_cancel(event[1])
        elif kind == "pause":
            self._request_pause()
        elif kind == "resume":
            self._resume()

    def _request_cancel(self, reason: str) -> None:
        if self._state in ("stopping",):
            self._hurry = True
            self._message("second cancel: sending the coil-off line raw and leaving")
            return
        raise Abort(reason, "inband", "cancel")
