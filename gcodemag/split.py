"""Exact domain pieces of extrusion moves: where a segment or an arc crosses the pole map's boundaries.

For straight moves every boundary is found analytically (planes of boxes, half-spaces, stripes and
polygon edges; cylinder walls by the quadratic, tangents included; mesh faces through the mesh's face
grid). The candidate crossings are a superset; the domain is then evaluated at the middle of each
interval between them, and only the crossings where the domain really changes are kept. Arcs are
solved in closed form against planes and the walls of cylinders parallel to Z, over every turn;
only meshes and tilted cylinders are sampled (0.1 mm / 2 degrees) and each change bisected.

Degenerate places are part of the contract: a move lying in a boundary plane crosses nothing there
(it lies in the closed set), a touching point (a tangent) is a candidate so that no interval's middle
falls on it, and a move starting near a plane never inherits its neighbour's domain.
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from .gcode.arcs import arc_geometries, arc_geometry, arc_point
from .polemap.model import PoleMap
from .polemap.shapes import TOL_MM, Cylinder, MeshShape

__all__ = ["line_pieces", "arc_pieces", "arc_geometry", "arc_point", "joined"]

#: A move starting this close to a plane never inherits its domain (well above the shapes' own
#: on-boundary tolerance, so every point a lookup could flip at is covered).
_ANCHOR_MM = 1e-6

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
    # Only the planes of the regions a move's bounds meet are candidates (pairs, not moves x planes).
    pair_row, pair_plane = pmap.planes_near(np.minimum(p0, p1), np.maximum(p0, p1))
    count, single = _crossings(pmap, p0, p1, pair_row, pair_plane)
    sub = np.nonzero(count > 0)[0]
    mid = _middle_domains(pmap, p0, p1, sub, pair_row, pair_plane)
    if extra:
        for rows, _ in extra:
            count[rows] += 2  # curved boundaries: the general path below
    # One axis-aligned plane crossed (the common case): its t is known already.
    one = np.nonzero((count == 1) & ~np.isnan(single))[0]
    t1 = single[one]
    keep = (t1 > tol_t[one]) & (t1 < 1.0 - tol_t[one])
    one, t1 = one[keep], t1[keep]
    # Several planes, or a tilted one: the t of each candidate plane of those rows.
    is_rest = (count >= 2) | ((count == 1) & np.isnan(single))
    rest = np.nonzero(is_rest)[0]
    if len(rest) and len(offsets):
        sel = np.flatnonzero(is_rest[pair_row])
        r_, k_ = pair_row[sel], pair_plane[sel]
        nx, ny, nz = normals[k_, 0], normals[k_, 1], normals[k_, 2]
        den = d[r_, 0] * nx + d[r_, 1] * ny + d[r_, 2] * nz
        num = offsets[k_] - (p0[r_, 0] * nx + p0[r_, 1] * ny + p0[r_, 2] * nz)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = num / den
        ok = (den != 0.0) & (t > tol_t[r_]) & (t < 1.0 - tol_t[r_])
        r_, t = r_[ok], t[ok]
        n_ok = np.bincount(r_, minlength=m)
        curved = np.zeros(m, dtype=bool)
        for rows, _ in extra:
            curved[rows] = True
        single_ok = (n_ok == 1) & ~curved
        lone = single_ok[r_]
        if lone.any():
            one = np.concatenate([one, r_[lone]])
            t1 = np.concatenate([t1, t[lone]])
        for r, tt in zip(r_[~lone].tolist(), t[~lone].tolist()):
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


def _middle_domains(pmap: PoleMap, p0: np.ndarray, p1: np.ndarray, sub: np.ndarray,
                    pair_row: np.ndarray, pair_plane: np.ndarray) -> np.ndarray:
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
    anchor |= _starts_on_plane(pmap, p0, pair_row, pair_plane)
    rows = np.nonzero(anchor)[0]
    out = np.empty(m, dtype=np.int32)
    out[rows] = pmap.domain_ids(mids[rows])
    last = np.where(anchor, np.arange(m), 0)
    np.maximum.accumulate(last, out=last)
    return out[last]


def _starts_on_plane(pmap: PoleMap, p0: np.ndarray, pair_row: np.ndarray,
                     pair_plane: np.ndarray) -> np.ndarray:
    """Moves starting on (or within _ANCHOR_MM of) a plane: the lookups may flip there, so such a
    move is looked up rather than inheriting. A superset only costs lookups. Tilted planes are
    those of the (move, plane) candidate pairs: a plane of a region whose bounds the move does not
    meet cannot flip a lookup at its start."""
    normals, offsets = pmap.planes
    on = np.zeros(len(p0), dtype=bool)
    general = np.ones(len(offsets), dtype=bool)
    for axis in range(3):
        on_axis = np.abs(normals[:, axis]) == 1.0
        if on_axis.any():
            general &= ~on_axis
            c = np.unique(offsets[on_axis] * normals[on_axis, axis])
            v = p0[:, axis]
            i = np.minimum(np.searchsorted(c, v - _ANCHOR_MM, side="left"), len(c) - 1)
            on |= np.abs(c[i] - v) <= _ANCHOR_MM
    tilted = np.flatnonzero(general[pair_plane])
    if len(tilted):
        r_, k_ = pair_row[tilted], pair_plane[tilted]
        near = np.abs(np.einsum("ij,ij->i", p0[r_], normals[k_]) - offsets[k_]) <= _ANCHOR_MM
        on[r_[near]] = True
    return on


def _crossings(pmap: PoleMap, p0: np.ndarray, p1: np.ndarray, pair_row: np.ndarray,
               pair_plane: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Planes strictly crossed by each move among its candidate (move, plane) pairs: (count (m,),
    t of the crossing where the only one is an axis-aligned plane, else NaN). An axis-aligned plane
    counts once per coordinate (a face's +x and -x planes are one); tilted ones by the sign of both
    ends."""
    normals, offsets = pmap.planes
    m = len(p0)
    count = np.zeros(m, dtype=np.int64)
    single = np.full(m, np.nan)
    if not len(pair_row):
        return count, single
    aligned_axis = np.argmax(np.abs(normals) == 1.0, axis=1)
    aligned = np.abs(normals[np.arange(len(normals)), aligned_axis]) == 1.0
    sel = np.flatnonzero(aligned[pair_plane])
    if len(sel):
        r_, k_ = pair_row[sel], pair_plane[sel]
        ax = aligned_axis[k_]
        c = offsets[k_] * normals[k_, ax]
        a, b = p0[r_, ax], p1[r_, ax]
        # Strictly between the ends: a move lying in a plane (a == b == c) crosses none.
        hit = (np.minimum(a, b) < c) & (c < np.maximum(a, b))
        r_, ax, c, a, b = r_[hit], ax[hit], c[hit], a[hit], b[hit]
        _, first = np.unique(np.column_stack([r_, ax, c]), axis=0, return_index=True)
        r_, c, a, b = r_[first], c[first], a[first], b[first]
        n_row = np.bincount(r_, minlength=m)
        count += n_row
        lone = n_row[r_] == 1
        single[r_[lone]] = (c[lone] - a[lone]) / (b[lone] - a[lone])
    sel = np.flatnonzero(~aligned[pair_plane])
    if len(sel):
        r_, k_ = pair_row[sel], pair_plane[sel]
        n, off = normals[k_], offsets[k_]
        s0 = np.einsum("ij,ij->i", p0[r_], n) - off
        s1 = np.einsum("ij,ij->i", p1[r_], n) - off
        crossed = np.bincount(r_[s0 * s1 < 0.0], minlength=m)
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


