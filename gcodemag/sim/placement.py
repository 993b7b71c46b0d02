"""Target domains of a chunk's extrusion rows, and the piecewise sequences along the bead that the
core's placement stage compares.

:func:`classify` fills the rows' ``domain`` and ``target`` by the check's own placement
(:class:`.targets.TargetPlacer`); :func:`flatten`, :func:`sequence` and :func:`overlay` turn the
per-move pieces into positions along the bead (s, mm from the first extrusion).
"""

from __future__ import annotations

import numpy as np

from ..gcode.moves import Kind
from .targets import TargetPlacer

__all__ = ["classify", "flatten", "sequence", "overlay"]


def classify(rows: np.ndarray, arc_rows: np.ndarray, arc_recs: np.ndarray, pmap, pol_code, base: int,
             placer: TargetPlacer | None = None, tol_mm: float = 0.0) -> dict[int, list]:
    """Fill ``domain`` and ``target`` of the extrusion rows of one chunk, by the check's own
    placement (:class:`.targets.TargetPlacer`, point membership only, nothing of the splitter); return
    the pieces of the moves that change domain, keyed by global move index (``base`` + row). Pieces
    shorter than ``tol_mm`` (the file's coordinate precision) are not targets of their own."""
    placer = placer if placer is not None else TargetPlacer(pmap)
    is_ext = rows["kind"] == Kind.EXTRUDE
    straight = is_ext.copy()
    if len(arc_rows):
        straight[arc_rows] = False
    ext = np.nonzero(straight)[0]
    splits: dict[int, list] = {}
    if len(ext):
        p0 = np.column_stack([rows["x0"][ext], rows["y0"][ext], rows["z0"][ext]])
        p1 = np.column_stack([rows["x1"][ext], rows["y1"][ext], rows["z1"][ext]])
        dom, sp = placer.lines(p0, p1, tol_mm)
        rows["domain"][ext] = dom
        for r, pieces in sp.items():
            splits[int(ext[r])] = pieces
    if len(arc_rows):
        keep = is_ext[arc_rows]
        if keep.any():
            dom, sp = placer.arcs(arc_recs[keep], tol_mm)
            sel = arc_rows[keep]
            rows["domain"][sel] = dom
            for r, pieces in sp.items():
                splits[int(sel[r])] = pieces
    all_ext = np.nonzero(is_ext)[0]
    rows["target"][all_ext] = pol_code[rows["domain"][all_ext]]
    out: dict[int, list] = {}
    for k, pieces in sorted(splits.items()):
        # "Polarity over most of the move" for the per-move column; the pieces keep the detail.
        best = max(pieces, key=lambda p: p[1] - p[0])
        rows["domain"][k] = best[2]
        rows["target"][k] = pol_code[best[2]]
        out[base + k] = pieces
    return out


def flatten(pieces: dict[int, list], pol_code):
    """{move: [(t0, t1, id), ...]} -> flat arrays (move, t0, t1, polarity); ids are mapped through
    ``pol_code`` (domain ids) unless it is None (already polarities)."""
    counts = np.fromiter((len(v) for v in pieces.values()), dtype=np.int64, count=len(pieces))
    k = np.repeat(np.fromiter(pieces.keys(), dtype=np.int64, count=len(pieces)), counts)
    flat = np.array([q for v in pieces.values() for q in v], dtype=np.float64).reshape(-1, 3)
    ids = flat[:, 2].astype(np.int64)
    pol = pol_code[ids].astype(np.int8) if pol_code is not None else ids  # ids may exceed int8
    return k, flat[:, 0], flat[:, 1], pol


def sequence(ext, s_start, L, pol, flat):
    """Piece starts along the bead: (s (p,), polarity (p,), move index (p,)), in path order."""
    s = s_start[ext]
    p = pol[ext]
    k = ext
    if flat is not None:
        fk, fa, _fb, fp = flat
        isx = np.isin(fk, ext)
        fk, fa, fp = fk[isx], fa[isx], fp[isx]
        keep = ~np.isin(ext, fk)
        s = np.concatenate([s[keep], s_start[fk] + fa * L[fk]])
        p = np.concatenate([p[keep], fp])
        k = np.concatenate([k[keep], fk])
        order = np.lexsort((s, k))
        s, p, k = s[order], p[order], k[order]
    return s, p, k


def overlay(a, b, s_end: float):
    """Two piecewise-constant sequences along the bead ((s, value, move) each, as from
    :func:`sequence`, starting at the same s) cut where either changes: (start s, length, value of
    a, value of b, move of a) per stretch, the last ending at ``s_end``."""
    sa, va, ka = a
    sb, vb, _ = b
    xs = np.union1d(sa, sb)
    length = np.append(xs[1:], s_end) - xs
    ia = np.maximum(np.searchsorted(sa, xs, side="right") - 1, 0)
    ib = np.maximum(np.searchsorted(sb, xs, side="right") - 1, 0)
    return xs, length, va[ia].astype(np.int64), vb[ib], ka[ia]
