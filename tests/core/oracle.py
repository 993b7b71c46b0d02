"""An independent reading of G-code for the tests.

Deliberately written apart from gcodemag's lexer, reader and splitter (one regular expression over
the text, numpy arrays, no gcodemag import): it reads every move, tracks position, E and the coil
state from the profile's command lines, and gives every extruded piece with the coil state in
effect. Tests then evaluate the pole map at points inside each piece and compare.

Only the text is read per line (comment cut, upper case, first word); numbers are read by one
``re.findall`` over all move lines, and the modal state (G90/G91, M82/M83, G92) is resolved with
cumulative sums, so reading a 2 MB file costs a fraction of a second.
"""

from __future__ import annotations

import pathlib
import re
from dataclasses import dataclass

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[2]
SAMPLES = ROOT / "samples"
CORPUS = ROOT / "tests" / "corpus"  # copied from the shared corpus, with its README (licences)

MOVES = ("G0", "G1", "G2", "G3")
AXES = "XYZEIJR"
_COLUMN = {a: k for k, a in enumerate(AXES)}
# One token per word we need, or a line break (so the tokens can be counted per line).
_TOKEN = re.compile(r"([XYZEIJR])([-+]?(?:\d+\.?\d*|\.\d+))|\n")
# Lines gcodemag inserts end their command with "; gcodemag" or "; gcodemag: why"; its header
# starts "; gcodemag-processed ". (A user's comment that mentions gcodemag is not one.)
_INSERTED = re.compile(r"; gcodemag(?::.*)?$|^; gcodemag-processed ")
_ANNOTATION = re.compile(r" ; pole=(?:N|S|off)(?=\r?\n?$)")  # --annotate-moves, at the line's end
_PIECE = re.compile(r" ; gcodemag-split (\d+)/(\d+)(?: of: (.*))?$")


@dataclass
class Moves:
    """Every motion line of a program (G0-G3), in file order, as arrays.

    start, end: (n, 3) mm; de: (n,) mm of filament; state: (n,) coil state ("N"/"S"/"off");
    centre: (n, 2) arc centre (NaN for a straight move); cw: (n,) bool (G2); line_no: (n,) 1-based.
    """

    start: np.ndarray
    end: np.ndarray
    de: np.ndarray
    state: np.ndarray
    centre: np.ndarray
    cw: np.ndarray
    line_no: np.ndarray

    @property
    def extruding(self) -> np.ndarray:
        """Mask of the extruded pieces: E advanced and the nozzle moved."""
        return (self.de > 0) & np.any(self.start != self.end, axis=1)

    def take(self, mask) -> "Moves":
        return Moves(*(getattr(self, f)[mask] for f in self.__dataclass_fields__))

    def __len__(self) -> int:
        return len(self.de)


def _anchored(val: np.ndarray, absolute: np.ndarray, relative: np.ndarray) -> np.ndarray:
    """Modal position after each event: the last absolute value plus the relative steps since.

    val: (n,) numbers (NaN where the word is absent); absolute/relative: which events set / add.
    """
    n = len(val)
    step = np.where(relative, val, 0.0)
    csum = np.cumsum(step)
    last = np.maximum.accumulate(np.where(absolute, np.arange(n), -1))
    k = np.maximum(last, 0)
    # (csum - csum[k]) is exactly 0 between absolute values with no relative step between
    return np.where(last >= 0, val[k] + (csum - csum[k]), csum)


