"""Exact domain pieces of extrusion moves: where a segment or an arc crosses the pole map's boundaries.

For straight moves every boundary is found analytically (planes of boxes, half-spaces, stripes and
polygon edges; cylinder walls by the quadratic; meshes by ray casting). The candidate crossings are a
superset; the domain is then evaluated at the middle of each interval between them, and only the
crossings where the domain really changes are kept. Arcs are sampled along the angle and every change
is bisected to 1e-10 of the sweep, so any boundary shape splits them into sub-arcs (a domain narrower than
the sampling step, 0.1 mm or 2 degrees, could be missed on an arc; none is on a straight move).
"""

from __future__ import annotations

import math

import numpy as np

from .gcode.arcs import arc_geometry, arc_point
from .polemap.model import PoleMap
from .polemap.shapes import TOL_MM

__all__ = ["line_pieces", "arc_pieces", "arc_geometry", "arc_point"]

#: A piece list for one move: list of (t_start, t_end, domain_id), t in [0, 1] along the move.
Pieces = list[tuple[float, float, int]]


def line_pieces(pmap: PoleMap, p0: np.ndarray, p1: np.ndarray) -> tuple[np.ndarray, dict[int, Pieces]]:
    """Domains of straight moves.

    p0, p1 : (m, 3) float, bed mm
    Returns (domain (m,) int for every move's middle, {row: pieces} for the moves that must be split).
    """
    m = len(p0)
    if m == 0:
        return np.zeros(0, dtype=np.int32), {}
    d = p1 - p0
    length = np.sqrt(np.einsum("ij,ij->i", d, d))
    tol_t = TOL_MM / np.maximum(length, 1e-12)
    cand: dict[int, list[float]] = {}
    out: dict[int, Pieces] = {}
    normals, offsets = pmap.planes
    extra = pmap.segment_crossings(p0, p1)
    # Only moves that reach across some plane need the (moves x planes) work below; for the
    # axis-aligned planes (box faces, stripes) that is a sorted search per axis.
    count, single = _crossings(pmap, p0, p1)
    sub = np.nonzero(count > 0)[0]
    mid = _middle_domains(pmap, p0, p1, sub)
    if extra:
        for rows, _ in extra:
            count[rows] += 2  # curved boundaries: the general path below
    # One axis-aligned plane crossed (the common case): its t is known already.
    one = np.nonzero((count == 1) & ~np.isnan(single))[0]
    t1 = single[one]
    keep = (t1 > tol_t[one]) & (t1 < 1.0 - tol_t[one])
    one, t1 = one[keep], t1[keep]
    # Several planes, or a tilted one: every plane's t for those rows only.
    rest = np.nonzero((count >= 2) | ((count == 1) & np.isnan(single)))[0]
    if len(rest) and len(offsets):
        sp0, sd, stol = p0[rest], d[rest], tol_t[rest]
        nx, ny, nz = normals[:, 0], normals[:, 1], normals[:, 2]
        den = sd[:, 0:1] * nx + sd[:, 1:2] * ny + sd[:, 2:3] * nz
        num = offsets[None, :] - (sp0[:, 0:1] * nx + sp0[:, 1:2] * ny + sp0[:, 2:3] * nz)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = num / den
        ok = (den != 0.0) & (t > stol[:, None]) & (t < 1.0 - stol[:, None])
        n_ok = ok.sum(axis=1)
        curved = np.zeros(m, dtype=bool)
        for rows, _ in extra:
            curved[rows] = True
        single_ok = (n_ok == 1) & ~curved[rest]
        if single_ok.any():
            sel = np.nonzero(single_ok)[0]
            one = np.concatenate([one, rest[sel]])
            t1 = np.concatenate([t1, t[sel, np.argmax(ok[sel], axis=1)]])
        multi = np.nonzero(~single_ok & (n_ok >= 1))[0]
        if len(multi):
            rr, cc = np.nonzero(ok[multi])
            for r, tt in zip(rest[multi][rr].tolist(), t[multi[rr], cc].tolist()):
                cand.setdefault(r, []).append(tt)
    if len(one):
        # compare the two halves' domains, all rows at once
        ha = p0[one] + (t1 * 0.5)[:, None] * d[one]
        hb = p0[one] + ((1.0 + t1) * 0.5)[:, None] * d[one]
        ids = pmap.domain_ids(np.concatenate([ha, hb]))
        da, db = ids[:len(one)], ids[len(one):]
        diff = da != db
        out.update({r: [(0.0, tt, a_), (tt, 1.0, b_)] for r, tt, a_, b_ in zip(
            one[diff].tolist(), t1[diff].tolist(), da[diff].tolist(), db[diff].tolist())})
        same = one[~diff]
        mid[same] = da[~diff]
    for rows, ts in extra:
        keep = (ts > tol_t[rows]) & (ts < 1.0 - tol_t[rows])
        for r, tt in zip(rows[keep].tolist(), ts[keep].tolist()):
            cand.setdefault(r, []).append(tt)
    for r in cand:
        out.pop(r, None)
    if not cand:
        return mid, out
    # Evaluate the domain in the middle of every interval of every candidate row at once, then
    # join neighbouring intervals of one domain, all rows together.
    order = sorted(cand)
    bounds = [_dedupe([0.0, *sorted(cand[r]), 1.0], tol_t[r]) for r in order]
    n_int = np.fromiter((len(ts) - 1 for ts in bounds), dtype=np.int64, count=len(order))
    flat = np.fromiter((t for ts in bounds for t in ts), dtype=np.float64,
                       count=int(n_int.sum()) + len(order))
    first_bound = np.concatenate([[0], np.cumsum(n_int + 1)[:-1]])   # each row's first boundary
    first_int = np.concatenate([[0], np.cumsum(n_int)[:-1]])         # each row's first interval
    total = int(n_int.sum())
    row_of = np.repeat(np.arange(len(order)), n_int)
    ia = first_bound[row_of] + (np.arange(total) - first_int[row_of])  # interval start boundary
    ta, tb = flat[ia], flat[ia + 1]
    rows = np.asarray(order, dtype=np.int64)[row_of]
    ids = pmap.domain_ids(p0[rows] + ((ta + tb) * 0.5)[:, None] * d[rows])
    last_of_row = np.zeros(total, dtype=bool)
    last_of_row[first_int + n_int - 1] = True
    ends = last_of_row.copy()
    ends[:-1] |= ids[1:] != ids[:-1]                  # a piece ends where the domain changes
    starts = np.concatenate([[True], ends[:-1]])      # ... and the next one starts after it
    t0 = ta[starts].tolist()
    t1 = tb[ends].tolist()
    dom = ids[ends].tolist()
    per_row = np.bincount(row_of[ends], minlength=len(order)).tolist()
    k = 0
    for r, n in zip(order, per_row):
        if n > 1:
            out[r] = list(zip(t0[k:k + n], t1[k:k + n], dom[k:k + n]))
        else:
            mid[r] = dom[k]
        k += n
    return mid, out


