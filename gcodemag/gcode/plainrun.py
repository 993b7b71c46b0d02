"""Reading a run of plain motion lines at once, with numpy: the bulk of every file.

A plain line is ``G0``/``G1`` with X Y Z E F words, or ``G2``/``G3`` with X Y Z E F I J words (an
ArcWelder file is mostly those), with plain numbers and no comment. The reader hands over
each run of them (other lines between that change no motion state, such as M codes and comments, are
blanked out); any line that is not plain after all makes the run return None, and the reader then
reads the run line by line, where the errors are worded.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .arcs import ARC_RADIUS_SLACK_MM
from .moves import MAX_E_MM, MAX_POSITION_MM, MOVE_DTYPE, Kind

if TYPE_CHECKING:
    from .reader import GcodeReader

__all__ = ["read_plain_run"]

# Plain motion lines hold only G0..G3 and X Y Z E F I J words with plain numbers; anything else (a
# letter without a number, exponents, nan, checksums, lower case, R and P words) sends the run to the
# careful path.
_PLAIN_BYTES = b"GXYZEFIJ0123456789. -\r\n"
_NUMBER_BYTES = b"0123456789.- \r"
_LETTERS = b"XYZEFIJ"
_COLUMN_OF = np.full(256, len(_LETTERS), dtype=np.int64)  # table row of each word letter
for _k, _c in enumerate(_LETTERS):
    _COLUMN_OF[_c] = _k
_LETTERS_TO_SPACE = bytes.maketrans(b"G" + _LETTERS + b"\n\r", b" " * (len(_LETTERS) + 3))
_MODAL = 5  # X Y Z E F hold from line to line; I J belong to their line


def read_plain_run(reader: GcodeReader, text: str, lines: list[str], run: np.ndarray,
                   feature_at: list[tuple[int, int]], start_feature: int, first: int) -> np.ndarray | None:
    """Records of the plain motion lines ``lines[run]`` (``text``: their code, joined), read at once; the
    reader's position, feed and motion mode move past them. None (nothing changed) if a line is not
    plain: the reader then reads them one by one."""
    if reader.inch or not reader.vectorised or not text.isascii():
        return None
    raw = text.encode("ascii")
    if raw.translate(None, _PLAIN_BYTES):
        return None
    if not raw.endswith(b"\n"):
        raw += b"\n"
    arcs = b"G2 " in raw or b"G3 " in raw
    if arcs:  # each line's motion code, the digit after the G that starts it
        buf = np.frombuffer(raw, dtype=np.uint8)
        starts = np.flatnonzero(buf == 10)[:-1] + 1
        motion = np.concatenate((buf[1:2], buf[starts + 1])).astype(np.int8) - ord("0")
    # The command word goes, so only the axis words are parsed. A G word later in a line goes too:
    # the lexer takes it for a word, and the reader uses no G word.
    raw = raw.replace(b"G1 ", b"   ").replace(b"G0 ", b"   ")
    if arcs:
        raw = raw.replace(b"G2 ", b"   ").replace(b"G3 ", b"   ")
    if b"G" in raw:
        return None
    # Letters and numbers apart, in C: the letters (and line ends) as byte codes, the numbers
    # split out and parsed by numpy (correctly rounded, as float() would). One number per
    # letter, in order, proves every word is letter + number.
    codes = np.frombuffer(raw.translate(None, _NUMBER_BYTES), dtype=np.uint8)
    try:  # unreadable numbers ("1..2", "-", "1-2") raise and take the careful path
        vals = np.array(raw.translate(_LETTERS_TO_SPACE).split(), dtype=np.float64)
    except ValueError:
        return None
    if not np.isfinite(vals).all():
        return None  # 400 digits make an infinite float: the lexer refuses it, with a column
    ends = codes == 10
    words = ~ends
    tags = codes[words]
    if len(vals) != len(tags):
        return None
    n = len(codes) - len(tags)
    if n != len(run):
        return None
    line_of = np.cumsum(ends)[words]
    x, y, z, e = reader.pos
    rel, rel_e = reader.rel_xyz, reader.rel_e
    # One table, a row per letter, a column per line (column 0: the state before the run); words
    # scattered in with one assignment, absent words NaN.
    table = np.full((len(_LETTERS) + 1, n + 1), np.nan)
    table[:_MODAL, 0] = (x, y, z, e, np.nan)
    table[_COLUMN_OF[tags], line_of + 1] = vals
    if (table[4] <= 0).any():
        return None  # F0 or a negative F: the careful path follows the firmware's rule
    relative = (rel, rel, rel, rel_e, False)
    steps = np.arange(n + 1)
    for k in range(_MODAL):
        col = table[k]
        if relative[k]:  # summed in order from the start, exactly as move after move would
            table[k] = np.cumsum(np.nan_to_num(col))
        else:  # modal words: the last value given holds (forward fill)
            missing = np.isnan(col)
            if missing.any():
                last = np.where(missing, 0, steps)
                np.maximum.accumulate(last, out=last)
                table[k] = col[last]
    nx, ny, nz, ne = table[0, 1:], table[1, 1:], table[2, 1:], table[3, 1:]
    ox, oy, oz = reader.offset
    if (max(np.abs(nx + ox).max(), np.abs(ny + oy).max(), np.abs(nz + oz).max()) > MAX_POSITION_MM
            or np.abs(ne).max() > MAX_E_MM):
        return None  # out of range: the careful path names the line and the word
    px, py, pz, pe = table[0, :-1], table[1, :-1], table[2, :-1], table[3, :-1]
    fcol = table[4, 1:]
    feed = np.where(np.isnan(fcol), reader.feed_mm_s, fcol / 60.0)
    de = ne - pe
    moved = (nx != px) | (ny != py) | (nz != pz)
    if arcs:
        arc = motion >= 2
        centre = _arc_centres(table, arc, px, py, nx, ny, reader.offset)
        if centre is None:
            return None
        moved |= arc  # an arc back to its start is a full circle
    kind = np.where(moved, np.where(de > 0, Kind.EXTRUDE, np.where(de < 0, Kind.WIPE, Kind.TRAVEL)),
                    np.where(de > 0, Kind.UNRETRACT, np.where(de < 0, Kind.RETRACT, -1)))
    reader.pos = [float(nx[-1]), float(ny[-1]), float(nz[-1]), float(ne[-1])]
    reader.feed_mm_s = float(feed[-1])
    reader.motion = int(motion[-1]) if arcs else 1 if lines[run[-1]][1] == "1" else 0
    keep = kind >= 0
    idx = run
    out = np.zeros(int(keep.sum()), dtype=MOVE_DTYPE)
    out["idx"] = idx[keep]
    out["line"] = out["idx"] + first
    out["kind"] = kind[keep]
    out["flags"] = reader._flags()
    if feature_at:
        change_idx = np.array([i for i, _ in feature_at])
        change_val = np.array([start_feature] + [f for _, f in feature_at])
        out["feature"] = change_val[np.searchsorted(change_idx, out["idx"], side="right")]
    else:
        out["feature"] = start_feature
    out["x0"], out["y0"], out["z0"] = px[keep] + ox, py[keep] + oy, pz[keep] + oz
    out["x1"], out["y1"], out["z1"] = nx[keep] + ox, ny[keep] + oy, nz[keep] + oz
    out["e_mm"] = de[keep]
    out["e0"] = pe[keep]
    out["feed_mm_s"] = feed[keep]
    out["tool"] = reader.tool
    if arcs:
        out["arc"] = np.where(arc, motion, 0)[keep]
        out["cx"] = np.where(arc, centre[0] + ox, 0.0)[keep]
        out["cy"] = np.where(arc, centre[1] + oy, 0.0)[keep]
    return out


def _arc_centres(table, arc, px, py, nx, ny, offset):
    """The logical centres (cx, cy) of the I/J arcs among the run's lines (``arc`` marks them; other
    lines get their start point), or None if one is refused or too close to being refused to tell
    here: the careful path (``arcs.arc_centre``, ``check_on_circle``) then reads it and words the error."""
    i_mm = table[_LETTERS.index(b"I"), 1:]
    j_mm = table[_LETTERS.index(b"J"), 1:]
    i_mm = np.where(arc, np.nan_to_num(i_mm), 0.0)
    j_mm = np.where(arc, np.nan_to_num(j_mm), 0.0)
    if ((i_mm == 0.0) & (j_mm == 0.0) & arc).any():
        return None  # no centre offset: no arc (or an R form, which is no plain line)
    cx, cy = px + i_mm, py + j_mm
    ox, oy, oz = offset
    if max(np.abs(cx + ox).max(), np.abs(cy + oy).max(), abs(oz)) > MAX_POSITION_MM:
        return None
    # The end point must be on the start's circle. np.hypot and math.hypot may differ in the last
    # bit: a radius difference within 1e-12 of the bound is left to the careful path to judge.
    slack_mm = ARC_RADIUS_SLACK_MM + 1e-6 * np.abs(cx)
    r0, r1 = np.hypot(px - cx, py - cy), np.hypot(nx - cx, ny - cy)
    if (np.abs(r1 - r0)[arc] > slack_mm[arc] - 1e-12 * np.maximum(1.0, r0[arc])).any():
        return None
    return cx, cy