def read_moves(text: str, coil_lines: dict[str, list[str]]) -> Moves:
    """Read the motion of a program.

    coil_lines: polarity -> the exact command lines (the state changes on the last one).
    G90/G91 set XYZ (and E, unless an M82/M83 came first) absolute/relative; G92 sets E.
    G2/G3 arcs take I/J, or R (the centre on the left of the chord for G3 and R > 0, as Marlin's
    G2_G3.cpp computes it).
    """
    codes = [ln.split(";", 1)[0].strip().upper() for ln in text.splitlines()]
    coil_of = {cmds[-1].upper(): pol for pol, cmds in coil_lines.items()}
    heads = [c.split(None, 1)[0] if c else "" for c in codes]
    ev = [i for i, h in enumerate(heads) if h in MOVES or h == "G92"]
    n = len(ev)
    ev_idx = np.array(ev, dtype=np.int64)

    # the modes in force at each line: a short loop over the lines that change one
    mode_at, rel_xyz, rel_e = [0], [False], [False]
    e_forced = False
    for i, h in enumerate(heads):
        if h in ("G90", "G91", "M82", "M83"):
            r, re_ = rel_xyz[-1], rel_e[-1]
            if h in ("G90", "G91"):
                r = h == "G91"
                if not e_forced:
                    re_ = r
            else:
                re_, e_forced = h == "M83", True
            mode_at.append(i)
            rel_xyz.append(r)
            rel_e.append(re_)
    m = np.searchsorted(np.array(mode_at), ev_idx, side="right") - 1
    rel = np.array(rel_xyz)[m]
    rel_ext = np.array(rel_e)[m]

    coil_idx = [i for i, c in enumerate(codes) if c in coil_of]
    states = np.array(["off"] + [coil_of[codes[i]] for i in coil_idx])
    state = states[np.searchsorted(np.array(coil_idx, dtype=np.int64), ev_idx, side="left")]

    # numbers: one pass over the move lines (the first word, "G1", is skipped: no token for G)
    body = "\n".join(codes[i][len(heads[i]):] for i in ev) + "\n"
    tokens = _TOKEN.findall(body)
    letter = np.array([_COLUMN.get(t[0], -1) for t in tokens], dtype=np.int64)
    is_word = letter >= 0
    row = np.cumsum(~is_word) - (~is_word)  # event index of each token: line breaks before it
    vals = np.full((n, len(AXES)), np.nan)
    num = np.array([t[1] for t in tokens if t[0]], dtype=float)
    vals[row[is_word], letter[is_word]] = num  # a repeated word: the last one counts

    g92 = np.array([heads[i] == "G92" for i in ev], dtype=bool)
    pos = np.zeros((n, 4))
    for a in range(4):  # X Y Z E
        v = vals[:, a]
        has = ~np.isnan(v)
        r = rel_ext if a == 3 else rel
        # G92 sets E only (the old oracle's rule: G92 X/Y/Z are not tracked)
        setter = has & (~r | g92) if a == 3 else has & ~r & ~g92
        adder = has & r & ~g92
        pos[:, a] = _anchored(np.where(has, v, 0.0), setter, adder)
    prev = np.vstack([np.zeros((1, 4)), pos[:-1]])
    e_step = np.where(~np.isnan(vals[:, 3]) & rel_ext & ~g92, vals[:, 3], pos[:, 3] - prev[:, 3])
    mv = ~g92
    start, end = prev[mv, :3], pos[mv, :3]
    de = np.where(np.isnan(vals[mv, 3]), 0.0, e_step[mv])
    heads_mv = [heads[i] for i in ev if heads[i] != "G92"]
    arc = np.array([h in ("G2", "G3") for h in heads_mv], dtype=bool)
    cw = np.array([h == "G2" for h in heads_mv], dtype=bool)
    centre = np.full((len(start), 2), np.nan)
    ij = vals[mv][:, [4, 5]]
    radius = vals[mv][:, 6]
    use_ij = arc & (~np.isnan(ij).all(axis=1) | np.isnan(radius))
    centre[use_ij] = start[use_ij, :2] + np.nan_to_num(ij[use_ij])
    use_r = arc & ~use_ij
    if use_r.any():
        centre[use_r] = _centre_from_radius(start[use_r, :2], end[use_r, :2], radius[use_r],
                                            cw[use_r])
    line_no = ev_idx[mv] + 1
    return Moves(start, end, de, state[mv], centre, cw, line_no)


def _centre_from_radius(p0, p1, r, cw):
    """Arc centres from an R word: on the chord's perpendicular bisector, to the right of the chord
    for G2 with R > 0 (left for G3); R < 0 takes the long way round."""
    mid = (p0 + p1) / 2
    chord = p1 - p0
    half = np.hypot(chord[:, 0], chord[:, 1]) / 2
    h = np.sqrt(np.maximum(r * r - half * half, 0.0))
    unit = chord / np.where(half > 0, 2 * half, 1.0)[:, None]
    left = np.stack([-unit[:, 1], unit[:, 0]], axis=1)
    side = np.where(cw, -1.0, 1.0) * np.sign(r)
    return mid + left * (h * side)[:, None]


def points_at(moves: Moves, fraction) -> np.ndarray:
    """(n, 3) points at a fraction (a number, or one per move) along every move, straight or arc."""
    f = np.broadcast_to(np.asarray(fraction, dtype=float), (len(moves),))
    s, e = moves.start, moves.end
    out = s + (e - s) * f[:, None]
    arc = ~np.isnan(moves.centre[:, 0])
    if arc.any():
        c = moves.centre[arc]
        a0 = np.arctan2(s[arc, 1] - c[:, 1], s[arc, 0] - c[:, 0])
        a1 = np.arctan2(e[arc, 1] - c[:, 1], e[arc, 0] - c[:, 0])
        r = np.hypot(s[arc, 0] - c[:, 0], s[arc, 1] - c[:, 1])
        sweep = a1 - a0
        cw = moves.cw[arc]
        sweep = np.where(cw & (sweep >= 0), sweep - 2 * np.pi, sweep)
        sweep = np.where(~cw & (sweep <= 0), sweep + 2 * np.pi, sweep)
        a = a0 + sweep * f[arc]
        out[arc, 0] = c[:, 0] + r * np.cos(a)
        out[arc, 1] = c[:, 1] + r * np.sin(a)
    return out


