"""Input lines -> commands to send, with the layer each one belongs to.

Layers are read from slicer comments before they are stripped, with the comment table every reader
uses (:data:`gcodemag.gcode.features.LAYER_PREFIXES` and ``LAYER_Z_PREFIXES``: ``;LAYER_CHANGE``,
``;LAYER:n``, ``; CHANGE_LAYER``, ``;Z:``...). Layer indices are 0-based: the first layer is 0.

The input is consumed lazily, so a generator (on-the-fly processing) works as well as a file.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass

from gcodemag.errors import StreamError
from gcodemag.gcode.features import LAYER_PREFIXES, layer_number, layer_z_mm
from gcodemag.gcode.header import HEADER_SCAN_LINES, Header, parse_header
from gcodemag.stream.wire import check_line_length, command_text, format_numbered, format_plain

__all__ = ["SourceLine", "LayerTracker", "ScanResult", "iter_commands", "scan"]


@dataclass(frozen=True, slots=True)
class SourceLine:
    """One command to send.

    Attributes
    ----------
    index : int
        0-based index of the line in the input (comment and blank lines count).
    command : str
        The command without comment or surrounding whitespace (never empty).
    layer : int or None
        0-based layer index, None before the first layer comment.
    z_mm : float or None
        Layer height from ``;Z:``-style comments, None if the slicer wrote none.
    bytes_end : int
        Input bytes up to and including this line (for byte-proportional progress).
    raw : str
        The input line as read, for error messages.
    """

    index: int
    command: str
    layer: int | None
    z_mm: float | None
    bytes_end: int
    raw: str


class LayerTracker:
    """Follows layer comments line by line.

    A ``;LAYER_CHANGE`` right after a ``;LAYER:n`` (or the reverse) with no command in between counts
    once, so files carrying both styles are not double counted.
    """

    def __init__(self) -> None:
        self.layer: int | None = None
        self.z_mm: float | None = None
        self._marked_since_command = False

    def see_comment(self, stripped: str) -> None:
        """Update from a line that starts with ``;``."""
        if stripped.startswith(LAYER_PREFIXES):
            number = layer_number(stripped)
            if number is not None:
                self.layer = number
            elif not self._marked_since_command:
                self.layer = 0 if self.layer is None else self.layer + 1
            self._marked_since_command = True
            return
        z_mm = layer_z_mm(stripped)
        if z_mm is not None:
            self.z_mm = z_mm

    def see_command(self) -> None:
        self._marked_since_command = False


def iter_commands(lines: Iterable[str]) -> Iterator[SourceLine]:
    """Yield every line that carries a command, with its layer; comments and blank lines are dropped.

    Examples
    --------
    >>> [(s.command, s.layer) for s in iter_commands([";LAYER:0", "G1 X1 ; a", "", ";LAYER:1", "G1 X2"])]
    [('G1 X1', 0), ('G1 X2', 1)]
    """
    layers = LayerTracker()
    done_bytes = 0
    for index, raw in enumerate(lines):
        done_bytes += len(raw.encode()) + (0 if raw.endswith("\n") else 1)
        stripped = raw.strip()
        if stripped.startswith(";"):
            layers.see_comment(stripped)
            continue
        command = command_text(raw)
        if not command:
            continue
        layers.see_command()
        yield SourceLine(index, command, layers.layer, layers.z_mm, done_bytes, raw)


@dataclass(frozen=True, slots=True)
class ScanResult:
    """What a pass over the whole input found: counts for progress, no errors."""

    commands: int
    lines: int
    total_bytes: int
    layers: int | None
    header: Header | None = None  # the ``; gcodemag-processed`` header, when the file has one


def scan(lines: Iterable[str], *, dialect: str = "marlin", max_line_bytes: int = 96,
         file: str | None = None, extra_lines: int = 1000, coil=None) -> ScanResult:
    """Check that every command fits the firmware's command size before anything is sent.

    Parameters
    ----------
    lines : iterable of str
        The input (read once, not kept).
    dialect, max_line_bytes
        As for the streamer.
    file : str, optional
        Name used in error messages.
    extra_lines : int
        Head room for line numbers taken by polls and safety lines (a number's digits count).
    coil : CoilTracker, optional
        Fed every command, so that the caller learns whether the file holds coil commands.

    Raises
    ------
    StreamError
        For the first command that would not fit, with its file, line and text.
    """
    seen = {"lines": 0, "bytes": 0}
    header: list[Header] = []

    def counted(it):  # the whole input, comments and trailing lines included
        for raw in it:
            if not header and seen["lines"] < HEADER_SCAN_LINES:
                found = parse_header(raw, seen["lines"] + 1)
                if found is not None:
                    header.append(found)
            seen["lines"] += 1
            seen["bytes"] += len(raw.encode()) + (0 if raw.endswith("\n") else 1)
            yield raw

    count = 0
    last_layer = None
    for src in iter_commands(counted(lines)):
        count += 1
        n = count + extra_lines  # its line number can only be smaller than this
        wire = format_numbered(n, src.command) if dialect == "marlin" else format_plain(src.command)
        try:
            check_line_length(wire, max_line_bytes, src.command)
        except StreamError as err:
            raise StreamError(err.message, file=file, line=src.index + 1, source_line=src.raw) from None
        if src.layer is not None:
            last_layer = src.layer
        if coil is not None:
            coil.feed(src.command)
    n_lines, total = seen["lines"], seen["bytes"]
    return ScanResult(count, n_lines, total, None if last_layer is None else last_layer + 1,
                      header[0] if header else None)