def arc_pieces(pmap: PoleMap, rows: np.ndarray,
               geo: np.ndarray | None = None) -> tuple[np.ndarray, dict[int, Pieces]]:
    """Domains of arc moves (MOVE_DTYPE rows with arc != 0; ``geo`` their arcs.arc_geometries if
    known). Same return shape as line_pieces.

    Every boundary that has a closed form is solved exactly on the arc, over all its turns: the
    map's planes (A cos a + B sin a = C on a flat arc; linear in t for a z-plane; between the
    critical points for a helix against a tilted plane) and the walls of cylinders parallel to Z
    (circle against circle). Other boundaries (meshes, tilted cylinders) are found by sampling and
    bisection. The domain is then looked up in the middle of every interval between candidates.
    """
    n = len(rows)
    dom = np.zeros(n, dtype=np.int32)
    out: dict[int, Pieces] = {}
    if n == 0:
        return dom, out
    geo = arc_geometries(rows) if geo is None else geo
    found = [_arc_plane_roots(pmap, rows, geo), _arc_wall_roots(pmap, rows, geo)]
    if _has_unsolved(pmap):
        found.append(_arc_sampled_changes(pmap, rows, geo))
    cand = np.concatenate(found)
    tol_t = TOL_MM / np.maximum(geo[:, 3], 1e-12)
    row_c = cand[:, 0].astype(np.int64)
    cand = cand[(cand[:, 1] > tol_t[row_c]) & (cand[:, 1] < 1.0 - tol_t[row_c])]
    cand = cand[np.lexsort((cand[:, 1], cand[:, 0]))]
    split_at = np.searchsorted(cand[:, 0], np.arange(n + 1), side="left")
    # Most arcs meet no boundary: one interval (0, 1) each; only the others are walked one by one.
    bounds = {j: _dedupe([0.0, *cand[split_at[j]:split_at[j + 1], 1].tolist(), 1.0], tol_t[j])
              for j in np.flatnonzero(split_at[1:] > split_at[:-1]).tolist()}
    n_int = np.ones(n, dtype=np.int64)
    for j, b in bounds.items():
        n_int[j] = len(b) - 1
    first = np.cumsum(n_int) - n_int
    row_of = np.repeat(np.arange(n), n_int)
    ta, tb = np.zeros(len(row_of)), np.ones(len(row_of))
    for j, b in bounds.items():
        ta[first[j]:first[j] + n_int[j]] = b[:-1]
        tb[first[j]:first[j] + n_int[j]] = b[1:]
    ids = pmap.domain_ids(_arc_points(rows[row_of], geo[row_of], (ta + tb) * 0.5))
    dom[:] = ids[first]
    ids = ids.tolist()
    for j, b in bounds.items():
        pieces = _merge(b, ids[first[j]:first[j] + n_int[j]])
        if len(pieces) > 1:
            out[j] = pieces
        else:
            dom[j] = pieces[0][2]
    return dom, out


