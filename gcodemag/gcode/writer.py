"""Writing the pieces of a split move back as G-code, in the input's own style and precision."""

from __future__ import annotations

import math

import numpy as np

from .arcs import arc_geometry, arc_point
from .lexer import lex, number_decimals
from .moves import FLAG_INCH, FLAG_REL_E, FLAG_REL_XYZ, MOVE_DTYPE

__all__ = ["fmt_number", "split_e_relative", "split_relative", "line_ending", "piece_texts",
           "batch_piece_texts", "SPLIT_MARK"]

SPLIT_MARK = "; gcodemag-split "  # "... ; gcodemag-split 1/3 of: <original line>"


def fmt_number(value: float, decimals: int) -> str:
    """Fixed-point with ``decimals`` digits, trailing zeros dropped (``10.500`` -> ``10.5``).

    Negative zero prints as ``0``.
    """
    text = f"{value:.{decimals}f}"
    if "." in text:
        text = text.rstrip("0").rstrip(".")
    if text in ("-0", ""):
        text = "0"
    return text


def _no_negative_zero(text: str) -> str:
    """``0`` for a number that rounds to zero from below (``-0``) or was all zeros, as
    :func:`fmt_number` writes it, so the batch and the one-line paths give the same text."""
    return "0" if text in ("-0", "") else text


def split_e_relative(text: str, fractions: list[float], min_decimals: int = 0) -> list[str]:
    """Share a relative E value among pieces so their printed values add up exactly to ``text``.

    ``fractions`` are the pieces' shares of the move (summing to 1). The value is handled in integer
    units of its last printed digit, so no unit is lost or created.
    """
    total = float(text)
    cumulative, acc = [], 0.0
    for f in fractions:
        acc += f
        cumulative.append(min(acc, 1.0) * total)
    return split_relative(text, cumulative, min_decimals)


def split_relative(text: str, cumulative: list[float], min_decimals: int) -> list[str]:
    """Relative coordinate pieces: ``cumulative`` are the piece end offsets from the move's start
    (the last one is replaced by ``text`` itself); the printed pieces add up exactly to ``text``."""
    negative = text.startswith("-")
    body = text.lstrip("+-")
    dec = len(body) - body.find(".") - 1 if "." in body else 0
    units = int(body.replace(".", "") or "0")
    if dec < min_decimals:
        units *= 10 ** (min_decimals - dec)
        dec = min_decimals
    total = -units if negative else units
    scale = 10 ** dec
    marks = [round(v * scale) for v in cumulative[:-1]] + [total]
    out = []
    prev = 0
    for m in marks:
        piece = m - prev
        prev = m
        out.append(_units_text(abs(piece), dec, piece < 0))
    return out


def _units_text(units: int, dec: int, negative: bool) -> str:
    s = str(units)
    if dec:
        s = s.rjust(dec + 1, "0")
        s = s[:-dec] + "." + s[-dec:]
        s = s.rstrip("0").rstrip(".")
    if negative and units:
        s = "-" + s
    return s


def line_ending(raw: str) -> str:
    if raw.endswith("\r\n"):
        return "\r\n"
    if raw.endswith("\n"):
        return "\n"
    if raw.endswith("\r"):
        return "\r"
    return ""


# == the pieces of a split move ===================================================================

