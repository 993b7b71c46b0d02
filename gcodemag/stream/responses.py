"""What the firmware says: every line a Marlin (or Klipper) host can receive, parsed into a record.

:func:`parse_response` is a pure function of one received line and never raises; the link state
machine (:mod:`gcodemag.stream.protocol`) decides what each record means for the job.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Literal

__all__ = ["HeaterReading", "Ok", "Resend", "CommError", "PrinterError", "KlipperError", "Busy",
           "TemperatureReport", "Start", "Info", "Idle", "Other", "Response", "parse_response",
           "parse_temperatures"]


@dataclass(frozen=True, slots=True)
class HeaterReading:
    """One heater in a temperature report (``T0:200.0 /210.0``); ``target_c`` may be absent."""

    name: str
    actual_c: float
    target_c: float | None


@dataclass(frozen=True, slots=True)
class Ok:
    """``ok``, ``ok N12 P15 B3`` (ADVANCED_OK), ``ok 12`` (Repetier) or ``ok T:...`` (M105 reply)."""

    line: int | None = None
    planner_free: int | None = None
    buffer_free: int | None = None
    temperatures: tuple[HeaterReading, ...] = ()
    text: str = "ok"


@dataclass(frozen=True, slots=True)
class Resend:
    """``Resend: 12`` or ``rs 12``: the firmware wants line 12 and everything after it again."""

    line: int
    text: str


@dataclass(frozen=True, slots=True)
class CommError:
    """A link error (checksum, line number, missing checksum); a :class:`Resend` follows."""

    kind: Literal["checksum", "line_number", "no_checksum", "other"]
    last_line: int | None
    text: str


@dataclass(frozen=True, slots=True)
class PrinterError:
    """Any other Marlin ``Error:`` line (halted, thermal runaway, MINTEMP...): fatal for the job."""

    text: str


@dataclass(frozen=True, slots=True)
class KlipperError:
    """Klipper's ``!! ...``: a rejected command or a shutdown; fatal for the job."""

    text: str


@dataclass(frozen=True, slots=True)
class Busy:
    """``echo:busy: processing`` / ``paused for user`` / ``paused for input``: the firmware is alive."""

    reason: str
    text: str


@dataclass(frozen=True, slots=True)
class TemperatureReport:
    """`` T:200.0 /200.0 B:60.0 /60.0 @:0 B@:0`` outside an ``ok`` (auto-report, M109 wait)."""

    temperatures: tuple[HeaterReading, ...]
    text: str


@dataclass(frozen=True, slots=True)
class Start:
    """``start``: the firmware has just booted (after DTR on open, or a reset mid-print)."""

    text: str


@dataclass(frozen=True, slots=True)
class Info:
    """``echo:...`` or Klipper's ``// ...``: informational."""

    text: str


@dataclass(frozen=True, slots=True)
class Idle:
    """Marlin's ``wait`` (NO_TIMEOUTS): the command buffer is empty and nothing is arriving."""

    text: str


@dataclass(frozen=True, slots=True)
class Other:
    """Anything not recognised (banner lines, firmware chatter)."""

    text: str


Response = Ok | Resend | CommError | PrinterError | KlipperError | Busy | TemperatureReport | Start | Info \
    | Idle | Other

_RESEND_RE = re.compile(r"^(?:resend|rs)\s*:?\s*N?:?\s*(\d+)", re.IGNORECASE)
_LAST_LINE_RE = re.compile(r"last\s*line\s*:?\s*(-?\d+)", re.IGNORECASE)
_BUSY_RE = re.compile(r"^(?:echo:)?\s*busy:\s*(.*)$", re.IGNORECASE)
_TEMP_RE = re.compile(r"(?<![A-Za-z@])(T\d*|B|C|P|A|R):\s*(-?\d+(?:\.\d*)?)(?:\s*/\s*(-?\d+(?:\.\d*)?))?")
_TEMP_START_RE = re.compile(r"^(?:T\d*|B|C):\s*-?\d")
_OK_FIELD_RE = {
    key: re.compile(rf"(?:^|\s){key}(\d+)(?=\s|$)") for key in ("N", "P", "B")
}
_OK_BARE_NUMBER_RE = re.compile(r"^\s*(\d+)\s*$")


def parse_temperatures(text: str) -> tuple[HeaterReading, ...]:
    """Every ``NAME:actual [/target]`` pair in a temperature report, in order.

    Examples
    --------
    >>> parse_temperatures(" T:200.0 /210.0 B:60.0 /60.0 @:0 B@:0")
    (HeaterReading(name='T', actual_c=200.0, target_c=210.0), HeaterReading(name='B', actual_c=60.0, target_c=60.0))
    """
    readings = []
    for m in _TEMP_RE.finditer(text):
        target = float(m.group(3)) if m.group(3) not in (None, "") else None
        readings.append(HeaterReading(m.group(1), float(m.group(2)), target))
    return tuple(readings)


def _classify_comm_error(body: str) -> Literal["checksum", "line_number", "no_checksum", "other"] | None:
    low = body.lower()
    if "no checksum" in low or "missing checksum" in low or "no line number with checksum" in low:
        return "no_checksum"
    if "checksum" in low:
        return "checksum"
    if "line number" in low or "expected line" in low or "line no" in low:
        return "line_number"
    if "last line" in low:
        return "other"
    return None


def parse_response(text: str) -> Response:
    """Classify one line received from the firmware. Never raises.

    Examples
    --------
    >>> parse_response("ok N12 P15 B3")
    Ok(line=12, planner_free=15, buffer_free=3, temperatures=(), text='ok N12 P15 B3')
    >>> parse_response("Resend: 7")
    Resend(line=7, text='Resend: 7')
    """
    s = text.strip()
    low = s.lower()
    if low.startswith("ok") and (len(s) == 2 or s[2] in " \t:"):
        rest = s[2:].lstrip(":")
        fields = {k: rx.search(rest) for k, rx in _OK_FIELD_RE.items()}
        line = int(fields["N"].group(1)) if fields["N"] else None
        if line is None:
            bare = _OK_BARE_NUMBER_RE.match(rest)
            line = int(bare.group(1)) if bare else None
        return Ok(
            line=line,
            planner_free=int(fields["P"].group(1)) if fields["P"] else None,
            buffer_free=int(fields["B"].group(1)) if fields["B"] else None,
            temperatures=parse_temperatures(rest),
            text=s,
        )
    m = _RESEND_RE.match(s)
    if m:
        return Resend(int(m.group(1)), s)
    if low.startswith("error"):
        body = s[5:].lstrip(": ")
        kind = _classify_comm_error(body)
        if kind is None:
            return PrinterError(s)
        last = _LAST_LINE_RE.search(body)
        return CommError(kind, int(last.group(1)) if last else None, s)
    if s.startswith("!!"):
        return KlipperError(s[2:].strip())
    if s.startswith("//"):
        return Info(s)
    m = _BUSY_RE.match(s)
    if m:
        return Busy(m.group(1).strip(), s)
    if low == "start":
        return Start(s)
    if low == "wait":
        return Idle(s)
    if _TEMP_START_RE.match(s):
        return TemperatureReport(parse_temperatures(s), s)
    if low.startswith("echo:"):
        return Info(s)
    return Other(s)
