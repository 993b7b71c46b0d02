"""The pieces of split G2/G3 moves written in bulk: the new end points and centre offsets of every
simple arc of a chunk computed with numpy, the text exactly what :func:`writer.piece_texts` writes."""

from __future__ import annotations

import math

import numpy as np

from .arcs import arc_geometries
from .lexer import number_decimals
from .moves import FLAG_INCH, FLAG_REL_E, FLAG_REL_XYZ
from .writer import SPLIT_MARK, _e_pieces, fmt_number, simple_line

__all__ = ["batch_arc_piece_texts"]

#: The words of a simple arc line (no R, no P: those go to the general writer).
_ARC_LETTERS = frozenset("XYZEFIJ")


def batch_arc_piece_texts(lines: list[str], splits: dict[int, list], split_keys: np.ndarray,
                          split_recs: np.ndarray, default_end: str) -> dict[int, list[str]]:
    """Piece lines of every simple split arc of a chunk (absolute XYZ, mm, no G92 offset in force,
    words X Y Z E F I J with plain numbers, no comment, no line number): row -> piece lines. The
    others are left to :func:`writer.piece_texts`. Arguments as :func:`writer.batch_piece_texts`."""
    recs = split_recs
    simple = np.nonzero((recs["arc"] != 0) & (recs["turns"] == 0)
                        & ((recs["flags"] & (FLAG_INCH | FLAG_REL_XYZ)) == 0))[0]
    parsed, sel = [], []
    for j, r, i in zip(simple.tolist(), split_keys[simple].tolist(), recs["idx"][simple].tolist()):
        if r not in splits:
            continue  # its pieces were all of one polarity: joined again
        taken = simple_line(lines[i], ("G2", "G3"), _ARC_LETTERS)
        if taken is not None:
            parsed.append((r, *taken))
            sel.append(j)
    if not parsed:
        return {}
    sub = recs[np.array(sel)]
    geo = arc_geometries(sub)
    ts = [splits[r] for r, *_ in parsed]
    counts = [len(p) for p in ts]
    owner = np.repeat(np.arange(len(parsed)), counts)
    ends_t = np.fromiter((p[1] for row in ts for p in row), dtype=np.float64, count=sum(counts))
    # arcs.arc_point of every piece end at once (elementwise the same arithmetic)
    a = geo[owner, 1] + geo[owner, 2] * ends_t
    r_ = geo[owner, 0]
    pts = [sub["cx"][owner] + r_ * np.cos(a), sub["cy"][owner] + r_ * np.sin(a),
           sub["z0"][owner] + (sub["z1"][owner] - sub["z0"][owner]) * ends_t]
    logical = [((v - 0.0) / 1.0).tolist() for v in pts]
    cx, cy = sub["cx"].tolist(), sub["cy"].tolist()
    x0, y0 = sub["x0"].tolist(), sub["y0"].tolist()
    e0 = sub["e0"].tolist()
    sweeps = geo[:, 2].tolist()
    rel_e = ((sub["flags"] & FLAG_REL_E) != 0).tolist()
    out: dict[int, list[str]] = {}
    k = 0
    mark = SPLIT_MARK
    for j, (r, head, body, nl, w) in enumerate(parsed):
        pieces = ts[j]
        n = counts[j]
        fr = [p[1] - p[0] for p in pieces]
        if any(math.ceil(abs(sweeps[j]) * f / (2 * math.pi) - 1e-9) > 1 for f in fr):
            k += n
            continue  # a piece of more than a turn needs a P word: the general writer
        cols = []
        for ax, letter in enumerate("XYZ"):
            text = w.get(letter)
            if text is None and letter == "Z":
                continue
            dec = max(number_decimals(text) if text else 3, 3)
            vals = logical[ax][k:k + n]
            fmt = f"%.{dec}f"
            col = [_fixed(fmt % v) for v in vals[:-1]]
            col.append(text if text is not None else fmt_number(vals[-1], dec))
            cols.append((letter, col))
        dec_ij = max(number_decimals(w.get("I", "0.000")), number_decimals(w.get("J", "0.000")), 3)
        sx = [x0[j]] + logical[0][k:k + n - 1]
        sy = [y0[j]] + logical[1][k:k + n - 1]
        fmt = f"%.{dec_ij}f"
        cols.append(("I", [_fixed(fmt % ((cx[j] - s) / 1.0)) for s in sx]))
        cols.append(("J", [_fixed(fmt % ((cy[j] - s) / 1.0)) for s in sy]))
        k += n
        es = _e_pieces(w["E"], e0[j] / 1.0, fr, [p[1] for p in pieces], rel_e[j])
        end = nl or default_end
        f_word = " F" + w["F"] if "F" in w else ""
        texts = []
        for q in range(n):
            line = " ".join([head] + [f"{letter}{col[q]}" for letter, col in cols]) + f" E{es[q]}"
            if q == 0:
                line += f"{f_word} {mark}1/{n} of: {body}{end}"
            else:
                line += f" {mark}{q + 1}/{n}{end}"
            texts.append(line)
        if not nl:
            texts[-1] = texts[-1][: -len(end)]
        out[r] = texts
    return out


_FMT = {d: f"%.{d}f" for d in range(0, 40)}  # by decimals; more than 39 is not a G-code number


def _fixed(text: str) -> str:
    """:func:`writer.fmt_number`'s text from ``"%.<d>f" % value`` with d >= 1 (it has a point)."""
    text = text.rstrip("0").rstrip(".")
    return "0" if text in ("-0", "") else text


def _plain_number(text: str) -> bool:
    """Digits with at most one point and a sign: nothing the lexer would read differently."""
    body = text[1:] if text[:1] in "+-" else text
    return body.isascii() and body.replace(".", "", 1).isdigit()
