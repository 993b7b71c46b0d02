"""One exception root for everything gcodemag raises on purpose.

Every error a user can cause is a :class:`GcodemagError`; the CLI turns it into a message and an exit
code (2 for bad input) and never shows a traceback. Errors tied to a place in a file carry it, so the
message reads ``file:line:col: message`` followed by the offending line and a caret, like a compiler.
"""

from __future__ import annotations

__all__ = [
    "GcodemagError",
    "InputError",
    "ParseError",
    "MapError",
    "ProfileError",
    "CheckError",
    "StreamError",
]


class GcodemagError(Exception):
    """Root of all gcodemag errors. ``exit_code`` is what the CLI exits with."""

    exit_code = 2

    def __init__(self, message: str, *, file: str | None = None, line: int | None = None,
                 col: int | None = None, source_line: str | None = None) -> None:
        super().__init__(message)
        self.message = message
        self.file = file
        self.line = line
        self.col = col
        self.source_line = source_line

    def __str__(self) -> str:
        where = ""
        if self.file is not None:
            where = str(self.file)
            if self.line is not None:
                where += f":{self.line}"
                if self.col is not None:
                    where += f":{self.col}"
            where += ": "
        text = where + self.message
        if self.source_line is not None:
            shown = self.source_line.rstrip("\r\n")
            text += "\n    " + shown
            if self.col is not None:
                text += "\n    " + " " * (self.col - 1) + "^"
        return text


class InputError(GcodemagError):
    """A file that cannot be used at all (missing, binary G-code, already processed, ...)."""


class ParseError(GcodemagError):
    """A malformed G-code line; carries file:line:col."""


class MapError(GcodemagError):
    """A bad pole map; the message names the file, the region and the key."""


class ProfileError(GcodemagError):
    """A bad or unknown printer profile."""


class CheckError(GcodemagError):
    """Bad input to the simulator (e.g. an unreadable heating curve)."""


class StreamError(GcodemagError):
    """A streaming failure: port, protocol, printer reset, resend loop, timeout."""
