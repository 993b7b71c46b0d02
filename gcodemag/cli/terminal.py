"""Signals and keys for a running job: the terminal side of ``gcodemag stream``.

The library's :class:`gcodemag.stream.streamer.Streamer` takes requests through its methods
(:meth:`~Streamer.cancel`, :meth:`~Streamer.pause`, :meth:`~Streamer.resume`; safe from any thread
or a signal handler) and never touches signals or the terminal. Here the command maps them:

* SIGINT (Ctrl-C), SIGTERM and SIGHUP cancel the job (the coil goes off first);
* SIGUSR1 pauses (coil off), SIGUSR2 resumes (coil restored);
* on a terminal, in cbreak mode: ``p`` pauses, ``r`` resumes, ``c`` or ``q`` cancels.

Everything is put back as it was when the job ends.
"""

from __future__ import annotations

import os
import select
import signal
import sys
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Protocol

__all__ = ["Controllable", "job_controls"]


class Controllable(Protocol):
    """What the controls need of a job (the streamer has these)."""

    def cancel(self, reason: str = ...) -> None: ...
    def pause(self) -> None: ...
    def resume(self) -> None: ...


class _Keyboard(threading.Thread):
    """'p' pause, 'r' resume, 'c'/'q' cancel, read from a terminal in cbreak mode."""

    def __init__(self, fd: int, job: Controllable) -> None:
        super().__init__(name="gcodemag-keyboard", daemon=True)
        self.fd = fd
        self.job = job
        self._stop_r, self._stop_w = os.pipe()

    def run(self) -> None:
        while True:
            ready, _, _ = select.select([self.fd, self._stop_r], [], [])
            if self._stop_r in ready:
                return
            try:
                keys = os.read(self.fd, 64).decode(errors="ignore").lower()
            except OSError:
                return
            for key in keys:
                if key == "p":
                    self.job.pause()
                elif key == "r":
                    self.job.resume()
                elif key in "cq":
                    self.job.cancel("cancelled from the keyboard")

    def stop(self) -> None:
        os.write(self._stop_w, b"x")
        self.join(timeout=1.0)
        os.close(self._stop_r)
        os.close(self._stop_w)


def _on_signal(job: Controllable) -> Callable[[int, object], None]:
    def handle(signum: int, frame: object) -> None:
        if signum == signal.SIGUSR1:
            job.pause()
        elif signum == signal.SIGUSR2:
            job.resume()
        else:
            job.cancel(f"interrupted by {signal.Signals(signum).name}")
    return handle


@contextmanager
def job_controls(job: Controllable, *, signals: bool = True, keys: bool = True) -> Iterator[None]:
    """While the block runs, signals (``signals``; main thread only) and, when stdin is a terminal,
    keys (``keys``) are requests to ``job``; on leaving, the handlers and the terminal mode are
    restored."""
    undo: list[Callable[[], None]] = []
    if signals and threading.current_thread() is threading.main_thread():
        handler = _on_signal(job)
        wanted = [signal.SIGINT, signal.SIGTERM, signal.SIGUSR1, signal.SIGUSR2]
        if hasattr(signal, "SIGHUP"):
            wanted.append(signal.SIGHUP)
        for signum in wanted:
            previous = signal.signal(signum, handler)
            undo.append(lambda s=signum, p=previous: signal.signal(s, p))
    if keys and sys.stdin is not None and sys.stdin.isatty():
        try:
            import termios
            import tty
            fd = sys.stdin.fileno()
            saved = termios.tcgetattr(fd)
            tty.setcbreak(fd)
        except (ImportError, OSError, ValueError):
            pass  # no terminal control here: the keys are simply not available
        else:
            keyboard = _Keyboard(fd, job)
            keyboard.start()
            undo.append(lambda: termios.tcsetattr(fd, termios.TCSADRAIN, saved))
            undo.append(keyboard.stop)
    try:
        yield
    finally:
        for step in reversed(undo):
            step()