def walk(text: str, coil_lines: dict[str, list[str]]):
    """Yield (start (x,y,z), end (x,y,z), e_mm, coil_state, arc or None, line_no) per extruded piece.

    arc: (centre x, centre y, clockwise). The tuple form of :func:`read_moves`, for tests that look
    at pieces one by one.
    """
    mv = read_moves(text, coil_lines)
    mv = mv.take(mv.extruding)
    for k in range(len(mv)):
        arc = None
        if not np.isnan(mv.centre[k, 0]):
            arc = (float(mv.centre[k, 0]), float(mv.centre[k, 1]), bool(mv.cw[k]))
        yield (tuple(map(float, mv.start[k])), tuple(map(float, mv.end[k])), float(mv.de[k]),
               str(mv.state[k]), arc, int(mv.line_no[k]))


def points_along(start, end, arc, fractions):
    """Points at the given fractions of one piece (straight or arc), as a list of (x, y, z)."""
    fr = np.asarray(fractions, dtype=float)
    k = len(fr)
    centre = np.full((k, 2), np.nan) if arc is None else np.tile(np.asarray(arc[:2], float), (k, 1))
    one = Moves(np.tile(np.asarray(start, float), (k, 1)), np.tile(np.asarray(end, float), (k, 1)),
                np.zeros(k), np.full(k, "off"), centre,
                np.full(k, arc is not None and bool(arc[2])), np.zeros(k, int))
    return [tuple(p) for p in points_at(one, fr)]


def is_inserted(line: str) -> bool:
    """A line gcodemag inserted (coil command, dwell, header), by its documented comment."""
    return "; gcodemag" in line and _INSERTED.search(line.rstrip("\r\n")) is not None


def split_check(inp: list[str], out: list[str]) -> tuple[int, int]:
    """Every input line comes out identical, except extrusion moves replaced by their pieces: the
    first piece ends in "; gcodemag-split 1/n of: <the original line>", the others follow with
    "; gcodemag-split q/n". Lines keep their endings; a --annotate-moves "; pole=..." at the end of
    a line is taken off first.

    Returns (split moves, lines added).
    """
    kept = [_ANNOTATION.sub("", ln, count=1) if " ; pole=" in ln else ln
            for ln in out if not is_inserted(ln)]
    q = np.zeros(len(kept), dtype=np.int64)
    nn = np.zeros(len(kept), dtype=np.int64)
    restored = []
    for j, ln in enumerate(kept):
        if "; gcodemag-split " not in ln:
            restored.append(ln)
            continue
        body = ln.rstrip("\r\n")
        m = _PIECE.search(body)
        assert m, f"output line {ln!r}: a malformed split mark"
        q[j], nn[j] = int(m.group(1)), int(m.group(2))
        if q[j] == 1:
            assert m.group(3) is not None, f"first piece without its original: {ln!r}"
            restored.append(m.group(3) + ln[len(body):])
        else:
            assert re.match(r"G[0123] ", ln), f"a piece that is not a move: {ln!r}"
    if restored != inp:  # find the first difference for the message
        k = next((k for k, (a, b) in enumerate(zip(inp, restored)) if a != b), None)
        k = min(len(inp), len(restored)) if k is None else k
        raise AssertionError(f"input line {k + 1} changed: {inp[k] if k < len(inp) else None!r} "
                             f"came back as {restored[k] if k < len(restored) else None!r}")
    # pieces come in complete runs 1/n, 2/n ... n/n
    piece = q > 0
    first = q == 1
    assert np.all(nn[first] >= 2)
    prev_q = np.concatenate([[0], q[:-1]])
    prev_n = np.concatenate([[0], nn[:-1]])
    later = piece & ~first
    assert np.all(prev_q[later] == q[later] - 1) and np.all(prev_n[later] == nn[later])
    next_q = np.concatenate([q[1:], [0]])
    unfinished = piece & (q < nn)
    assert np.all(next_q[unfinished] == q[unfinished] + 1)
    return int(first.sum()), len(kept) - len(inp)
