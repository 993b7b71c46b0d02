"""The header line ``process`` writes into its output, and reading it back.

``check``, ``preview`` and ``stream`` read it to learn what ``process`` did: the profile it wrote coil
commands for, the map, and (for ``frame = "part"`` maps) the exact bed offset it placed the map at.
The offset is written rounded to 1e-6 mm and ``process`` uses the rounded value itself, so a reader
gets bit-for-bit the offset that was used.

    ; gcodemag-processed by gcodemag 0.1.0; map capsule.toml; profile sandraw-s180; offset X+77.807000 Y+12.500000 Z+0.000000 (coil lines ...)
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Iterable

__all__ = ["MARK", "HEADER_PREFIX", "Header", "header_text", "parse_header", "find_header",
           "round_offset", "HEADER_SCAN_LINES", "escape_value", "unescape_value"]

MARK = "; gcodemag"                      # every line gcodemag inserts carries this comment
HEADER_PREFIX = "; gcodemag-processed "  # the header line that marks a processed file
#: The header is the first or second line (after a slicer's first comment line, kept first); a
#: reader looks this far for it, in case something was prepended.
HEADER_SCAN_LINES = 64
OFFSET_DECIMALS = 6

_KEYS = ("by gcodemag", "map", "profile", "offset")
_OFFSET = re.compile(r"^X([+-]\d+(?:\.\d+)?) Y([+-]\d+(?:\.\d+)?) Z([+-]\d+(?:\.\d+)?)$")
# A value never holds the header's own separators ("; " between fields, " (" before the note) or a
# line break, and keeps no space at either end: those are written %XX-escaped (and "%" itself).
_ESCAPE = re.compile(r"[%;()\x00-\x1f\x7f\u2028\u2029\x85]|^\s|\s$")


def escape_value(text: str) -> str:
    """A map or profile name as the header writes it (unchanged unless it holds ``%;()``, a control
    character or a space at either end)."""
    return _ESCAPE.sub(lambda m: "".join(f"%{b:02X}" for b in m[0].encode("utf-8")), text)


def unescape_value(text: str) -> str:
    from urllib.parse import unquote
    return unquote(text, errors="surrogateescape")


@dataclass(frozen=True, slots=True)
class Header:
    """What a processed file's header says. ``line`` is 1-based."""

    line: int
    version: str | None = None
    map_name: str | None = None
    profile: str | None = None
    offset_mm: tuple[float, float, float] | None = None


def round_offset(offset_mm) -> tuple[float, float, float]:
    """The offset as ``process`` uses and writes it (rounded to 1e-6 mm, no negative zero)."""
    return tuple(round(float(v), OFFSET_DECIMALS) + 0.0 for v in offset_mm)  # type: ignore[return-value]


def header_text(version: str, map_name: str | None, profile: str,
                offset_mm=None, note: str = "") -> str:
    """The text after :data:`HEADER_PREFIX` (no line ending)."""
    parts = [f"by gcodemag {escape_value(version)}"]
    if map_name:
        parts.append(f"map {escape_value(map_name)}")
    parts.append(f"profile {escape_value(profile)}")
    if offset_mm is not None:
        x, y, z = round_offset(offset_mm)
        parts.append(f"offset X{x:+.{OFFSET_DECIMALS}f} Y{y:+.{OFFSET_DECIMALS}f} "
                     f"Z{z:+.{OFFSET_DECIMALS}f}")
    text = "; ".join(parts)
    return f"{text} ({note})" if note else text


def parse_header(raw: str, line: int = 1) -> Header | None:
    """The header on one line, or None when the line is not a gcodemag header.

    Fields are ``key value`` parts separated by ``"; "`` up to the note in parentheses; unknown
    parts are skipped, the first of a repeated key counts, and an offset that is not three signed
    decimals is taken as absent.
    """
    if raw[:1] == "\ufeff":  # a byte-order mark, which process keeps first in the file
        raw = raw[1:]
    if not raw.startswith(HEADER_PREFIX):
        return None
    body = raw[len(HEADER_PREFIX):].rstrip("\r\n")
    note = body.find(" (")
    if note >= 0:
        body = body[:note]
    fields: dict[str, str] = {}
    for part in body.split("; "):
        for key in _KEYS:
            if part.startswith(key + " ") and key not in fields:
                fields[key] = unescape_value(part[len(key) + 1:])
    offset = None
    m = _OFFSET.match(fields.get("offset", ""))
    if m:
        offset = (float(m[1]) + 0.0, float(m[2]) + 0.0, float(m[3]) + 0.0)
    return Header(line, fields.get("by gcodemag") or None, fields.get("map") or None,
                  fields.get("profile") or None, offset)


def find_header(lines: Iterable[str], scan: int = HEADER_SCAN_LINES) -> Header | None:
    """The first header among the first ``scan`` lines."""
    for k, raw in enumerate(lines):
        if k >= scan:
            break
        h = parse_header(raw, k + 1)
        if h is not None:
            return h
    return None