def _middle_domains(pmap: PoleMap, p0: np.ndarray, p1: np.ndarray, sub: np.ndarray) -> np.ndarray:
    """Domain at the middle of every move.

    When every boundary of the map lies on its planes, a move that crosses no plane lies in one
    cell of the planes' arrangement, so a move that continues one like it (same start as the
    previous end, not starting on a plane) is in the same domain: only the other moves (after a
    travel, after a crossing, starting on a plane) are looked up, and the rest inherit.
    """
    m = len(p0)
    mids = (p0 + p1) * 0.5
    if not pmap.planar or m < 2:
        return pmap.domain_ids(mids)
    crossing = np.zeros(m, dtype=bool)
    crossing[sub] = True
    anchor = crossing.copy()
    anchor[0] = True
    anchor[1:] |= crossing[:-1] | ~np.all(p0[1:] == p1[:-1], axis=1)
    anchor |= _starts_on_plane(pmap, p0)
    rows = np.nonzero(anchor)[0]
    out = np.empty(m, dtype=np.int32)
    out[rows] = pmap.domain_ids(mids[rows])
    last = np.where(anchor, np.arange(m), 0)
    np.maximum.accumulate(last, out=last)
    return out[last]


def _starts_on_plane(pmap: PoleMap, p0: np.ndarray) -> np.ndarray:
    normals, offsets = pmap.planes
    on = np.zeros(len(p0), dtype=bool)
    general = np.ones(len(offsets), dtype=bool)
    for axis in range(3):
        on_axis = np.abs(normals[:, axis]) == 1.0
        if on_axis.any():
            general &= ~on_axis
            on |= np.isin(p0[:, axis], offsets[on_axis] * normals[on_axis, axis])
    if general.any():
        on |= np.any(p0 @ normals[general].T == offsets[general], axis=1)
    return on