def piece_texts(raw: str, row, pieces: list, *, offset: tuple[float, float, float], default_end: str,
                file: str = "<input>") -> tuple[list[str], bool]:
    """The G-code lines for the pieces of one split move, in the input's style.

    ``row``: the move's record (MOVE_DTYPE); ``pieces``: [(t0, t1, domain), ...]; ``offset``: the
    G92/G28 offset in force at the move (pieces are written in the file's logical coordinates).
    Returns (lines, whether the move had an ``N`` line number, which the pieces drop).
    """
    row = dict(zip(_NAMES, row.item()))  # plain floats: numpy scalar access is slow here
    nl = line_ending(raw)
    body = raw[: len(raw) - len(nl)] if nl else raw
    semi = body.find(";")
    code_text = body[:semi] if semi >= 0 else body
    w = lex(code_text, file=file, line_no=int(row["line"])).words
    head = code_text.split()[0].upper()
    numbered = head[:1] == "N"
    if numbered:
        head = code_text.split()[1].upper()
    flags = int(row["flags"])
    inch = bool(flags & FLAG_INCH)
    rel = bool(flags & FLAG_REL_XYZ)
    rel_e = bool(flags & FLAG_REL_E)
    k = 25.4 if inch else 1.0
    off = offset
    ends_t = [p[1] for p in pieces]
    fr = [p[1] - p[0] for p in pieces]
    arc = int(row["arc"])
    p0 = np.array([row["x0"], row["y0"], row["z0"]])
    p1 = np.array([row["x1"], row["y1"], row["z1"]])
    if arc:
        cmd = "G2" if arc == 2 else "G3"
        rad, a0, sweep = arc_geometry(row["x0"], row["y0"], row["x1"], row["y1"], row["cx"],
                                      row["cy"], arc == 2, int(row["turns"]))
        pts = arc_point(row["cx"], row["cy"], rad, a0, sweep, row["z0"], row["z1"],
                        np.asarray(ends_t))
    else:
        cmd = head if head in ("G0", "G1", "G00", "G01") else "G1"
        pts = p0[None, :] + np.asarray(ends_t)[:, None] * (p1 - p0)[None, :]
    cols: dict[str, list[str]] = {}
    for ax, letter in enumerate("XYZ"):
        if letter not in w and not (arc and letter in "XY"):
            continue
        text = w.get(letter)
        dec = max(number_decimals(text) if text else 3, 4 if inch else 3)
        logical = (pts[:, ax] - off[ax]) / k
        if rel:
            start = (p0[ax] - off[ax]) / k
            if text is None:
                text = fmt_number((p1[ax] - p0[ax]) / k, dec)
            cols[letter] = split_relative(text, list(logical - start), dec)
        else:
            vals = [fmt_number(v, dec) for v in logical[:-1]]
            cols[letter] = vals + [text if text is not None else fmt_number(logical[-1], dec)]
    if arc:
        dec_ij = max(number_decimals(w.get("I", "0.000")), number_decimals(w.get("J", "0.000")), 3)
        starts = np.vstack([p0[None, :], pts[:-1]])
        cols["I"] = [fmt_number((row["cx"] - s[0]) / k, dec_ij) for s in starts]
        cols["J"] = [fmt_number((row["cy"] - s[1]) / k, dec_ij) for s in starts]
        # A piece sweeping more than a full circle keeps its extra turns (P, as the reader
        # reads it: P = extra turns + 1); a piece within one turn needs no P.
        extra_turns = [math.ceil(abs(sweep) * f / (2 * math.pi) - 1e-9) - 1 for f in fr]
        if any(extra_turns):
            cols["P"] = [str(t + 1) if t > 0 else "" for t in extra_turns]
    cols["E"] = _e_pieces(w["E"], row["e0"] / k, fr, ends_t, rel_e)
    extra = [f"{L}{v}" for L, v in w.items() if L not in "XYZEFIJRP"]
    out = []
    n = len(pieces)
    for j in range(n):
        words = [cmd] + [f"{L}{cols[L][j]}" for L in ("X", "Y", "Z", "I", "J", "P")
                         if L in cols and cols[L][j]]
        words.append(f"E{cols['E'][j]}")
        if j == 0:
            if "F" in w:
                words.append(f"F{w['F']}")
            words += extra
        text = " ".join(words)
        # The first piece keeps the original line, so --reprocess can rejoin the move exactly.
        text += f" {SPLIT_MARK}{j + 1}/{n}" + (f" of: {body}" if j == 0 else "")
        out.append(text + (nl or default_end))
    if not nl:
        out[-1] = out[-1][: -len(default_end)]
    return out, numbered


def batch_piece_texts(lines: list[str], splits: dict[int, list], split_keys: np.ndarray,
                      split_recs: np.ndarray, default_end: str) -> dict[int, list[str]]:
    """Piece lines of every simple split move of a chunk at once (straight, absolute XYZ, mm,
    words X Y Z E F only): the new numbers are computed with numpy and formatted in bulk.

    ``splits``: row -> [(t0, t1, domain), ...]; ``split_keys``, ``split_recs``: the split rows and
    their move records. Returns row -> piece lines for the moves it wrote (the others are left to
    :func:`piece_texts`). The caller uses it only where no G92 offset is in force.
    """
    recs = split_recs
    simple = np.nonzero((recs["arc"] == 0) & ((recs["flags"] & (FLAG_INCH | FLAG_REL_XYZ)) == 0))[0]
    if not len(simple):
        return {}
    keys = split_keys[simple]
    line_idx = recs["idx"][simple].tolist()
    parsed, sel = [], []
    for j, r, i in zip(simple.tolist(), keys.tolist(), line_idx):
        if r not in splits:
            continue  # its pieces were all of one polarity: joined again
        taken = simple_line(lines[i], ("G0", "G1"), _PLAIN_LETTERS)
        if taken is not None:
            parsed.append((r, *taken))
            sel.append(j)
    if not parsed:
        return {}
    sub = recs[np.array(sel)]
    ts = [[pc[1] for pc in splits[r][:-1]] for r, *_ in parsed]
    counts = [len(t) for t in ts]
    owner = np.repeat(np.arange(len(parsed)), counts)
    tt = np.fromiter((t for row in ts for t in row), dtype=np.float64, count=sum(counts))
    # The new numbers, formatted column by column at the decimals of each row's own word (all
    # rows of a file usually share them, so a column is one comprehension).
    texts_of = {}
    for letter, a, b, least in (("X", "x0", "x1", 3), ("Y", "y0", "y1", 3), ("Z", "z0", "z1", 3),
                                ("E", "e0", None, 4)):
        if b is None:
            e1 = np.array([float(p[4]["E"]) for p in parsed])[owner]
            v0 = sub["e0"][owner]
            vals = (v0 + (e1 - v0) * tt).tolist()
        else:
            v0, v1 = sub[a][owner], sub[b][owner]
            vals = (v0 + (v1 - v0) * tt).tolist()
        decs = [_decimals(p[4].get(letter, ""), least) for p in parsed]
        if min(decs) == max(decs):
            fmt = _FMT[decs[0]]
            texts_of[letter] = [_no_negative_zero((fmt % v).rstrip("0").rstrip(".")) for v in vals]
        else:
            row_dec = np.repeat(decs, counts).tolist()
            texts_of[letter] = [_no_negative_zero((_FMT[d] % v).rstrip("0").rstrip("."))
                                for v, d in zip(vals, row_dec)]
    rel_e = ((sub["flags"] & FLAG_REL_E) != 0).tolist()
    out: dict[int, list[str]] = {}
    k = 0
    mark = SPLIT_MARK
    for j, (r, head, body, nl, words) in enumerate(parsed):
        m = counts[j]
        n = m + 1
        cols = []
        for letter in ("X", "Y", "Z"):
            text = words.get(letter)
            if text is not None:
                col = [letter + v for v in texts_of[letter][k:k + m]]
                col.append(letter + text)
                cols.append(col)
        etext = words["E"]
        if rel_e[j]:
            es = split_e_relative(etext, [p[1] - p[0] for p in splits[r]], min_decimals=4)
        else:
            es = texts_of["E"][k:k + m]
            es.append(etext)
        k += m
        if _e_starved(es, None if rel_e[j] else float(sub["e0"][j]), etext):
            continue  # a piece would get no E at these decimals: the general writer adds some
        end = nl or default_end
        f_word = " F" + words["F"] if "F" in words else ""
        if len(cols) == 2:  # X and Y, the usual move
            cx, cy = cols
            texts = [f"{head} {cx[0]} {cy[0]} E{es[0]}{f_word} {mark}1/{n} of: {body}{end}"]
            texts += [f"{head} {cx[q]} {cy[q]} E{es[q]} {mark}{q + 1}/{n}{end}"
                      for q in range(1, n)]
        else:
            texts = [" ".join([head] + [c[0] for c in cols])
                     + f" E{es[0]}{f_word} {mark}1/{n} of: {body}{end}"]
            texts += [" ".join([head] + [c[q] for c in cols]) + f" E{es[q]} {mark}{q + 1}/{n}{end}"
                      for q in range(1, n)]
        if not nl:
            texts[-1] = texts[-1][: -len(end)]
        out[r] = texts
    return out


