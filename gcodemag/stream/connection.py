"""Connecting: open the port, wait out the board's boot banner, then the protocol's handshake.

Opening a serial port asserts DTR, which reboots many boards: the streamer waits for their
``start`` and for the banner after it to end before the ``M110`` handshake, so that no line is lost
to a booting firmware. A reconnect (:mod:`gcodemag.stream.safety`) goes through the same steps.

:class:`Connection` is the part of :class:`gcodemag.stream.streamer.Streamer` that does this; it
uses the streamer's link (``_link``, ``_proto``), event queue (``_events``) and steps (``_write``,
``_wait``, ``_handle``, ``_log``, ``_message``).
"""

from __future__ import annotations

import queue

from gcodemag.errors import StreamError
from gcodemag.stream.link import ProtocolFault
from gcodemag.stream.safety import Abort

__all__ = ["Connection"]


class Connection:
    """Opening, boot and handshake (a base class of the streamer)."""

    def _open(self) -> None:
        self._link.open()
        self._log("#", f"port {self.config.port} open")

    def _connect(self) -> None:
        self._open()
        if self.config.startup_wait_s > 0:
            self._await_boot(self.config.startup_wait_s, need_start=True)
        for out in self._proto.begin(self._now()):
            self._write(out)
        while self._proto.state == "handshake":
            try:
                outs = self._proto.due(self._now())
            except ProtocolFault as fault:
                raise StreamError(f"the printer on {self.config.port} does not answer: {fault.message}") from None
            for out in outs:
                self._write(out)
            self._wait(self._proto.deadline_s())
        mode = "ADVANCED_OK, window %d" % self._proto.window if self._proto.advanced_ok else \
            "window %d" % self._proto.window
        self._message(f"connected to {self.config.port} ({mode})")

    def _await_boot(self, limit_s: float, *, need_start: bool) -> None:
        """Wait for ``start`` (if ``need_start``) and then for the banner to end, within ``limit_s``."""
        deadline = self._now() + limit_s
        seen_start = not need_start
        last_rx = self._now()
        while True:
            now = self._now()
            if now >= deadline:
                return
            if seen_start and now - last_rx >= self.config.boot_quiet_s:
                return
            until = deadline if not seen_start else min(deadline, last_rx + self.config.boot_quiet_s)
            for lines in self._wait_raw(until - now):
                last_rx = self._now()
                if any(line.strip().lower() == "start" for line in lines):
                    seen_start = True

    def _wait_raw(self, timeout_s: float) -> list[list[str]]:
        """Wait for received lines without feeding the protocol (boot banner); honours cancel."""
        batches = []
        try:
            event = self._events.get(timeout=max(0.0, timeout_s))
        except queue.Empty:
            return batches
        pending = [event]
        while True:
            try:
                pending.append(self._events.get_nowait())
            except queue.Empty:
                break
        for ev in pending:
            if ev[0] == "rx" and ev[1] == self._link.generation:
                for text in ev[3]:
                    self._log("<", text, ev[2])
                batches.append(ev[3])
            elif ev[0] == "lost" and ev[1] == self._link.generation:
                raise Abort(f"link lost: {ev[2]}", "reconnect", "disconnect")
            elif ev[0] == "cancel":
                self._handle(ev)
        return batches
