"""Pole-map lookups for a whole file of moves at once.

:func:`domain_ids` gives the same answer as :meth:`PoleMap.domain_ids` (regions in file order, the
later one winning, stripes by index) but tests each region only on the points in the grid cells its
bounds overlap, so a map of many small regions costs about one pass over the points.

:func:`classify` gives every straight move its domain and the exact pieces of the moves that cross a
boundary. A move is handed to the exact splitter (:func:`gcodemag.split.line_pieces`) when its start,
middle and end are not all in one domain, or when its bounding box meets the bounds of a region
without both its ends being inside that region (in one stripe), or when it is long; the others keep
their middle's domain. For convex regions (box, cylinder, half-space) a move with both ends inside is
inside all along, and stripes are monotonic along a segment, so the answer is the exact splitter's.
"""

from __future__ import annotations

import numpy as np

from ..polemap.model import PoleMap
from ..polemap.shapes import Box, Cylinder, Everywhere, Halfspace
from ..split import line_pieces

__all__ = ["domain_ids", "classify"]

_GRID = 64
_CONVEX = (Box, Cylinder, Halfspace, Everywhere)


def _first_ids(pmap: PoleMap) -> list[int]:
    out, k = [], 1
    for r in pmap.regions:
        out.append(k)
        k += r.n_domains
    return out


def domain_ids(pmap: PoleMap, pts: np.ndarray) -> np.ndarray:
    """pts : (n, 3) float, bed mm -> (n,) int domain ids, as ``pmap.domain_ids``."""
    pts = np.asarray(pts, dtype=float).reshape(-1, 3)
    n = len(pts)
    out = np.zeros(n, dtype=np.int32)
    if n == 0:
        return out
    lo = pts[:, :2].min(axis=0)
    hi = pts[:, :2].max(axis=0)
    cell = np.maximum((hi - lo) / _GRID, 1e-9)
    cx = np.clip(((pts[:, 0] - lo[0]) / cell[0]).astype(np.int64), 0, _GRID - 1)
    cy = np.clip(((pts[:, 1] - lo[1]) / cell[1]).astype(np.int64), 0, _GRID - 1)
    cid = (cx * _GRID + cy).astype(np.int16)  # small ints: numpy's stable sort is a radix sort
    order = np.argsort(cid, kind="stable")
    starts = np.searchsorted(cid[order], np.arange(_GRID * _GRID + 1))
    for r, first in zip(pmap.regions, _first_ids(pmap)):
        b = r.shape.bounds()
        if b is None or not np.all(np.isfinite(b[0][:2])) or not np.all(np.isfinite(b[1][:2])):
            sel = np.arange(n)
        else:
            blo, bhi = np.asarray(b[0], dtype=float), np.asarray(b[1], dtype=float)
            if bhi[0] < lo[0] or blo[0] > hi[0] or bhi[1] < lo[1] or blo[1] > hi[1]:
                continue
            # One cell of margin: the cell arithmetic must never lose a point on the bounds.
            x0, x1 = (int(np.floor((v - lo[0]) / cell[0])) for v in (blo[0], bhi[0]))
            y0, y1 = (int(np.floor((v - lo[1]) / cell[1])) for v in (blo[1], bhi[1]))
            x0, y0 = max(x0 - 1, 0), max(y0 - 1, 0)
            x1, y1 = min(x1 + 1, _GRID - 1), min(y1 + 1, _GRID - 1)
            parts = [order[starts[c * _GRID + y0]:starts[c * _GRID + y1 + 1]] for c in range(x0, x1 + 1)]
            sel = np.concatenate(parts) if parts else np.zeros(0, dtype=np.int64)
            if not len(sel):
                continue
        sub = pts[sel]
        inside = r.shape.contains(sub)
        if r.stripes is None:
            out[sel[inside]] = first
        else:
            idx = r.stripes.index(r.stripes.coordinate(sub))
            hit = inside & (idx >= 0)
            out[sel[hit]] = first + idx[hit]
    return out


def _grid(xy: np.ndarray):
    lo = xy.min(axis=0)
    hi = xy.max(axis=0)
    cell = np.maximum((hi - lo) / _GRID, 1e-9)
    cx = np.clip(((xy[:, 0] - lo[0]) / cell[0]).astype(np.int64), 0, _GRID - 1)
    cy = np.clip(((xy[:, 1] - lo[1]) / cell[1]).astype(np.int64), 0, _GRID - 1)
    cid = (cx * _GRID + cy).astype(np.int16)
    order = np.argsort(cid, kind="stable")
    starts = np.searchsorted(cid[order], np.arange(_GRID * _GRID + 1))
    return lo, hi, cell, order, starts