def _crossings(pmap: PoleMap, p0: np.ndarray, p1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Planes strictly crossed by each move: (count (m,), t of the crossing where the only one is an
    axis-aligned plane, else NaN). Axis-aligned planes (box faces, stripes) are counted with a sorted
    search per axis; tilted planes by the sign of both ends."""
    normals, offsets = pmap.planes
    m = len(p0)
    count = np.zeros(m, dtype=np.int64)
    single = np.full(m, np.nan)
    if not len(offsets):
        return count, single
    general = np.ones(len(offsets), dtype=bool)
    for axis in range(3):
        on_axis = np.abs(normals[:, axis]) == 1.0
        if not on_axis.any():
            continue
        general &= ~on_axis
        c = np.unique(offsets[on_axis] * normals[on_axis, axis])
        a, b = p0[:, axis], p1[:, axis]
        i0 = np.searchsorted(c, np.minimum(a, b), side="right")
        n_ax = np.searchsorted(c, np.maximum(a, b), side="left") - i0
        count += n_ax
        one = np.nonzero(n_ax == 1)[0]
        single[one] = (c[i0[one]] - a[one]) / (b[one] - a[one])
    if general.any():
        n, off = normals[general], offsets[general]
        crossed = ((p0 @ n.T - off) * (p1 @ n.T - off) < 0.0).sum(axis=1)
        count += crossed
        single[crossed > 0] = np.nan
    single[count != 1] = np.nan
    return count, single


def _dedupe(ts: list[float], tol: float) -> list[float]:
    out = [ts[0]]
    for t in ts[1:-1]:
        if t - out[-1] > tol:
            out.append(t)
    if ts[-1] - out[-1] <= tol and len(out) > 1:
        out.pop()
    out.append(ts[-1])
    return out


def _merge(ts: list[float], ids: list[int]) -> Pieces:
    pieces: Pieces = []
    start = ts[0]
    for j, dom in enumerate(ids):
        if j + 1 < len(ids) and ids[j + 1] == dom:
            continue
        pieces.append((start, ts[j + 1], dom))
        start = ts[j + 1]
    return pieces


def arc_pieces(pmap: PoleMap, rows: np.ndarray) -> tuple[np.ndarray, dict[int, Pieces]]:
    """Domains of arc moves (MOVE_DTYPE rows with arc != 0). Same return shape as line_pieces."""
    n = len(rows)
    dom = np.zeros(n, dtype=np.int32)
    out: dict[int, Pieces] = {}
    if n == 0:
        return dom, out
    geo = []
    samples = []
    counts = []
    for row in rows:
        r, a0, sweep = arc_geometry(row["x0"], row["y0"], row["x1"], row["y1"], row["cx"], row["cy"],
                                    row["arc"] == 2, int(row["turns"]))
        length = math.hypot(abs(sweep) * r, row["z1"] - row["z0"])
        k = max(4, math.ceil(length / 0.1), math.ceil(abs(sweep) / math.radians(2.0)))
        t = np.linspace(0.0, 1.0, k + 1)
        geo.append((r, a0, sweep, length))
        samples.append(arc_point(row["cx"], row["cy"], r, a0, sweep, row["z0"], row["z1"],
                                 (t[:-1] + t[1:]) * 0.5))
        counts.append(k)
    ids = pmap.domain_ids(np.concatenate(samples))
    k0 = 0
    for j, (row, (r, a0, sweep, length), k) in enumerate(zip(rows, geo, counts)):
        seg = ids[k0:k0 + k]
        k0 += k
        if np.all(seg == seg[0]):
            dom[j] = seg[0]
            continue
        change = np.nonzero(seg[1:] != seg[:-1])[0]
        ts = [0.0]
        for c in change.tolist():
            lo, hi = (c + 0.5) / k, (c + 1.5) / k
            a_id = seg[c]
            for _ in range(34):
                tm = (lo + hi) * 0.5
                p = arc_point(row["cx"], row["cy"], r, a0, sweep, row["z0"], row["z1"], tm)
                if pmap.domain_ids(p[None, :])[0] == a_id:
                    lo = tm
                else:
                    hi = tm
            ts.append((lo + hi) * 0.5)
        ts.append(1.0)
        tol_t = TOL_MM / max(length, 1e-12)
        ts = _dedupe(ts, tol_t)
        tm = (np.asarray(ts[:-1]) + np.asarray(ts[1:])) * 0.5
        mids = arc_point(row["cx"], row["cy"], r, a0, sweep, row["z0"], row["z1"], tm)
        pieces = _merge(ts, pmap.domain_ids(mids).tolist())
        if len(pieces) > 1:
            out[j] = pieces
        else:
            dom[j] = pieces[0][2]
    return dom, out
