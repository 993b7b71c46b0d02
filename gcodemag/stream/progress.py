"""Progress display: a one-line bar on a terminal, plain log lines anywhere else.

Both take :class:`Progress` snapshots (the streamer makes them); nothing here knows about serial ports.
The ETA says where it comes from: ``(simulated)`` when the simulator's time for the remaining lines
is known, ``(by bytes)`` when it is elapsed time scaled by the bytes left, a rough guess.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import TextIO

__all__ = ["Progress", "format_duration", "format_bar", "format_status", "ProgressPrinter"]


@dataclass(frozen=True, slots=True)
class Progress:
    """A snapshot for progress display.

    ``coil`` is the state of the last line the printer has taken. ``eta_source`` says where ``eta_s``
    comes from: ``"simulator"`` (the time estimate for the remaining lines) or ``"bytes"`` (elapsed time
    scaled by the bytes left; a rough guess), None when there is none yet.
    """

    state: str
    lines_sent: int
    lines_acked: int
    bytes_done: int
    total_bytes: int | None
    percent: float | None
    line: int | None
    layer: int | None
    z_mm: float | None
    coil: str
    eta_s: float | None
    eta_source: str | None
    elapsed_s: float
    resend_requests: int
    timeouts: int
    temperatures: tuple = ()


_ETA_LABEL = {"simulator": "simulated", "bytes": "by bytes"}


def format_duration(seconds: float | None) -> str:
    """``h:mm:ss`` (``--:--`` when unknown).

    Examples
    --------
    >>> format_duration(3725.4)
    '1:02:05'
    """
    if seconds is None:
        return "--:--"
    seconds = max(0, int(round(seconds)))
    return f"{seconds // 3600}:{seconds // 60 % 60:02d}:{seconds % 60:02d}"


def _fields(p: Progress) -> list[str]:
    fields = []
    if p.layer is not None:
        # numbered from 1, as the slicers' layer sliders and gcodemag preview do (layer is 0-based)
        fields.append(f"layer {p.layer + 1}" + (f" (Z {p.z_mm:g})" if p.z_mm is not None else ""))
    fields.append(f"coil {p.coil}")
    nozzle = next((t for t in p.temperatures if t.name in ("T", "T0")), None)
    if nozzle is not None:
        fields.append(f"T {nozzle.actual_c:.0f}" + (f"/{nozzle.target_c:.0f}" if nozzle.target_c is not None else ""))
    if p.eta_source is not None:
        fields.append(f"ETA {format_duration(p.eta_s)} ({_ETA_LABEL.get(p.eta_source, p.eta_source)})")
    fields.append(f"line {p.line if p.line is not None else '-'}")
    if p.resend_requests or p.timeouts:
        fields.append(f"resends {p.resend_requests} timeouts {p.timeouts}")
    if p.state not in ("streaming", "done"):
        fields.append(p.state.upper())
    return fields


def format_bar(p: Progress, width: int = 24) -> str:
    """``[#######-----]  42.0%  layer 12 (Z 2.4)  coil N  ETA 0:12:34 (simulated)  line 1234``."""
    if p.percent is None:
        bar, pct = "[" + "?" * width + "]", "   ?  "
    else:
        filled = int(round(width * p.percent / 100.0))
        bar, pct = "[" + "#" * filled + "-" * (width - filled) + "]", f"{p.percent:5.1f}%"
    return "  ".join([bar, pct, *_fields(p)])


def format_status(p: Progress) -> str:
    """One log line: ``42.0%  layer 12  coil N  ETA ...  line 1234  elapsed 0:01:02``."""
    pct = "?" if p.percent is None else f"{p.percent:.1f}%"
    return "  ".join([f"progress {pct}", *_fields(p), f"elapsed {format_duration(p.elapsed_s)}"])


class ProgressPrinter:
    """Callable for ``Streamer(on_progress=...)``.

    Parameters
    ----------
    stream : text file
        Where to write (the CLI passes stdout).
    tty : bool, optional
        Draw a bar redrawn in place; default: whether ``stream`` is a terminal.
    log_interval_s : float
        Without a terminal, least time between two log lines (state changes always print).
    """

    def __init__(self, stream: TextIO, *, tty: bool | None = None, log_interval_s: float = 10.0) -> None:
        self.stream = stream
        self.tty = stream.isatty() if tty is None else tty
        self.log_interval_s = log_interval_s
        self._last_log_s = -float("inf")
        self._last_state: str | None = None
        self._drawn = 0

    def __call__(self, progress: Progress) -> None:
        if self.tty:
            text = format_bar(progress)
            pad = max(0, self._drawn - len(text))
            self.stream.write("\r" + text + " " * pad)
            self._drawn = len(text)
            if progress.state in ("done", "aborted"):
                self.close()
            self.stream.flush()
            return
        now = time.monotonic()
        changed = progress.state != self._last_state
        if changed or now - self._last_log_s >= self.log_interval_s:
            self.stream.write(format_status(progress) + "\n")
            self.stream.flush()
            self._last_log_s = now
            self._last_state = progress.state

    def interrupt(self) -> None:
        """Before another message is printed: end the bar's line so the message starts clean."""
        if self.tty and self._drawn:
            self.stream.write("\n")
            self.stream.flush()
            self._drawn = 0

    def close(self) -> None:
        self.interrupt()
