"""gcodemag's own marks in G-code: which lines it inserted, and the slicer's lines given back.

Every line gcodemag inserts ends in ``; gcodemag`` or ``; gcodemag: <why>`` (:data:`MARK`); the pieces of
a split move carry ``; gcodemag-split k/n`` and the first one the original line (``... of: <line>``);
``--annotate-moves`` appends ``; pole=N|S|off``. :func:`restore_lines` undoes all of it (``--reprocess``).
"""

from __future__ import annotations

from typing import Iterable

from .header import HEADER_PREFIX, MARK
from .writer import SPLIT_MARK, line_ending

__all__ = ["ANNOTATION", "SPLIT_MARK", "restore_lines", "is_marked", "is_ours", "annotated",
           "strip_annotation", "one_line"]

ANNOTATION = " ; pole="


def restore_lines(lines: Iterable[str]) -> tuple[list[str], int, bool]:
    """The slicer's lines of a processed file: coil lines and the header dropped, split moves
    rejoined from the original kept on their first piece, annotations removed. Returns (lines,
    number of lines dropped, whether the restored text ends without a final newline)."""
    kept: list[str] = []
    removed = 0
    no_newline = False
    for raw in lines:
        if MARK not in raw and ANNOTATION not in raw:
            kept.append(raw)
            continue
        if ANNOTATION in raw:
            raw = strip_annotation(raw)
        # A split piece's comment is its first one: a split mark further on (in a region name
        # quoted on a coil line, in a user's comment) restores nothing.
        pos = raw.find(";")
        if pos >= 0 and raw.startswith(SPLIT_MARK, pos):
            rest = raw[pos + len(SPLIT_MARK):]
            if rest.startswith("1/") and " of: " in rest:
                nl = line_ending(raw)
                body = rest[rest.index(" of: ") + 5:]
                kept.append(body[: len(body) - len(nl)] + nl if nl else body)
            else:
                removed += 1
                no_newline |= _end_without_newline(raw, kept)
            continue
        if MARK in raw and is_marked(raw):
            removed += 1
            no_newline |= _end_without_newline(raw, kept)
            continue
        kept.append(raw)
    return kept, removed, no_newline


def is_marked(raw: str) -> bool:
    """True for a line gcodemag inserted (coil command, dwell, header)."""
    return MARK in raw and (raw.startswith(HEADER_PREFIX) or raw.rstrip("\r\n").find(MARK) >= 0
                            and _inserted(raw))


def is_ours(raw: str) -> bool:
    """A line only gcodemag writes: its header, a split piece, or a command ending in
    ``; gcodemag: why`` or ``; gcodemag`` (a user's comment that merely mentions gcodemag is not)."""
    if raw.startswith(HEADER_PREFIX):
        return True
    body = raw.rstrip("\r\n")
    if body.endswith(MARK) or (MARK + ":") in body:
        return True
    pos = body.find(SPLIT_MARK)
    return pos >= 0 and body[pos + len(SPLIT_MARK):pos + len(SPLIT_MARK) + 1].isdigit()


def _inserted(raw: str) -> bool:
    # An inserted line is "<command> ; gcodemag..." or a pure "; gcodemag..." comment; a user's line
    # that merely mentions gcodemag in a comment has other text before it.
    pos = raw.find(MARK)
    tail = raw[pos + len(MARK):pos + len(MARK) + 1]
    return tail in (":", "", "\r", "\n", " ")


def _end_without_newline(removed: str, kept: list[str]) -> bool:
    """A removed line of ours without a line ending was the file's last: the input's last line had
    no newline either (``_finish`` writes it so), so the restored text ends without one (when that
    line is in this chunk; else ``_finish`` takes the newline off the output's end). True then."""
    if line_ending(removed):
        return False
    if kept:
        kept[-1] = kept[-1][: len(kept[-1]) - len(line_ending(kept[-1]))]
    return True


def annotated(raw: str, pol: str) -> str:
    nl = line_ending(raw)
    return raw[: len(raw) - len(nl)] + ANNOTATION + pol + nl


def strip_annotation(raw: str) -> str:
    nl = line_ending(raw)
    pos = raw.rfind(ANNOTATION)
    return raw[:pos] + nl


def one_line(text: str) -> str:
    """Text for a comment: control characters and line/paragraph separators escaped
    (``\\n``, ``\\x0b``, ``\\u2028``), so it can never become a line of its own."""
    if text.isprintable():
        return text
    return "".join(c if c.isprintable() or c == " " else c.encode("unicode_escape").decode("ascii")
                   for c in text)
