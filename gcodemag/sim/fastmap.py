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


def _grid(xy: np.ndarray):
    """Bucket points by a 64 x 64 grid over their XY extent: (lo, cell, order, starts)."""
    lo = xy.min(axis=0)
    hi = xy.max(axis=0)
    cell = np.maximum((hi - lo) / _GRID, 1e-9)
    cx = np.clip(((xy[:, 0] - lo[0]) / cell[0]).astype(np.int64), 0, _GRID - 1)
    cy = np.clip(((xy[:, 1] - lo[1]) / cell[1]).astype(np.int64), 0, _GRID - 1)
    cid = (cx * _GRID + cy).astype(np.int16)  # small ints: numpy's stable sort is a radix sort
    order = np.argsort(cid, kind="stable")
    starts = np.searchsorted(cid[order], np.arange(_GRID * _GRID + 1))
    return lo, hi, cell, order, starts


def _ranges(grid, blo, bhi, n) -> list[tuple[int, int]]:
    """Index ranges (in grid order) of the cells the XY window [blo, bhi] touches (one cell margin,
    so the cell arithmetic never loses a point on the bounds)."""
    if blo is None:
        return [(0, n)]
    lo, hi, cell, _, starts = grid
    if bhi[0] < lo[0] or blo[0] > hi[0] or bhi[1] < lo[1] or blo[1] > hi[1]:
        return []
    x0, x1 = (int(np.floor((v - lo[0]) / cell[0])) for v in (blo[0], bhi[0]))
    y0, y1 = (int(np.floor((v - lo[1]) / cell[1])) for v in (blo[1], bhi[1]))
    x0, y0 = max(x0 - 1, 0), max(y0 - 1, 0)
    x1, y1 = min(x1 + 1, _GRID - 1), min(y1 + 1, _GRID - 1)
    out: list[tuple[int, int]] = []
    for c in range(x0, x1 + 1):
        a, b = int(starts[c * _GRID + y0]), int(starts[c * _GRID + y1 + 1])
        if b <= a:
            continue
        if out and out[-1][1] == a:
            out[-1] = (out[-1][0], b)
        else:
            out.append((a, b))
    return out


def _bounds(shape):
    b = shape.bounds()
    if b is None:
        return None, None
    blo, bhi = np.asarray(b[0], dtype=float), np.asarray(b[1], dtype=float)
    if not (np.all(np.isfinite(blo[:2])) and np.all(np.isfinite(bhi[:2]))):
        return None, None
    return blo, bhi


def _contains(shape, x, y, z) -> np.ndarray:
    """shape.contains on coordinate columns; boxes compared axis by axis (same closed bounds)."""
    if isinstance(shape, Box):
        lo, hi = shape.lo, shape.hi
        return ((x >= lo[0]) & (x <= hi[0]) & (y >= lo[1]) & (y <= hi[1]) & (z >= lo[2])
                & (z <= hi[2]))
    return shape.contains(np.column_stack([x, y, z]))


def _stripe_index(stripes, x, y, z) -> np.ndarray:
    ax = stripes.axis
    return stripes.index(x * ax[0] + y * ax[1] + z * ax[2])


def domain_ids(pmap: PoleMap, pts: np.ndarray) -> np.ndarray:
    """pts : (n, 3) float, bed mm -> (n,) int domain ids, as ``pmap.domain_ids``."""
    pts = np.asarray(pts, dtype=float).reshape(-1, 3)
    n = len(pts)
    out = np.zeros(n, dtype=np.int32)
    if n == 0:
        return out
    grid = _grid(pts[:, :2])
    order = grid[3]
    xs, ys, zs = (np.ascontiguousarray(pts[order, a]) for a in range(3))
    out_s = np.zeros(n, dtype=np.int32)
    for r, first in zip(pmap.regions, _first_ids(pmap)):
        blo, bhi = _bounds(r.shape)
        for a, b in _ranges(grid, blo, bhi, n):
            x, y, z = xs[a:b], ys[a:b], zs[a:b]
            inside = _contains(r.shape, x, y, z)
            view = out_s[a:b]
            if r.stripes is None:
                view[inside] = first
            else:
                idx = _stripe_index(r.stripes, x, y, z)
                hit = inside & (idx >= 0)
                view[hit] = first + idx[hit]
    out[order] = out_s
    return out


def _boundary_candidates(pmap: PoleMap, p0: np.ndarray, p1: np.ndarray, half_mm: float = 5.0
                         ) -> np.ndarray:
    """Moves that may cross some region's boundary: those whose bounding box meets a region's bounds
    without both ends being inside that (convex) region, or inside it in different stripes; moves
    longer than 2 * half_mm in X or Y are always candidates."""
    lo_m = np.minimum(p0, p1)
    hi_m = np.maximum(p0, p1)
    half = (hi_m - lo_m) * 0.5
    cand = (half[:, :2] > half_mm).any(axis=1)
    short = np.nonzero(~cand)[0]
    if not len(short):
        return cand
    grid = _grid(((lo_m + hi_m) * 0.5)[short, :2])
    rows = short[grid[3]]           # move index of each position in grid order
    ns = len(rows)
    lo_s = [np.ascontiguousarray(lo_m[rows, a]) for a in range(3)]
    hi_s = [np.ascontiguousarray(hi_m[rows, a]) for a in range(3)]
    a_s = [np.ascontiguousarray(p0[rows, a]) for a in range(3)]
    b_s = [np.ascontiguousarray(p1[rows, a]) for a in range(3)]
    cand_s = np.zeros(ns, dtype=bool)
    tol = 1e-6
    for r in pmap.regions:
        blo, bhi = _bounds(r.shape)
        win = None if blo is None else (blo[:2] - half_mm, bhi[:2] + half_mm)
        for a, b in _ranges(grid, None if win is None else win[0], None if win is None else win[1], ns):
            if blo is None:
                meet = np.ones(b - a, dtype=bool)
            else:
                meet = (hi_s[0][a:b] >= blo[0] - tol) & (lo_s[0][a:b] <= bhi[0] + tol)
                for k in (1, 2):
                    meet &= (hi_s[k][a:b] >= blo[k] - tol) & (lo_s[k][a:b] <= bhi[k] + tol)
            j = np.nonzero(meet)[0] + a
            if not len(j):
                continue
            if not isinstance(r.shape, _CONVEX):
                cand_s[j] = True
                continue
            e0 = [a_s[k][j] for k in range(3)]
            e1 = [b_s[k][j] for k in range(3)]
            both = _contains(r.shape, *e0) & _contains(r.shape, *e1)
            if r.stripes is not None:
                both &= _stripe_index(r.stripes, *e0) == _stripe_index(r.stripes, *e1)
            cand_s[j[~both]] = True
    cand[rows[cand_s]] = True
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
