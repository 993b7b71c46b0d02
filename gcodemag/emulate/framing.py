"""Wire framing as the firmware reads it: ``N<n> <command>*<checksum>``, Marlin's checks on it.

This is the receive side of :mod:`gcodemag.stream.protocol` (whose :func:`checksum` it uses): protocol,
not G-code reading; the command inside the frame is read by :mod:`gcodemag.emulate.firmware`.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from gcodemag.stream.wire import checksum

__all__ = ["Framed", "leading_n", "unframe", "emergency_command", "check_numbered"]

_LEADING_N = re.compile(r"N(-?\d+)")
_NUMBER = re.compile(r"-?\d+")
_DIGITS = re.compile(r"\d+")
_N_WORD = re.compile(r"^N-?\d+\s*")
_PLAIN_N_WORD = re.compile(r"^N\d+\s*")


def leading_n(text: str) -> int | None:
    """The line number a line starts with (``N12 G1`` -> 12), None if it has none."""
    m = _LEADING_N.match(text)
    return int(m.group(1)) if m else None


def unframe(text: str) -> str:
    """The command in a line, without a leading N word or a trailing ``*<checksum>`` (unchecked)."""
    text = _PLAIN_N_WORD.sub("", text.strip())
    star = text.rfind("*")
    if star >= 0 and text[star + 1:].strip().isdigit():
        text = text[:star]
    return text.strip()


def emergency_command(raw: bytes) -> str:
    """A received line as Marlin's EMERGENCY_PARSER sees it: upper case, no N word or checksum."""
    text = raw.decode("latin-1").strip()
    return _PLAIN_N_WORD.sub("", text).split("*", 1)[0].strip().upper()


@dataclass(frozen=True, slots=True)
class Framed:
    """A numbered line checked: ``error`` (Marlin's message, without the last line number) or the line
    number to take as the last one (``last_n``), the leading ``n`` and the command ``body``."""

    error: str | None
    last_n: int = 0
    n: int | None = None
    body: str = ""


def check_numbered(text: str, last_n: int) -> Framed:
    """Marlin's checks on a line that starts with ``N`` (Marlin/src/gcode/queue.cpp: STR_ERR_LINE_NO,
    STR_ERR_NO_CHECKSUM, STR_ERR_CHECKSUM_MISMATCH), in Marlin's order.

    An ``M110`` anywhere in the line skips the line-number check, and its own ``N`` word (``N5 M110
    N0``) is the number taken, as Marlin's ``strstr(command, "M110")`` does.
    """
    is_m110 = "M110" in text
    npos = 0
    if is_m110:
        second = text.find("N", text.find("M110") + 4)
        if second >= 0:
            npos = second
    digits = _NUMBER.match(text[npos + 1:])
    n = int(digits.group(0)) if digits else 0
    if n != last_n + 1 and not is_m110:
        return Framed("Line Number is not Last Line Number+1, Last Line: ")
    star = text.rfind("*")
    if star < 0:
        return Framed("No Checksum with line number, Last Line: ")
    digits = _DIGITS.match(text[star + 1:])
    if digits is None or int(digits.group(0)) != checksum(text[:star].encode("latin-1")):
        return Framed("checksum mismatch, Last Line: ")
    body = _N_WORD.sub("", text[:star]).strip()
    return Framed(None, n, leading_n(text), body)
