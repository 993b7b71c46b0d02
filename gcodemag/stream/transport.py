"""The serial link: a port opened with pyserial, one reader thread, and the time-stamped wire log.

The port may be a device path or a URL (``socket://host:port``, ``rfc2217://host:port``, ``loop://``):
pyserial's ``serial_for_url`` opens both. The reader thread turns bytes into lines and posts them,
with their arrival time, on the caller's event queue; nothing polls in a loop. Events posted:
``("rx", generation, t_s, [line, ...])`` and ``("lost", generation, reason)``. The generation
grows each time the port is opened, so lines from a port closed since are told apart.
"""

from __future__ import annotations

import datetime as _dt
import queue
import threading
import time
from typing import IO

import serial

from gcodemag.errors import StreamError

__all__ = ["LinkLost", "SerialTransport", "WireLog"]

_READ_WAKE_S = 0.2  # reader thread re-checks its stop flag this often while the port is silent


def _port_hint(port: str, err: BaseException) -> str:
    """What to do about a port that would not open: the ports this machine has (pyserial's
    ``list_ports``), or the group a Linux user needs for a port that exists."""
    if "://" in port:
        return ""  # a URL (socket://, rfc2217://): no local device to suggest
    text = str(err)
    if getattr(err, "errno", None) == 13 or "Permission denied" in text:
        return ("; on Linux the port needs the dialout group: sudo usermod -aG dialout \"$USER\", "
                "then log out and in again")
    try:
        from serial.tools import list_ports
        found = sorted(list_ports.comports(), key=lambda p: p.device)
    except Exception:  # a platform list_ports cannot read: the message still names the port
        return ""
    if not found:
        return "; no serial ports found on this machine (is the printer plugged in and powered?)"
    names = ", ".join(p.device + (f" ({p.description})" if p.description and p.description != "n/a" else "")
                      for p in found[:8])
    return f"; serial ports on this machine: {names} (details: python -m serial.tools.list_ports -v)"


class LinkLost(StreamError):
    """A write failed: the port is gone (unplugged, the board reset its USB, the peer closed)."""


class _Reader(threading.Thread):
    """Reads the port, splits lines, posts them with their arrival time."""

    def __init__(self, ser: serial.SerialBase, events: queue.SimpleQueue, generation: int) -> None:
        super().__init__(name="gcodemag-serial-reader", daemon=True)
        self.ser = ser
        self.events = events
        self.generation = generation
        self.stopping = threading.Event()

    def run(self) -> None:
        buf = b""
        while not self.stopping.is_set():
            try:
                data = self.ser.read(1)
                if data:
                    waiting = self.ser.in_waiting
                    if waiting:
                        data += self.ser.read(waiting)
            except (serial.SerialException, OSError, TypeError, AttributeError) as err:
                # TypeError/AttributeError: pyserial's fd vanished under a concurrent close
                if not self.stopping.is_set():
                    self.events.put(("lost", self.generation, str(err) or type(err).__name__))
                return
            if not data:
                continue
            now_s = time.monotonic()
            buf += data
            *lines, buf = buf.split(b"\n")
            if lines:
                texts = [line.rstrip(b"\r").decode("utf-8", "replace") for line in lines]
                self.events.put(("rx", self.generation, now_s, texts))

    def stop(self) -> None:
        self.stopping.set()
        cancel = getattr(self.ser, "cancel_read", None)
        if cancel is not None:
            try:
                cancel()
            except (serial.SerialException, OSError):
                pass  # the port is gone already; the read ends by itself
        self.join(timeout=2.0)


class SerialTransport:
    """One port, opened and closed as often as the job needs (a reconnect opens it again).

    Parameters
    ----------
    port : str
        Device path or pyserial URL.
    baud : int
    dtr : bool or None
        Set DTR before opening; None leaves pyserial's default.
    write_timeout_s : float
        A write blocked this long counts as a lost link.
    events : queue.SimpleQueue
        Where the reader thread posts what it reads.
    """

    def __init__(self, port: str, baud: int, dtr: bool | None, write_timeout_s: float,
                 events: queue.SimpleQueue) -> None:
        self.port = port
        self.baud = baud
        self.dtr = dtr
        self.write_timeout_s = write_timeout_s
        self.events = events
        self.generation = 0
        self._ser: serial.SerialBase | None = None
        self._reader: _Reader | None = None

    @property
    def is_open(self) -> bool:
        return self._ser is not None

    def open(self) -> None:
        """Open the port and start its reader. Raises :class:`StreamError` when it cannot be opened."""
        try:
            ser = serial.serial_for_url(self.port, baudrate=self.baud, timeout=_READ_WAKE_S,
                                        write_timeout=self.write_timeout_s, do_not_open=True)
            if self.dtr is not None:
                ser.dtr = self.dtr
            ser.open()
        except (serial.SerialException, OSError, ValueError) as err:
            raise StreamError(f"cannot open {self.port}: {err}{_port_hint(self.port, err)}") from None
        self.generation += 1
        self._ser = ser
        self._reader = _Reader(ser, self.events, self.generation)
        self._reader.start()

    def close(self) -> None:
        """Stop the reader and close the port (a port that already vanished is fine)."""
        if self._reader is not None:
            self._reader.stop()
            self._reader = None
        if self._ser is not None:
            try:
                self._ser.close()
            except (serial.SerialException, OSError):
                pass  # closing a port that already vanished
            self._ser = None

    def write(self, data: bytes) -> None:
        """Write ``data``. Raises :class:`LinkLost` when the port is closed or the write fails."""
        if self._ser is None:
            raise LinkLost("link lost")
        try:
            self._ser.write(data)
        except (serial.SerialException, OSError) as err:
            raise LinkLost(f"link lost while writing: {err}") from None


class WireLog:
    """Every line sent (``>``), received (``<``) and every event (``#``), time-stamped: wall clock and
    seconds since ``t0_s`` (a :func:`time.monotonic` time). Writes nothing when ``out`` is None."""

    def __init__(self, out: IO[str] | None) -> None:
        self.out = out
        self.restart(time.monotonic())

    def restart(self, t0_s: float) -> None:
        """Count from ``t0_s``, which is now (the start of a run)."""
        self.t0_s = t0_s
        self._wall0 = _dt.datetime.now()

    def write(self, arrow: str, text: str, at_s: float | None = None) -> None:
        if self.out is None:
            return
        rel = (time.monotonic() if at_s is None else at_s) - self.t0_s
        wall = (self._wall0 + _dt.timedelta(seconds=rel)).isoformat(timespec="milliseconds")
        self.out.write(f"{wall} {rel:11.6f} {arrow} {text}\n")

    def flush(self) -> None:
        if self.out is not None:
            self.out.flush()
