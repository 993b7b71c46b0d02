"""The virtual printer's serial link: a pty pair, and the responses on their way to the host.

The pty is in packet mode so that the host flushing its input (pyserial does on open) shows up as a
status byte: that is how the printer sees a port being opened, the moment DTR resets a real board.
"""

from __future__ import annotations

import fcntl
import os
import select
import struct
import termios
import threading
import time
import tty
from collections import deque
from collections.abc import Callable

from gcodemag.emulate.records import RunState

__all__ = ["PtyLink", "Transmitter", "TIOCPKT_FLUSHREAD"]

_TIOCPKT = getattr(termios, "TIOCPKT", 0x5420)
#: Packet-mode status bit: the other side flushed its input.
TIOCPKT_FLUSHREAD = 1


class PtyLink:
    """One pty pair; closing and writing are serialised so a closed fd is never reused by mistake.

    ``link_path``, if given, becomes a symlink to the pty (like /dev/serial/by-id/...).
    """

    def __init__(self, link_path: str | None) -> None:
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        fcntl.ioctl(self.master, _TIOCPKT, struct.pack("i", 1))
        os.set_blocking(self.master, False)
        self.path = os.ttyname(self.slave)
        self.lock = threading.Lock()
        self.open = True
        self.stop_r, self.stop_w = os.pipe()  # wakes the receive thread's select() at close
        if link_path:
            tmp = f"{link_path}.tmp{os.getpid()}"
            if os.path.lexists(tmp):
                os.unlink(tmp)
            os.symlink(self.path, tmp)
            os.replace(tmp, link_path)

    def write(self, data: bytes) -> None:
        with self.lock:
            view = memoryview(data)
            give_up = time.monotonic() + 1.0
            while self.open and view:
                try:
                    sent = os.write(self.master, view)
                except BlockingIOError:
                    if time.monotonic() > give_up:
                        return  # the host stopped reading; a real UART would drop it too
                    select.select([], [self.master], [], 0.05)
                    continue
                except OSError:
                    return
                view = view[sent:]

    def close(self) -> None:
        with self.lock:
            if not self.open:
                return
            self.open = False
            for fd in (self.master, self.slave):
                try:
                    os.close(fd)
                except OSError:
                    pass  # already gone
        try:
            os.write(self.stop_w, b"x")
        except OSError:
            pass  # the receive thread has already closed its end

    def close_pipe(self) -> None:
        """Close the wake-up pipe (once the receive thread is gone)."""
        for fd in (self.stop_r, self.stop_w):
            try:
                os.close(fd)
            except OSError:
                pass  # closed before


class Transmitter:
    """Responses queued for the host; each leaves ``delay_s`` after it was made (USB latency), and only
    on the link it was made for (a reconnect drops what the old link still had to send).

    :meth:`run` is the transmit thread; it has its own lock so that writing never holds up the firmware.
    """

    def __init__(self, delay_s: float, run: RunState) -> None:
        self._delay_s = delay_s
        self._run = run
        self._cv = threading.Condition()
        self._queue: deque[tuple[float, int, bytes]] = deque()

    def emit(self, *lines: str) -> None:
        data = "".join(line + "\n" for line in lines).encode()
        with self._cv:
            self._queue.append((time.monotonic() + self._delay_s, self._run.link_gen, data))
            self._cv.notify()

    def wake(self) -> None:
        """Let the thread see ``run.stopping``."""
        with self._cv:
            self._cv.notify_all()

    def run(self, current_link: Callable[[], PtyLink | None]) -> None:
        while True:
            with self._cv:
                while True:
                    if self._run.stopping:
                        return
                    now = time.monotonic()
                    if self._queue and self._queue[0][0] <= now:
                        break
                    self._cv.wait(None if not self._queue else self._queue[0][0] - now)
                batch = []
                while self._queue and self._queue[0][0] <= now:
                    batch.append(self._queue.popleft())
            link, gen = current_link(), self._run.link_gen
            data = b"".join(d for _, g, d in batch if g == gen)
            if link is not None and data:
                link.write(data)
