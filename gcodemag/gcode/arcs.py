"""G2/G3 arcs in the XY plane (helical in Z), as Marlin and Klipper read them: the centre and turns of
an arc line (I/J or R form, refused the way the firmware refuses it), and the arc's geometry."""

from __future__ import annotations

import math

import numpy as np

from ..errors import ParseError
from .lexer import _col_of

__all__ = ["arc_geometry", "arc_geometries", "arc_point", "arc_turns", "arc_centre", "check_on_circle",
           "MAX_ARC_P", "ARC_RADIUS_SLACK_MM"]

#: Marlin's bound on a G2/G3 P word (gcode/motion/G2_G3.cpp, ARC_P_CIRCLES).
MAX_ARC_P = 100
#: How far the end point's radius may differ from the start's (in the file's unit), plus 1e-6 of |cx|.
ARC_RADIUS_SLACK_MM = 0.05


def arc_geometry(x0, y0, x1, y1, cx, cy, clockwise: bool, turns: int = 0) -> tuple[float, float, float]:
    """(radius, start angle, signed sweep) of an XY arc; a zero sweep is a full circle."""
    r = math.hypot(x0 - cx, y0 - cy)
    a0 = math.atan2(y0 - cy, x0 - cx)
    a1 = math.atan2(y1 - cy, x1 - cx)
    sweep = a1 - a0
    if clockwise:
        if sweep >= -1e-12:
            sweep -= 2 * math.pi
        sweep -= 2 * math.pi * turns
    else:
        if sweep <= 1e-12:
            sweep += 2 * math.pi
        sweep += 2 * math.pi * turns
    return r, a0, sweep


def arc_geometries(rows: np.ndarray) -> np.ndarray:
    """(n, 4) radius, start angle, signed sweep over every turn and length (mm, helical) of arc
    move records (``MOVE_DTYPE`` rows with ``arc`` != 0), each exactly as :func:`arc_geometry` gives
    it (math.atan2 and math.hypot: numpy's may differ in the last bit)."""
    cols = [rows[k].tolist() for k in ("x0", "y0", "x1", "y1", "cx", "cy", "arc", "turns", "z0", "z1")]
    out = []
    atan2, hypot, turn = math.atan2, math.hypot, 2 * math.pi
    for x0, y0, x1, y1, cx, cy, arc, turns, z0, z1 in zip(*cols):  # arc_geometry, inlined
        r = hypot(x0 - cx, y0 - cy)
        a0 = atan2(y0 - cy, x0 - cx)
        sweep = atan2(y1 - cy, x1 - cx) - a0
        if arc == 2:
            if sweep >= -1e-12:
                sweep -= turn
            sweep -= turn * turns
        else:
            if sweep <= 1e-12:
                sweep += turn
            sweep += turn * turns
        out.append((r, a0, sweep, hypot(abs(sweep) * r, z1 - z0)))
    return np.array(out, dtype=np.float64).reshape(len(rows), 4)


def arc_point(cx, cy, r, a0, sweep, z0, z1, t):
    """Point(s) at fraction t of an arc (helical in Z). t may be an array."""
    a = a0 + sweep * np.asarray(t)
    z = z0 + (z1 - z0) * np.asarray(t)
    return np.stack([cx + r * np.cos(a), cy + r * np.sin(a), np.broadcast_to(z, np.shape(a))], axis=-1)


def arc_turns(motion: int, vals: dict[str, float], words: dict[str, str], raw: str, line_no: int,
              file: str) -> int:
    """The extra full turns of a G2/G3 line (its P word minus one)."""
    p_word = vals.get("P", 1.0)
    if not 0 <= p_word <= MAX_ARC_P:
        # Marlin (gcode/motion/G2_G3.cpp, ARC_P_CIRCLES) refuses P outside 0..100 with
        # STR_ERR_ARC_ARGS and moves nothing.
        raise ParseError(f"G{motion} P{words['P']}: the number of turns must be 0..{MAX_ARC_P}",
                         file=file, line=line_no, col=_col_of(raw, "P"), source_line=raw)
    return max(int(p_word) - 1, 0)


