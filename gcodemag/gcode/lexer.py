"""G-code text -> words, with no machine state.

A line is ``[N<n>] <code> <word>... [*<checksum>] [; comment]`` where comments may also be in parentheses.
The lexer is strict where a firmware would be surprised (``G1 X1..2``, ``G1 Xnan``, ``G1 X`` are errors
with a column) and lenient where slicers are (``G1X10Y5``, lower-case letters, ``E.5``).

Commands whose parameters are free text (``M117 Hello``, ``M118``, ``M23 file.gco``) and Klipper-style
extended commands (``SET_VELOCITY_LIMIT ACCEL=500``) are returned with ``words`` left unparsed.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

from ..errors import ParseError

__all__ = ["Words", "split_comment", "strip_comments", "command_word", "lex", "number_decimals",
           "TEXT_COMMANDS"]

#: Commands whose arguments are text, not letter+number words.
TEXT_COMMANDS = frozenset({"M23", "M28", "M30", "M32", "M33", "M117", "M118", "M928", "M16", "M808"})

_MOTION_CODES = frozenset({"G0", "G1", "G2", "G3"})
_DIGITS = frozenset("0123456789")
_LETTERS = frozenset("ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz")
_WORD_RE = re.compile(r"\s*([A-Za-z])\s*([^A-Za-z\s;(]*)")


@dataclass(frozen=True, slots=True)
class Words:
    """One lexed line: ``code`` like ``"G1"`` (upper-case, leading zeros dropped) or ``None``.

    ``words`` maps an upper-case letter to its number text exactly as written (``"-.5"``), so a writer
    can reproduce the input's precision. ``extended`` is True for Klipper-style commands.
    """

    code: str | None
    words: dict[str, str]
    extended: bool = False
    unparsed: bool = False


def strip_comments(raw: str) -> str:
    """The line without its ``;`` and ``( )`` comments (an unclosed ``(`` runs to the end of the line).

    >>> strip_comments("G1 X10 (edge) Y5 ; move")
    'G1 X10   Y5 '
    """
    semi = raw.find(";")
    code = raw if semi < 0 else raw[:semi]
    if "(" in code:
        code = _strip_parens(code)
    return code


def split_comment(raw: str) -> str:
    """Return the code part of a line, without ``;`` and ``( )`` comments, N word and checksum."""
    code = strip_comments(raw)
    star = code.find("*")
    if star >= 0:
        code = code[:star]
    return code


def _strip_parens(code: str) -> str:
    """``code`` with each ``( )`` comment replaced by a space, nested parentheses counted.

    Skeinforge writes its settings as ``(<setting> carve Layer_Height_(mm): 0.4 </setting>)``.
    Marlin with PAREN_COMMENTS (gcode/queue.cpp, ``process_stream_char``, state PS_PAREN) and
    RepRapFirmware in CNC mode (GCodeBuffer/StringParser.cpp, ``parsingBracketedComment``) end a
    comment at its first ``)``; the rest of such a line holds no command, so the firmware skips it
    (Marlin without PAREN_COMMENTS skips the whole line as an unknown command). Counting the nesting
    gives the same effect, a line that does nothing, instead of an error on ``: 0.4``. An unclosed
    ``(`` runs to the end of the line, as in the firmware.
    """
    out: list[str] = []
    depth = 0
    start = 0
    for k, c in enumerate(code):
        if c == "(":
            if depth == 0:
                out.append(code[start:k])
            depth += 1
        elif c == ")" and depth:
            depth -= 1
            if depth == 0:
                out.append(" ")
                start = k + 1
    if depth == 0:
        out.append(code[start:])
    else:
        out.append(" ")
    return "".join(out)


def command_word(raw: str) -> str:
    """The command a line holds, named as :func:`lex` names it (``g01 x1`` -> ``G1``, ``set_pin`` ->
    ``SET_PIN``), without reading its words: never raises. Comments, a leading ``N`` word and the
    checksum are skipped; ``""`` for a line with no command.

    >>> command_word("(wait) g004 P500 ; dwell")
    'G4'
    """
    parts = split_comment(raw).split()
    if parts and parts[0][:1] in "Nn" and _is_digits(parts[0][1:]):
        parts = parts[1:]
    if not parts:
        return ""
    head = parts[0]
    letter = head[:1].upper()
    if "_" in head or letter not in "GMTD" or (len(head) > 1 and head[1:2].isalpha()):
        return head.upper()
    number, _ = _split_head(head)
    if not _is_plain_number(number):
        return head.upper()
    return letter + _canonical_number(number)


def number_decimals(text: str) -> int:
    """Digits after the decimal point in a number as written: ``"1.50"`` -> 2, ``"3"`` -> 0."""
    dot = text.find(".")
    return 0 if dot < 0 else len(text) - dot - 1


def _bad(message: str, raw: str, col: int, file: str | None, line_no: int | None) -> ParseError:
    return ParseError(message, file=file, line=line_no, col=col, source_line=raw)


def _check_number(letter: str, text: str, raw: str, file, line_no) -> None:
    if _is_plain_number(text) and (len(text) <= _LONGEST_FINITE or math.isfinite(float(text))):
        return
    col = _col_of(raw, letter + text)
    if not text:
        raise _bad(f"word '{letter}' has no number", raw, col, file, line_no)
    try:
        value = float(text)
    except ValueError:
        raise _bad(f"malformed number '{text}' in word '{letter}{text}'", raw, col, file, line_no) from None
    if not math.isfinite(value):
        raise _bad(f"number '{text}' in word '{letter}{text}' is not finite", raw, col, file, line_no)
    raise _bad(f"malformed number '{text}' in word '{letter}{text}'", raw, col, file, line_no)


#: Plain digits this long or shorter are always a finite float (1e308 is the largest double);
#: longer ones ("X" and 400 nines) may be infinite.
_LONGEST_FINITE = 300


def _col_of(raw: str, token: str) -> int:
    pos = raw.find(token)
    if pos < 0:
        pos = raw.upper().find(token.upper())
    return (pos if pos >= 0 else 0) + 1


def lex(raw: str, *, file: str | None = None, line_no: int | None = None) -> Words:
    """Lex one line. Raises :class:`ParseError` (with column) on malformed words.

    >>> lex("G1 X10 Y-.5 E0.1234 ; perimeter").words
    {'X': '10', 'Y': '-.5', 'E': '0.1234'}
    """
    code = split_comment(raw)
    known = _SEEN.get(code)
    if known is not None:  # a line met before (a processed file's coil commands, by the thousand)
        return Words(known.code, dict(known.words), known.extended, known.unparsed)
    out = _lex_code(code, raw, file, line_no)
    if out.code is not None and out.code[:1] == "M":
        if len(_SEEN) >= _SEEN_MAX:
            _SEEN.clear()
        _SEEN[code] = out
        out = Words(out.code, dict(out.words), out.extended, out.unparsed)
    return out


#: M-code lines lexed so far, by their code text (errors are never remembered; callers get a copy
#: of the words). Bounded: cleared when full.
_SEEN: dict[str, Words] = {}
_SEEN_MAX = 4096


def _lex_code(code: str, raw: str, file, line_no) -> Words:
    parts = code.split()
    if not parts:
        return Words(None, {})
    head = parts[0]
    if head[:1] in "Nn" and _is_digits(head[1:]):  # line number word
        parts = parts[1:]
        if not parts:
            return Words(None, {})
        head = parts[0]
    if "_" in head or (len(head) > 1 and head[1:2].isalpha()):
        # Klipper/RRF-style extended command (SET_PIN, EXCLUDE_OBJECT_START, M98?): pass through.
        return Words(head.upper(), {}, extended=True)
    letter = head[:1].upper()
    if letter not in "GMTD":
        # A bare parameter line ("X10 Y5" after a modal G1) is legal G-code; keep words, no code.
        return Words(None, _words(" ".join(parts), raw, file, line_no))
    number, rest = _split_head(head)
    if not number:
        raise _bad(f"command '{head}' has no number", raw, _col_of(raw, head), file, line_no)
    if letter == "T":
        return Words("T" + number, {})
    canonical = letter + _canonical_number(number)
    tail = head[len(letter) + len(number):] + (" " + " ".join(parts[1:]) if len(parts) > 1 else "")
    if canonical in TEXT_COMMANDS or not tail.strip():
        return Words(canonical, {})
    if canonical in _MOTION_CODES:
        return Words(canonical, _words(tail, raw, file, line_no))
    if letter == "G":
        # Other G codes take bare axis letters ("G28 X", "G92 E"): a word may have no number.
        return Words(canonical, _words(tail, raw, file, line_no, allow_empty=True))
    # M codes carry vendor dialects (RRF's quoted strings, Marlin's M486 A<name>): a word we cannot
    # read is left as text; the reader asks for numbers it needs through `number()`, which is strict.
    try:
        return Words(canonical, _words(tail, raw, file, line_no))
    except ParseError:
        return Words(canonical, {}, unparsed=True)


def _split_head(head: str) -> tuple[str, str]:
    i = 1
    while i < len(head) and (head[i] in _DIGITS or head[i] == "."):
        i += 1
    return head[1:i], head[i:]


def _canonical_number(number: str) -> str:
    if "." in number:
        whole, frac = number.split(".", 1)
        return str(int(whole or "0")) + "." + frac
    return str(int(number))


def _is_digits(text: str) -> bool:
    # str.isdigit() also accepts "²" and other Unicode digits, which int() and float() refuse.
    return text.isascii() and text.isdigit()


def _is_plain_number(text: str) -> bool:
    body = text[1:] if text[:1] in "+-" else text
    return _is_digits(body.replace(".", "", 1))


def _words(text: str, raw: str, file, line_no, allow_empty: bool = False) -> dict[str, str]:
    words: dict[str, str] = {}
    for w in text.split():  # fast path: space-separated words, plain numbers
        if (len(w) < 2 or len(w) > _LONGEST_FINITE or w[0] not in _LETTERS
                or not _is_plain_number(w[1:])):
            break
        words[w[0].upper()] = w[1:]
    else:
        return words
    words = {}
    pos = 0
    stripped = text.rstrip()
    while pos < len(stripped):
        m = _WORD_RE.match(stripped, pos)
        if not m or m.end() == pos:
            rest = stripped[pos:].strip()
            raise _bad(f"unexpected text '{rest}'", raw, _col_of(raw, rest[:8]), file, line_no)
        letter, number = m.group(1).upper(), m.group(2)
        after = stripped[m.end():m.end() + 3].lower()
        if not number and after in ("nan", "inf"):
            raise _bad(f"number '{after}' in word '{letter}{after}' is not finite", raw,
                       _col_of(raw, m.group(1) + stripped[m.end():m.end() + 3]), file, line_no)
        if number or not allow_empty:
            _check_number(letter, number, raw, file, line_no)
        words[letter] = number
        pos = m.end()
    return words
