"""The virtual printer's side of the link: a pty per connection, the thread that reads it, drops and
reconnects.

Each connection is a new :class:`~gcodemag.emulate.link.PtyLink` with its own receive thread and
generation number (``link_gen``): a drop (a request, or an injected fault) closes the pty, removes
the ``link_path`` symlink as an unplugged USB device loses its by-id link, and bumps the generation,
so that input and output of the old link are dropped; a reconnect makes a new pty at the same
``link_path`` when it is due. Opening the port reboots a Marlin board as DTR would (the pty's
packet-mode ``TIOCPKT_FLUSHREAD``).

:class:`PtyConnection` is the part of :class:`gcodemag.emulate.printer.VirtualPrinter` that does
this; it uses the printer's lock (``_cv``), run state (``_run``), counters, command queue
(``_queue``) and transmitter (``_out``).
"""

from __future__ import annotations

import errno
import os
import select
import threading
import time

from gcodemag.emulate.link import TIOCPKT_FLUSHREAD, PtyLink

__all__ = ["PtyConnection"]


class PtyConnection:
    """Connections, the receive thread and the transmit thread's link (a base class of the printer)."""

    def _new_link(self) -> None:
        link = PtyLink(self.config.link_path)
        self._links.append(link)
        with self._cv:
            self._link = link
            self._run.link_gen += 1
            self._counters["links"] += 1
            gen = self._run.link_gen
            self._cv.notify_all()
        thread = threading.Thread(target=self._receive_loop, args=(link, gen), name="virtual-printer-receive",
                                  daemon=True)
        thread.start()
        self._threads.append(thread)

    def _drop_link(self, reconnect_after_s: float | None) -> None:
        link = self._link
        if link is not None:
            link.close()
        if self.config.link_path and os.path.islink(self.config.link_path):
            # an unplugged USB device loses its by-id link too; a stale one could lead a host to
            # whatever pty gets the old number next
            os.unlink(self.config.link_path)
        self._run.link_gen += 1  # pending output for the old link is dropped
        self._queue.drop_input()
        if reconnect_after_s is not None:
            self._run.reconnect_at = time.monotonic() + reconnect_after_s
        self._cv.notify_all()

    def _reconnect_if_due(self) -> bool:
        """Make the new pty if a reconnect is due (called holding the lock, which it lets go meanwhile)."""
        run = self._run
        if run.reconnect_at is None or time.monotonic() < run.reconnect_at:
            return False
        run.reconnect_at = None
        self._cv.release()
        try:
            self._new_link()
        finally:
            self._cv.acquire()
        return True

    def _receive_loop(self, link: PtyLink, gen: int) -> None:
        while True:
            try:
                ready, _, _ = select.select([link.master, link.stop_r], [], [])
            except (OSError, ValueError):
                break
            if link.stop_r in ready or not link.open:
                break
            try:
                data = os.read(link.master, 4096)
            except BlockingIOError:
                continue
            except OSError as err:
                if err.errno in (errno.EIO, errno.EBADF):
                    break
                raise
            if not data:
                break
            with self._cv:
                if gen != self._run.link_gen or self._run.stopping:
                    break
                if data[0] != 0:  # a packet-mode status byte, not data
                    if data[0] & TIOCPKT_FLUSHREAD and self.config.reset_on_open \
                            and self.config.dialect == "marlin":
                        self._run.reboot_at = time.monotonic()  # the host opened the port: DTR reset
                        self._cv.notify_all()
                    continue
                self._queue.receive(data[1:], gen)

    def _transmit_loop(self) -> None:
        self._out.run(lambda: self._link)
