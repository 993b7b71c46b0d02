"""Pieces of beads from where the check's tracer (:mod:`.targets`) found their domain change.

A piece shorter than the output's coordinate precision is not a domain the file could express: it
joins its longer neighbour."""

from __future__ import annotations

import numpy as np

__all__ = ["pieces_from_changes"]


def pieces_from_changes(dom, out, length, bead, s, new, tol_mm) -> None:
    """Turn the tracer's changes of domain (bead, s mm along it, new domain id) into ``out``'s
    {bead: pieces}, pieces as (t_start, t_end, domain id), t in [0, 1]; pieces shorter than
    ``tol_mm`` join their longer neighbour, and a bead left with one piece gets its domain in
    ``dom`` instead. ``dom``: each bead's domain at its start; ``length``: the beads' lengths."""
    tol = tol_mm
    order = np.lexsort((s, bead))
    bead, s, new = bead[order], s[order], new[order]
    first = np.concatenate([[True], bead[1:] != bead[:-1]])
    last = np.concatenate([bead[1:] != bead[:-1], [True]])
    L = length[bead]
    # piece k ends at break k; the bead's last piece starts at its last break and ends at L
    start = np.where(first, 0.0, np.concatenate([[0.0], s[:-1]]))
    short_b = np.zeros(len(length), dtype=bool)
    short_b[bead[(s - start < tol) | (last & (L - s < tol))]] = True
    prev_dom = np.where(first, dom[bead], np.concatenate([[0], new[:-1]]))
    keep = ~short_b[bead]
    two = first & last & keep                  # one change: two pieces, the common case
    t2 = (s[two] / L[two]).tolist()
    out.update({b: [(0.0, t, d0), (t, 1.0, d1)] for b, t, d0, d1 in zip(
        bead[two].tolist(), t2, prev_dom[two].tolist(), new[two].tolist())})
    heads = np.nonzero(first & keep & ~two)[0].tolist()
    # fractions: every bead's pieces are [start_k, s_k] with the previous domain, then [s_last, L]
    t_s = (s / L).tolist()
    t_start = (start / L).tolist()
    pd = prev_dom.tolist()
    nd = new.tolist()
    lastl = last.tolist()
    for h in heads:
        b = int(bead[h])
        pieces = []
        j = h
        while True:
            pieces.append((t_start[j], t_s[j], pd[j]))
            if lastl[j]:
                pieces.append((t_s[j], 1.0, nd[j]))
                break
            j += 1
        out[b] = pieces
    for b in np.nonzero(short_b)[0].tolist():
        sel = bead == b
        Lb = float(length[b])
        cuts = [0.0] + s[sel].tolist() + [Lb]
        doms = [int(dom[b])] + new[sel].tolist()
        pieces = _absorb_short([[cuts[i], cuts[i + 1], doms[i]] for i in range(len(doms))], tol)
        if len(pieces) == 1:
            dom[b] = pieces[0][2]
        else:
            out[b] = [(a / Lb, c / Lb, d) for a, c, d in pieces[:-1]] + \
                [(pieces[-1][0] / Lb, 1.0, pieces[-1][2])]


def _absorb_short(pieces: list[list], tol: float) -> list[list]:
    """Join equal neighbours; then, shortest first, give each piece shorter than tol to its longer
    neighbour (a domain the file's precision cannot express is not a target)."""
    pieces = _join(pieces)
    while len(pieces) > 1:
        i = min(range(len(pieces)), key=lambda q: pieces[q][1] - pieces[q][0])
        if pieces[i][1] - pieces[i][0] >= tol:
            break
        if i == 0:
            j = 1
        elif i == len(pieces) - 1:
            j = i - 1
        else:
            left, right = pieces[i - 1], pieces[i + 1]
            j = i - 1 if left[1] - left[0] >= right[1] - right[0] else i + 1
        if j < i:
            pieces[j][1] = pieces[i][1]
        else:
            pieces[j][0] = pieces[i][0]
        del pieces[i]
        pieces = _join(pieces)
    return pieces


def _join(pieces: list[list]) -> list[list]:
    out = [pieces[0]]
    for p in pieces[1:]:
        if p[2] == out[-1][2]:
            out[-1][1] = p[1]
        else:
            out.append(p)
    return out
