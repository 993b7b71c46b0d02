"""Lines on the wire of the Marlin host protocol: numbering, XOR checksums, the firmware's line limit.

Pure functions of their arguments (no I/O, nothing outside the standard library and
:mod:`gcodemag.gcode.lexer`). What a line *means* is read by the lexer; this module only frames it.
"""

from __future__ import annotations

from gcodemag.errors import StreamError
from gcodemag.gcode.lexer import strip_comments

__all__ = ["HANDSHAKE_COMMAND", "POLL_COMMAND", "checksum", "command_text", "format_numbered",
           "format_plain", "check_line_length"]

HANDSHAKE_COMMAND = "M110 N0"
POLL_COMMAND = "M105"


def checksum(data: bytes) -> int:
    """XOR of all bytes, as Marlin computes it over everything before ``*``.

    Examples
    --------
    >>> checksum(b"N0 M110 N0")
    125
    """
    cs = 0
    for byte in data:
        cs ^= byte
    return cs


def command_text(line: str) -> str:
    """The command part of a G-code line, as it goes on the wire: no ``;`` or ``( )`` comment, no
    surrounding whitespace or CR/LF (a line that held a ``( )`` comment has its spaces collapsed).

    Examples
    --------
    >>> command_text("G1 X10 ; move\\r\\n")
    'G1 X10'
    >>> command_text("G1 X10 (edge) Y5")
    'G1 X10 Y5'
    """
    code = strip_comments(line)
    if "(" in line.partition(";")[0]:
        return " ".join(code.split())  # no double space where the comment was
    return code.strip()


def format_numbered(n: int, command: str) -> bytes:
    """``N<n> <command>*<checksum>\\n`` encoded as UTF-8.

    Examples
    --------
    >>> format_numbered(0, "M110 N0")
    b'N0 M110 N0*125\\n'
    """
    body = f"N{n} {command}".encode()
    return body + b"*%d\n" % checksum(body)


def format_plain(command: str) -> bytes:
    """An unnumbered line, as sent to Klipper or as a best-effort raw command."""
    return command.encode() + b"\n"


def check_line_length(wire: bytes, max_line_bytes: int, command: str) -> None:
    """Raise :class:`StreamError` when a formatted line does not fit the firmware's command buffer.

    Marlin keeps ``MAX_CMD_SIZE - 1`` characters of a line (the last byte is the terminator) and drops
    the rest, so a longer line loses its checksum and would be rejected forever.
    """
    size = len(wire) - 1  # without the newline
    if size > max_line_bytes - 1:
        raise StreamError(
            f"line too long for the firmware: {size} bytes on the wire, the limit is "
            f"{max_line_bytes - 1} (max_line_bytes {max_line_bytes}): {command!r}")