def arc_centre(motion: int, x: float, y: float, nx: float, ny: float, vals: dict[str, float],
               words: dict[str, str], unit_mm: float, raw: str, line_no: int,
               file: str) -> tuple[float, float]:
    """The logical centre of an arc from (x, y) to (nx, ny), lengths in mm; ``vals`` the line's
    numbers in the file's unit (``unit_mm`` mm each)."""
    k = unit_mm
    if "R" in vals:
        return _centre_from_radius(x, y, nx, ny, vals["R"] * k, motion == 2, raw, line_no, file, unit_mm=k)
    if "I" in vals or "J" in vals:
        if vals.get("I", 0.0) == 0.0 and vals.get("J", 0.0) == 0.0:
            # A zero centre offset is no arc: Marlin (gcode/motion/G2_G3.cpp: `if (arc_offset)
            # ... else SERIAL_ERROR_MSG(STR_ERR_ARC_ARGS)`) refuses it, as Klipper
            # (extras/gcode_arcs.py) refuses an arc without a usable I/J offset.
            raise ParseError(f"G{motion} with a zero I/J centre offset is not an arc",
                             file=file, line=line_no,
                             col=_col_of(raw, "I" if "I" in words else "J"), source_line=raw)
        return x + vals.get("I", 0.0) * k, y + vals.get("J", 0.0) * k
    raise ParseError(f"G{motion} needs I/J or R", file=file, line=line_no, col=1, source_line=raw)


def check_on_circle(x: float, y: float, nx: float, ny: float, cx: float, cy: float, unit_mm: float,
                    raw: str, line_no: int, file: str) -> None:
    """Refuse an arc whose end point is off the circle through its start (lengths in mm)."""
    k = unit_mm
    r0, r1 = math.hypot(x - cx, y - cy), math.hypot(nx - cx, ny - cy)
    if abs(r1 - r0) > ARC_RADIUS_SLACK_MM * k + 1e-6 * abs(cx):
        col = max(raw.find("I"), raw.find("R"), 0) + 1
        raise ParseError("arc end point is not on the arc's circle: radius "
                         f"{_length(r0, k)} at the start, {_length(r1, k)} at the end "
                         f"(they may differ by {_length(ARC_RADIUS_SLACK_MM * k, k)})",
                         file=file, line=line_no, col=col, source_line=raw)


def _length(v_mm: float, unit_mm: float) -> str:
    """A length for a message in the file's own units: ``0.5 in = 12.7 mm`` after G20, else ``12.7 mm``."""
    return f"{v_mm / unit_mm:.6g} in = {v_mm:.6g} mm" if unit_mm != 1.0 else f"{v_mm:.6g} mm"


def _centre_from_radius(x0, y0, x1, y1, r, clockwise, raw, line_no, file, *,
                        unit_mm: float = 1.0) -> tuple[float, float]:
    """Centre of an R-form arc (Marlin: negative R takes the long way round); lengths in mm,
    ``unit_mm`` the file's unit (25.4 after G20) for the messages."""
    dx, dy = x1 - x0, y1 - y0
    chord = math.hypot(dx, dy)
    if chord == 0.0:
        raise ParseError("an R-form arc cannot be a full circle", file=file, line=line_no,
                         col=raw.upper().find("R") + 1, source_line=raw)
    h2 = r * r - chord * chord / 4.0
    if h2 < -1e-9 * max(1.0, r * r):
        raise ParseError(f"arc radius {_length(abs(r), unit_mm)} is smaller than half the chord "
                         f"({_length(chord / 2, unit_mm)})",
                         file=file, line=line_no, col=raw.upper().find("R") + 1, source_line=raw)
    h = math.sqrt(max(h2, 0.0))
    mx, my = (x0 + x1) / 2.0, (y0 + y1) / 2.0
    ux, uy = -dy / chord, dx / chord  # left normal of the chord
    # The centre lies left of the chord for a short counter-clockwise arc, right for a short clockwise.
    sign = -1.0 if clockwise else 1.0
    if r < 0:
        sign = -sign
    return mx + sign * h * ux, my + sign * h * uy