def _in_window(grid, wlo, whi) -> np.ndarray | None:
    lo, hi, cell, order, starts = grid
    if whi[0] < lo[0] or wlo[0] > hi[0] or whi[1] < lo[1] or wlo[1] > hi[1]:
        return None
    x0, x1 = (int(np.floor((v - lo[0]) / cell[0])) for v in (wlo[0], whi[0]))
    y0, y1 = (int(np.floor((v - lo[1]) / cell[1])) for v in (wlo[1], whi[1]))
    x0, y0 = max(x0 - 1, 0), max(y0 - 1, 0)
    x1, y1 = min(x1 + 1, _GRID - 1), min(y1 + 1, _GRID - 1)
    parts = [order[starts[c * _GRID + y0]:starts[c * _GRID + y1 + 1]] for c in range(x0, x1 + 1)]
    return np.concatenate(parts) if parts else np.zeros(0, dtype=np.int64)


def _boundary_candidates(pmap: PoleMap, p0: np.ndarray, p1: np.ndarray, half_mm: float = 5.0
                         ) -> np.ndarray:
    """Moves that may cross some region's boundary: those whose bounding box meets a region's bounds
    without both ends being inside that (convex) region, or inside it in different stripes; moves
    longer than 2 * half_mm in X or Y are always candidates."""
    m = len(p0)
    lo_m = np.minimum(p0, p1)
    hi_m = np.maximum(p0, p1)
    half = (hi_m - lo_m) * 0.5
    cand = (half[:, :2] > half_mm).any(axis=1)
    short = np.nonzero(~cand)[0]
    if not len(short):
        return cand
    grid = _grid(((lo_m + hi_m) * 0.5)[short, :2])
    tol = 1e-6
    for r in pmap.regions:
        b = r.shape.bounds()
        if b is None or not (np.all(np.isfinite(b[0])) and np.all(np.isfinite(b[1]))):
            sub = np.arange(m)
        else:
            blo, bhi = np.asarray(b[0], dtype=float), np.asarray(b[1], dtype=float)
            w = _in_window(grid, blo[:2] - half_mm, bhi[:2] + half_mm)
            if w is None or not len(w):
                continue
            sel = short[w]
            meet = ((hi_m[sel] >= blo - tol) & (lo_m[sel] <= bhi + tol)).all(axis=1)
            sub = sel[meet]
        if not len(sub):
            continue
        if not isinstance(r.shape, _CONVEX):
            cand[sub] = True
            continue
        both = r.shape.contains(p0[sub]) & r.shape.contains(p1[sub])
        if r.stripes is not None:
            i0 = r.stripes.index(r.stripes.coordinate(p0[sub]))
            i1 = r.stripes.index(r.stripes.coordinate(p1[sub]))
            both &= i0 == i1
        cand[sub[~both]] = True
    return cand


def classify(pmap: PoleMap, p0: np.ndarray, p1: np.ndarray) -> tuple[np.ndarray, dict[int, list]]:
    """Same return as :func:`gcodemag.split.line_pieces`: (domain (m,), {row: pieces})."""
    m = len(p0)
    if m == 0:
        return np.zeros(0, dtype=np.int32), {}
    # Consecutive extrusions share their end points: look each vertex up once.
    joined = np.ones(m, dtype=bool)
    joined[1:] = ~(p0[1:] == p1[:-1]).all(axis=1)
    starts = np.nonzero(joined)[0]
    ids = domain_ids(pmap, np.concatenate([(p0 + p1) * 0.5, p1, p0[starts]]))
    mid, d1 = ids[:m], ids[m:2 * m]
    d0 = np.empty(m, dtype=ids.dtype)
    d0[1:] = d1[:-1]
    d0[starts] = ids[2 * m:]
    cand = np.nonzero((d0 != mid) | (d1 != mid) | _boundary_candidates(pmap, p0, p1))[0]
    splits: dict[int, list] = {}
    step = 65536
    for a in range(0, len(cand), step):
        rows = cand[a:a + step]
        dom, sp = line_pieces(pmap, p0[rows], p1[rows])
        mid[rows] = dom
        for r, pieces in sp.items():
            splits[int(rows[r])] = pieces
    return mid, splits
