"""Logical positions and their G92/G28 offsets: setting, homing, and the bound on where a move may go.

``pos`` is the logical X Y Z E (mm) and ``offset`` the machine - logical X Y Z (mm), both lists the
reader owns and these functions change in place.
"""

from __future__ import annotations

from ..errors import ParseError
from .lexer import _col_of
from .moves import MAX_E_MM, MAX_POSITION_MM

__all__ = ["check_range", "set_position", "home"]


def check_range(offset: list[float], nx: float, ny: float, nz: float, ne: float, words: dict[str, str],
                raw: str, line_no: int, file: str, letters: str = "XYZ") -> None:
    """A position no printer reaches is refused, as Klipper refuses a move out of its axes'
    range (klippy/toolhead.py move_error "Move out of range"). The bound keeps every length
    and time computed from positions finite (X1e308 to X-1e308 is an infinite move)."""
    ox, oy, oz = offset
    for letter, v in zip(letters + "E", (nx + ox, ny + oy, nz + oz, ne)):
        bound = MAX_E_MM if letter == "E" else MAX_POSITION_MM
        if abs(v) > bound:
            col = _col_of(raw, letter) if letter in words else 1
            raise ParseError(f"move out of range: {letter} reaches {v:.10g} mm (gcodemag takes "
                             f"positions within +-{bound:g} mm)", file=file, line=line_no,
                             col=col, source_line=raw)


def set_position(pos: list[float], offset: list[float], words: dict[str, str], unit_mm: float,
                 line_no: int, raw: str, file: str) -> None:
    """G92: the named axes (all four when none is named) take the given logical values; the
    machine position stays, so the X/Y/Z offsets change."""
    k = unit_mm
    if not words:  # bare G92: all axes to zero
        words = {"X": "0", "Y": "0", "Z": "0", "E": "0"}
    for letter in "XYZE":
        v = float(words.get(letter) or 0) * k
        bound = MAX_E_MM if letter == "E" else MAX_POSITION_MM
        if abs(v) > bound:
            raise ParseError(f"G92 {letter}{words[letter]}: out of range (gcodemag takes positions "
                             f"within +-{bound:g} mm)", file=file, line=line_no,
                             col=_col_of(raw, letter), source_line=raw)
    for axis, letter in enumerate("XYZ"):
        if letter in words:
            machine = pos[axis] + offset[axis]
            pos[axis] = float(words[letter] or 0) * k
            offset[axis] = machine - pos[axis]
    if "E" in words:
        pos[3] = float(words["E"] or 0) * k


def home(pos: list[float], offset: list[float], words: dict[str, str]) -> None:
    """G28: the named axes (all of X, Y, Z when none is named) go to machine 0, offsets cleared."""
    axes = [a for a in "XYZ" if a in words] or ["X", "Y", "Z"]
    for axis, letter in enumerate("XYZ"):
        if letter in axes:
            pos[axis] = 0.0
            offset[axis] = 0.0
