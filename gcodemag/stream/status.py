"""What the printer has taken so far, and how a job ended: the tally behind progress and the result.

Only an acknowledgement counts: a line sent is not a line run. :class:`JobStatus` follows the tags of
acknowledged lines (:class:`Sent`) and makes the :class:`gcodemag.stream.progress.Progress`
snapshots and the final :class:`StreamResult`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

from gcodemag.stream.progress import Progress
from gcodemag.stream.source import SourceLine

if TYPE_CHECKING:
    from gcodemag.stream.protocol import LinkProtocol

__all__ = ["Sent", "StreamResult", "JobStatus", "coil_report"]


@dataclass(frozen=True, slots=True)
class Sent:
    """Tag stored with every submitted line."""

    role: Literal["file", "coil_off", "cancel", "pause", "resume", "final"]
    coil_after: str
    source: SourceLine | None = None


@dataclass(frozen=True, slots=True)
class StreamResult:
    """How a job ended.

    Attributes
    ----------
    completed : bool
        Every line was acknowledged.
    aborted : str or None
        Why the job stopped early (None when completed).
    cancelled : bool
        It stopped because it was asked to (cancel call, signal, key), not because of a fault.
    lines_sent, lines_acked : int
        File commands sent at least once, and acknowledged by the printer.
    resends : int
        Lines transmitted again after resend requests.
    resend_requests, timeouts : int
        Resend requests received; ack timeouts (each polled with M105).
    duration_s : float
        Wall time from opening the port to closing it.
    coil_state : str
        Last coil state sent to the printer: "N", "S", "off", or "unknown" when the link was lost
        with the coil possibly on.
    coil_off_confirmed : bool or None
        Whether the printer acknowledged the coil-off lines of the safety sequence (None: no safety
        sequence was needed).
    last_acked_line : int or None
        1-based input line number of the last acknowledged command.
    last_acked_layer : int or None
        Its 0-based layer.
    last_acked_z_mm : float or None
        Its layer height, when the slicer wrote one.
    advanced_ok : bool
        The firmware reported ADVANCED_OK.
    window : int
        Lines in flight that were allowed.
    coil_report : str
        What is known about the coil at the end, in words: ``"coil off, acknowledged"`` only when the
        printer acknowledged the line that switched it off; otherwise what was sent and what was not
        (``"coil-off sent, not acknowledged ..."``, ``"coil state unknown ..."``).
    """

    completed: bool
    aborted: str | None
    cancelled: bool
    lines_sent: int
    lines_acked: int
    resends: int
    resend_requests: int
    timeouts: int
    duration_s: float
    coil_state: str
    coil_off_confirmed: bool | None
    last_acked_line: int | None
    last_acked_layer: int | None
    last_acked_z_mm: float | None
    advanced_ok: bool
    window: int
    coil_report: str = ""


def coil_report(aborted: str | None, confirmed: bool | None, coil_acked: str, coil_off_written: bool) -> str:
    """What is known about the coil at the end, in words (see ``StreamResult.coil_report``)."""
    # Only an acknowledgement proves the printer ran a line; say no more than is known.
    if aborted is None:
        return f"coil {coil_acked}, acknowledged"
    if confirmed:
        return "coil off, acknowledged"
    if confirmed is None:
        return f"coil {coil_acked}: nothing was sent"
    if coil_off_written:
        return f"coil-off sent, not acknowledged (last acknowledged coil state: {coil_acked})"
    return (f"coil state unknown: no coil-off could be sent (last acknowledged coil state: "
            f"{coil_acked}); switch it off at the printer")


class JobStatus:
    """The tally of one job: lines sent and acknowledged, the last one taken, the coil it left.

    ``coil_lost`` (the link went with the coil possibly on), ``coil_off_written`` (a coil-off line
    of the safety sequence reached the port) and ``cancelled`` are set by the streamer.
    """

    def __init__(self) -> None:
        self.lines_sent = 0
        self.lines_acked = 0
        self.last_acked: SourceLine | None = None
        self.coil_acked = "off"
        self.first_send_s: float | None = None
        self.coil_lost = False
        self.coil_off_written = False
        self.cancelled = False
        self._acked_roles: dict[str, int] = {}

    def sent(self, now_s: float) -> None:
        """A file line was submitted."""
        self.lines_sent += 1
        if self.first_send_s is None:
            self.first_send_s = now_s

    def acked(self, tag: Sent) -> None:
        """The printer took a line tagged ``tag``."""
        self.coil_acked = tag.coil_after
        self._acked_roles[tag.role] = self._acked_roles.get(tag.role, 0) + 1
        if tag.role == "file" and tag.source is not None:
            self.lines_acked += 1
            self.last_acked = tag.source

    def acked_count(self, role: str) -> int:
        """Acknowledged lines of ``role`` ("file", "coil_off", ...)."""
        return self._acked_roles.get(role, 0)

    def where(self) -> str:
        """The last acknowledged line in words: ``line 12 ('G1 X1'), layer 3 at Z 0.6 mm`` (layers numbered from 1)."""
        src = self.last_acked
        if src is None:
            return "no line yet"
        text = f"line {src.index + 1} ({src.command!r})"
        if src.layer is not None:
            text += f", layer {src.layer + 1}"   # from 1, as the slicer's preview
        if src.z_mm is not None:
            text += f" at Z {src.z_mm:g} mm"
        return text

    def progress(self, state: str, now_s: float, elapsed_s: float, total_bytes: int | None,
                 time_remaining_s: Callable[[int], float] | None, proto: LinkProtocol) -> Progress:
        """A snapshot of where the job is."""
        src = self.last_acked
        done = src.bytes_end if src is not None else 0
        total = total_bytes
        percent = None if not total else min(100.0, 100.0 * done / total)
        eta, eta_source = None, None
        if src is not None and time_remaining_s is not None:
            eta, eta_source = float(time_remaining_s(src.index)), "simulator"
        elif src is not None and total and done and self.first_send_s is not None:
            eta, eta_source = (now_s - self.first_send_s) * (total - done) / done, "bytes"
        if state == "done":
            eta = 0.0
            percent = None if percent is None else 100.0  # trailing comments are never acknowledged
        return Progress(
            state=state, lines_sent=self.lines_sent, lines_acked=self.lines_acked, bytes_done=done,
            total_bytes=total, percent=percent, line=None if src is None else src.index + 1,
            layer=None if src is None else src.layer, z_mm=None if src is None else src.z_mm,
            coil=self.coil_acked, eta_s=eta, eta_source=eta_source, elapsed_s=elapsed_s,
            resend_requests=proto.resend_requests, timeouts=proto.timeouts,
            temperatures=proto.last_temperatures)

    def result(self, aborted: str | None, confirmed: bool | None, coil_sent: str, duration_s: float,
               proto: LinkProtocol) -> StreamResult:
        """How the job ended; ``coil_sent`` is the last coil state sent."""
        src = self.last_acked
        coil = coil_sent
        if aborted is not None and not confirmed and self.coil_lost:
            coil = "unknown"
        return StreamResult(
            completed=aborted is None, aborted=aborted, cancelled=self.cancelled, lines_sent=self.lines_sent,
            lines_acked=self.lines_acked, resends=proto.retransmissions,
            resend_requests=proto.resend_requests, timeouts=proto.timeouts,
            duration_s=duration_s, coil_state=coil, coil_off_confirmed=confirmed,
            last_acked_line=None if src is None else src.index + 1,
            last_acked_layer=None if src is None else src.layer,
            last_acked_z_mm=None if src is None else src.z_mm,
            advanced_ok=proto.advanced_ok, window=proto.window,
            coil_report=coil_report(aborted, confirmed, self.coil_acked, self.coil_off_written))