_NAMES = MOVE_DTYPE.names
_PLAIN_LETTERS = frozenset("XYZEF")
_FMT = {d: f"%.{d}f" for d in range(0, 40)}  # by decimals; more than 39 is not a G-code number


def simple_line(raw: str, codes: tuple[str, ...], letters: frozenset) -> tuple | None:
    """(code, body, line ending, {letter: number text}) of a line the bulk writers take: one of
    ``codes``, no comment, every word one of ``letters`` with a plain number, and an E word; None
    for any other line (the general writer takes it)."""
    nl = line_ending(raw)
    body = raw[: len(raw) - len(nl)] if nl else raw
    if ";" in body:
        return None
    parts = body.split()
    if parts[0] not in codes:
        return None
    words = {}
    for w in parts[1:]:
        if w[:1] not in letters or len(w) < 2 or not _plain_number(w[1:]):
            return None  # "E0.5e1": the lexer reads that as two words; the general writer does too
        words[w[:1]] = w[1:]
    return (parts[0], body, nl, words) if "E" in words else None


def _plain_number(text: str) -> bool:
    """Digits with at most one point and a sign: nothing the lexer would read differently."""
    body = text[1:] if text[:1] in "+-" else text
    return body.isascii() and body.replace(".", "", 1).isdigit()


def _decimals(text: str, least: int) -> int:
    dot = text.find(".")
    return least if dot < 0 else max(len(text) - dot - 1, least)


def _e_pieces(etext: str, e0: float, fr: list[float], ends_t: list[float], rel_e: bool) -> list[str]:
    """E words of a split move's pieces (relative: adding up exactly to the original's digits;
    absolute: interpolated, the last one the original). A piece shorter than the last printed
    digit of E would get none of it and print as a travel: such moves get more decimals (up to 8)."""
    dec = max(number_decimals(etext), 4)
    e1 = float(etext)
    while True:
        if rel_e:
            vals = split_e_relative(etext, fr, min_decimals=dec)
        else:
            vals = [fmt_number(e0 + (e1 - e0) * t, dec) for t in ends_t[:-1]] + [etext]
        if dec >= 8 or not _e_starved(vals, None if rel_e else e0, etext):
            return vals
        dec += 1


def _e_starved(vals: list[str], e0: float | None, etext: str) -> bool:
    """Whether an extruding move's E pieces leave one piece without E (relative: a zero piece;
    absolute, e0 the E before the move: a piece ending where the one before it ended)."""
    if e0 is None:
        return float(etext) != 0.0 and any(float(v) == 0.0 for v in vals)
    printed = [round(e0, 9)] + [float(v) for v in vals]
    if printed[-1] == printed[0]:
        return False
    dec = max(number_decimals(v) for v in vals)
    printed[0] = round(e0, dec)
    return any(a == b for a, b in zip(printed[:-1], printed[1:]))