def _arc_points(rows: np.ndarray, geo: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Points at fraction t along each arc (rows, geo and t of the same length) -> (n, 3)."""
    a = geo[:, 1] + geo[:, 2] * t
    return np.column_stack([rows["cx"] + geo[:, 0] * np.cos(a), rows["cy"] + geo[:, 0] * np.sin(a),
                            rows["z0"] + (rows["z1"] - rows["z0"]) * t])


def _trig_roots(a0, sweep, A, B, C) -> np.ndarray:
    """t (pairs, k) where A cos(a0 + sweep t) + B sin(a0 + sweep t) = C, NaN where none; every
    turn of the sweep is covered (k = 2 (turns + 2) columns)."""
    R = np.hypot(A, B)
    with np.errstate(divide="ignore", invalid="ignore"):
        # A tangency, even one lost to rounding (|C| a hair above R), must stay a candidate: the
        # middle of two crossings around it may be the touching point itself.
        ok = (R > 0.0) & (np.abs(C) <= R * (1.0 + 1e-9))
        half = np.arccos(np.clip(C / np.where(R > 0.0, R, 1.0), -1.0, 1.0))
    phi = np.arctan2(B, A)
    lo = np.minimum(a0, a0 + sweep)
    turns = int(np.max(np.abs(sweep)) // (2 * math.pi)) + 2 if len(a0) else 0
    cols = []
    for base in (phi + half, phi - half):
        first = base + 2 * math.pi * np.ceil((lo - base) / (2 * math.pi))
        for k in range(turns):
            with np.errstate(divide="ignore", invalid="ignore"):
                t = (first + 2 * math.pi * k - a0) / sweep
            cols.append(np.where(ok, t, np.nan))
    return np.column_stack(cols) if cols else np.zeros((len(a0), 0))


def _pairs(j: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(arc row, t) candidates, (k, 2), from a (pairs,) row index and (pairs, c) roots."""
    jj = np.broadcast_to(j[:, None], t.shape).ravel()
    tt = t.ravel()
    keep = (tt > 0.0) & (tt < 1.0)
    return np.column_stack([jj[keep], tt[keep]])


#: (arc, plane) pairs solved at once: bounds the temporaries for maps of many planes.
_ARC_PAIRS = 1 << 16


def _arc_bounds(rows: np.ndarray, geo: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A box around each arc: its end points and the circle's axis extremes its sweep passes, and its
    z range, grown by _ANCHOR_MM against rounding ((n, 3) x 2). Only the planes and walls of regions
    whose bounds meet it can change the domain along the arc."""
    r, a0, sweep = geo[:, 0], geo[:, 1], geo[:, 2]
    cx, cy = rows["cx"], rows["cy"]
    xs = [cx + r * np.cos(a0), cx + r * np.cos(a0 + sweep)]
    ys = [cy + r * np.sin(a0), cy + r * np.sin(a0 + sweep)]
    lo_a = np.minimum(a0, a0 + sweep)
    hi_a = np.maximum(a0, a0 + sweep)
    full = np.abs(sweep) >= 2 * math.pi
    for q, (ux, uy) in enumerate(((1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0))):
        ang = q * math.pi / 2
        # the first angle of this extreme at or above lo_a: is it within the sweep?
        within = full | (ang + np.ceil((lo_a - ang) / (2 * math.pi)) * 2 * math.pi <= hi_a)
        xs.append(np.where(within, cx + r * ux, xs[0]))
        ys.append(np.where(within, cy + r * uy, ys[0]))
    X, Y = np.array(xs), np.array(ys)
    lo = np.column_stack([X.min(axis=0), Y.min(axis=0), np.minimum(rows["z0"], rows["z1"])])
    hi = np.column_stack([X.max(axis=0), Y.max(axis=0), np.maximum(rows["z0"], rows["z1"])])
    return lo - _ANCHOR_MM, hi + _ANCHOR_MM


def _arc_plane_roots(pmap: PoleMap, rows: np.ndarray, geo: np.ndarray) -> np.ndarray:
    """Where every arc meets the planes of the regions near it: (k, 2) (arc row, t)."""
    if len(pmap.planes[1]) == 0:
        return np.zeros((0, 2))
    j, plane = pmap.planes_near(*_arc_bounds(rows, geo))
    found = [_arc_plane_roots_of(pmap, rows, geo, j[a:a + _ARC_PAIRS], plane[a:a + _ARC_PAIRS])
             for a in range(0, len(j), _ARC_PAIRS)]
    return np.concatenate(found) if found else np.zeros((0, 2))


def _arc_plane_roots_of(pmap: PoleMap, rows: np.ndarray, geo: np.ndarray, j: np.ndarray,
                        plane: np.ndarray) -> np.ndarray:
    """_arc_plane_roots for (arc row, plane id) pairs j, plane."""
    normals, offsets = pmap.planes
    nx, ny, nz = normals[plane, 0], normals[plane, 1], normals[plane, 2]
    d = offsets[plane]
    r, a0, sweep = geo[j, 0], geo[j, 1], geo[j, 2]
    cx, cy, z0 = rows["cx"][j], rows["cy"][j], rows["z0"][j]
    dz = (rows["z1"] - rows["z0"])[j]
    # n . (cx + r cos a, cy + r sin a, z0 + dz t) = d
    A, B, K = nx * r, ny * r, nz * dz
    C = d - nx * cx - ny * cy - nz * z0
    flat = K == 0.0
    out = [_pairs(j[flat], _trig_roots(a0[flat], sweep[flat], A[flat], B[flat], C[flat]))]
    level = ~flat & (A == 0.0) & (B == 0.0)      # a z-plane against a helix: linear in t
    out.append(_pairs(j[level], (C[level] / K[level])[:, None]))
    for p in np.nonzero(~flat & ~level)[0].tolist():  # a helix against a tilted plane (rare)
        ts = _helix_plane_roots(a0[p], sweep[p], A[p], B[p], K[p], C[p])
        out.append(np.column_stack([np.full(len(ts), j[p]), ts]))
    return np.concatenate(out)


def _helix_plane_roots(a0: float, sweep: float, A: float, B: float, K: float, C: float) -> list[float]:
    """t in (0, 1) with f(t) = A cos(a0 + sweep t) + B sin(a0 + sweep t) + K t - C = 0: f is
    monotone between its critical points (closed form), so each root is bracketed, then bisected."""
    def f(t: float) -> float:
        a = a0 + sweep * t
        return A * math.cos(a) + B * math.sin(a) + K * t - C

    # f'(t) = 0  <=>  (B sweep) cos a + (-A sweep) sin a = -K
    crit = _trig_roots(np.array([a0]), np.array([sweep]), np.array([B * sweep]),
                       np.array([-A * sweep]), np.array([-K]))[0]
    knots = [0.0, *sorted(float(t) for t in crit if 0.0 < t < 1.0), 1.0]
    roots = knots[1:-1]   # the critical points too: a touching there is a candidate
    for lo, hi in zip(knots[:-1], knots[1:]):
        f_lo, f_hi = f(lo), f(hi)
        if f_lo == 0.0:
            roots.append(lo)
        if f_lo * f_hi >= 0.0:
            continue
        for _ in range(60):
            mid = (lo + hi) * 0.5
            f_mid = f(mid)
            if (f_mid < 0.0) == (f_lo < 0.0):
                lo, f_lo = mid, f_mid
            else:
                hi = mid
        roots.append((lo + hi) * 0.5)
    return [t for t in roots if 0.0 < t < 1.0]


def _has_unsolved(pmap: PoleMap) -> bool:
    """Whether the map has boundaries with no closed form on an arc (meshes, tilted cylinders)."""
    return any(isinstance(r.shape, MeshShape) or
               (isinstance(r.shape, Cylinder) and abs(r.shape.axis[2]) != 1.0) for r in pmap.regions)


def _arc_wall_roots(pmap: PoleMap, rows: np.ndarray, geo: np.ndarray) -> np.ndarray:
    """Where the arcs' circles cross the walls of Z cylinders near them: |c + r u(a) - b|^2 = R^2,
    i.e. (c - b) . u(a) = (R^2 - r^2 - |c - b|^2) / 2r. (k, 2) (arc row, t)."""
    out = [np.zeros((0, 2))]
    walls = np.array([_is_z_cylinder(r.shape) for r in pmap.regions], dtype=bool)
    if not walls.any():
        return out[0]
    j, reg = pmap.regions_near(*_arc_bounds(rows, geo))
    keep = walls[reg]
    j, reg = j[keep], reg[keep]
    order = np.argsort(reg, kind="stable")
    for grp in np.split(order, np.flatnonzero(np.diff(reg[order])) + 1) if len(order) else []:
        cyl = pmap.regions[int(reg[grp[0]])].shape
        bx, by, radius = float(cyl.base[0]), float(cyl.base[1]), float(cyl.radius)
        jj = j[grp]
        r = geo[jj, 0]
        ax, ay = rows["cx"][jj] - bx, rows["cy"][jj] - by
        with np.errstate(divide="ignore", invalid="ignore"):
            C = (radius * radius - r * r - ax * ax - ay * ay) / (2.0 * r)
        out.append(_pairs(jj, _trig_roots(geo[jj, 1], geo[jj, 2], ax, ay, C)))
    return np.concatenate(out)


def _is_z_cylinder(shape) -> bool:
    return isinstance(shape, Cylinder) and abs(shape.axis[2]) == 1.0


def _arc_sampled_changes(pmap: PoleMap, rows: np.ndarray, geo: np.ndarray) -> np.ndarray:
    """Domain changes found by sampling every 0.1 mm / 2 degrees and bisecting each change to
    1e-10 of the sweep: for boundaries with no closed form on an arc. (k, 2) (arc row, t)."""
    ks = [max(4, math.ceil(g[3] / 0.1), math.ceil(abs(g[2]) / math.radians(2.0))) for g in geo]
    row_of = np.repeat(np.arange(len(rows)), ks)
    t = np.concatenate([(np.arange(k) + 0.5) / k for k in ks])
    ids = pmap.domain_ids(_arc_points(rows[row_of], geo[row_of], t))
    change = np.nonzero((ids[1:] != ids[:-1]) & (row_of[1:] == row_of[:-1]))[0]
    if not len(change):
        return np.zeros((0, 2))
    j = row_of[change]
    lo, hi, a_id = t[change], t[change + 1], ids[change]
    for _ in range(34):
        tm = (lo + hi) * 0.5
        same = pmap.domain_ids(_arc_points(rows[j], geo[j], tm)) == a_id
        lo, hi = np.where(same, tm, lo), np.where(same, hi, tm)
    return np.column_stack([j, (lo + hi) * 0.5])


def joined(pieces: list, same: Callable[[int, int], bool]) -> list:
    """Neighbouring pieces whose domains are ``same`` joined into one (keeping the first's domain)."""
    merged = [pieces[0]]
    for t0, t1, dom in pieces[1:]:
        if same(merged[-1][2], dom):
            merged[-1] = (merged[-1][0], t1, merged[-1][2])
        else:
            merged.append((t0, t1, dom))
    return merged
