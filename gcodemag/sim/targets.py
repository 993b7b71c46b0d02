"""Target polarity along every extrusion bead, decided from point membership alone.

This is the check's own answer to "which domain should this bead be in, and where does that change",
written from the pole map's spec (:meth:`PoleMap.domain_ids` and the shapes' closed predicates) and
sharing no code with the splitter that ``process`` uses (``gcodemag/split.py``): a blind spot of the
splitter must show up as a misplacement here, not be inherited.

Method: tracing with distance bounds. At a point of a bead, every region gives a lower bound on how far
along the bead (straight moves: along the ray; arcs: in the ball, which holds for arc length too since
a chord is never longer than its arc) its membership and stripe index cannot change
(:func:`.bounds.membership_bound` and the stripe planes here); the minimum over the regions near the bead
is a stretch over which the domain is certainly constant. The tracer steps past that stretch by
``STEP_PAST_MM``, compares the domain there with the current one and records a change where it
differs. A bead whose first bound covers its whole length is done in one step; most are.

Guarantee: where the bounds keep coming out shorter than ``FLOOR_MM`` (a bead grazing a curved
boundary, a bead lying in a mesh face), the tracer takes steps of ``FLOOR_MM`` and bisects a step
whose two ends differ; so no domain that covers at least ``FLOOR_MM`` of a bead is missed, and every
change is placed within ``STEP_PAST_MM``. Pieces shorter than the caller's tolerance (the output's
coordinate precision) are not domains the file could express: they join their longer neighbour.
"""

from __future__ import annotations

import math

import numpy as np

from ..gcode.arcs import arc_geometries, arc_point
from ..polemap.shapes import _ON_MM, Box, Cylinder, MeshShape, Prism
from .bounds import box_membership_bound, halfspace_ray_mm, membership_bound

__all__ = ["TargetPlacer", "FLOOR_MM", "STEP_PAST_MM"]

#: Shortest step when the bounds stall: the width of the narrowest domain that may be missed.
FLOOR_MM = 1e-4
#: A certified step lands this far past its bound, so the tracer crosses a boundary it reaches. More
#: than twice the shapes' on-boundary band (``_ON_MM``, 1e-9 mm): a bead that starts on a boundary
#: (every piece of a processed file does) is past the band at its first point, not given a sliver
#: of the neighbouring domain there.
STEP_PAST_MM = 4e-9
#: Bisection of a floor step down to STEP_PAST_MM.
_BISECT = math.ceil(math.log2(FLOOR_MM / STEP_PAST_MM))
#: Bounds below the floor this many times running switch a bead to floor steps.
_STALL = 2
#: A straight bead's box is grown by this to list the regions that may hold its first point: more
#: than any shape's closed set reaches past its bounds (_ON_MM, and rounding for curved shapes).
_START_PAD_MM = 1e-5

Pieces = list[tuple[float, float, int]]


class TargetPlacer:
    """Domains along beads for one pole map: :meth:`lines` for straight moves, :meth:`arcs` for G2/G3."""

    def __init__(self, pmap) -> None:
        self.pmap = pmap
        regs = pmap.regions
        self.n_regions = len(regs)
        self._arc_centres = None   # (cx, cy) per bead while arcs are traced
        # straight beads need hulls only for shapes whose ray bound is not exact
        self.needs_hull = any(isinstance(r.shape, (Prism, MeshShape)) for r in regs)
        self.is_box = np.array([isinstance(r.shape, Box) for r in regs], dtype=bool)
        self.box_lo = np.array([r.shape.lo if isinstance(r.shape, Box) else np.zeros(3) for r in regs]
                               ).reshape(-1, 3)
        self.box_hi = np.array([r.shape.hi if isinstance(r.shape, Box) else np.zeros(3) for r in regs]
                               ).reshape(-1, 3)
        bounds = [r.shape.bounds() for r in regs]
        self.striped = [k for k, r in enumerate(regs) if r.stripes is not None and bounds[k] is not None]
        self.unbounded = np.array([k for k, b in enumerate(bounds) if b is None], dtype=np.int64)
        self.bounded = np.array([k for k, b in enumerate(bounds) if b is not None], dtype=np.int64)
        #: every region a pair can name is a box (pairs list bounded regions only)
        self.all_boxes = bool(len(self.bounded)) and bool(self.is_box[self.bounded].all())
        self.lo = np.array([bounds[k][0] for k in self.bounded]).reshape(-1, 3)
        self.hi = np.array([bounds[k][1] for k in self.bounded]).reshape(-1, 3)
        self.lo_cols = [self.lo[:, k].copy() for k in range(3)]
        self.hi_cols = [self.hi[:, k].copy() for k in range(3)]
        # Domain ids as the map numbers them: 0 the default, then each region's own in map order.
        self.first_id = 1 + np.concatenate([[0], np.cumsum([r.n_domains for r in regs])[:-1]]
                                           ).astype(np.int64)
        self.n_ids = 1 + sum(r.n_domains for r in regs)
        # Box.contains's own faces
        self.box_lo_on = self.box_lo - _ON_MM
        self.box_hi_on = self.box_hi + _ON_MM
        self.plain_box = self.is_box & np.array([r.stripes is None for r in regs], dtype=bool)
        self._grid()

    # -- which regions can matter to which bead ------------------------------------------------------
    def _grid(self) -> None:
        """A grid over the bounded regions' XY extent, each cell listing the regions meeting it."""
        nb = len(self.bounded)
        self.grid = None
        if nb < 8:
            return
        g = int(min(64, max(4, round(math.sqrt(nb)))))
        glo = self.lo[:, :2].min(axis=0)
        ghi = self.hi[:, :2].max(axis=0)
        cell = np.maximum((ghi - glo) / g, 1e-9)
        c0 = np.clip(np.floor((self.lo[:, :2] - glo) / cell).astype(int), 0, g - 1)
        c1 = np.clip(np.floor((self.hi[:, :2] - glo) / cell).astype(int), 0, g - 1)
        lists: list[list[int]] = [[] for _ in range(g * g)]
        for j in range(nb):
            for cx in range(c0[j, 0], c1[j, 0] + 1):
                for cy in range(c0[j, 1], c1[j, 1] + 1):
                    lists[cx * g + cy].append(j)
        width = max(1, max(len(v) for v in lists))
        table = np.full((g * g, width), -1, dtype=np.int64)
        for c, v in enumerate(lists):
            table[c, :len(v)] = v
        self.grid = (g, glo, ghi, cell, table)

    def _pairs(self, blo: np.ndarray, bhi: np.ndarray, pad_mm: float = 0.0
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(bead, region) pairs, sorted by bead, of every bounded region whose bounds meet the bead's
        box grown by ``pad_mm`` (a pair may repeat: that costs time, never correctness), and which
        of them meet the box itself. Unbounded regions meet every bead and are not listed.

        A region whose bounds miss a bead's box holds none of the bead: its membership is constant
        (false) along it, so it cannot change the domain there."""
        if not len(self.bounded):
            z = np.zeros(0, dtype=np.int64)
            return z, z, np.zeros(0, dtype=bool)
        plo, phi = (blo - pad_mm, bhi + pad_mm) if pad_mm else (blo, bhi)
        if self.grid is None:
            hit = np.all((phi[:, None, :] >= self.lo[None]) & (plo[:, None, :] <= self.hi[None]), axis=2)
            b, j = np.nonzero(hit)
        else:
            b, j = self._grid_pairs(plo, phi)
        if pad_mm:
            exact = (bhi[b, 0] >= self.lo_cols[0][j]) & (blo[b, 0] <= self.hi_cols[0][j])
            for k in (1, 2):
                exact &= (bhi[b, k] >= self.lo_cols[k][j]) & (blo[b, k] <= self.hi_cols[k][j])
        else:
            exact = np.ones(len(b), dtype=bool)
        return b, self.bounded[j], exact

    def _grid_pairs(self, blo, bhi):
        g, glo, ghi, cell, table = self.grid
        # (column by column: numpy reduces short trailing axes slowly, and this runs on every bead)
        c0 = np.clip(np.floor((blo[:, :2] - glo) / cell).astype(np.int64), 0, g - 1)
        c1 = np.clip(np.floor((bhi[:, :2] - glo) / cell).astype(np.int64), 0, g - 1)
        meets_grid = (bhi[:, 0] >= glo[0]) & (blo[:, 0] <= ghi[0]) & (bhi[:, 1] >= glo[1]) & \
            (blo[:, 1] <= ghi[1])
        beads = np.nonzero(meets_grid)[0]
        a0, a1 = c0[beads], c1[beads]
        ny = a1[:, 1] - a0[:, 1] + 1
        ncell = (a1[:, 0] - a0[:, 0] + 1) * ny
        if (ncell == 1).all():   # every bead within one cell
            cells = a0[:, 0] * g + a0[:, 1]
            cell_bead = beads
        else:
            # every cell of each bead's box, bead after bead (a region may come twice)
            rep = np.repeat(np.arange(len(beads)), ncell)
            k = np.arange(len(rep)) - np.repeat(np.cumsum(ncell) - ncell, ncell)
            cells = (a0[rep, 0] + k // ny[rep]) * g + a0[rep, 1] + k % ny[rep]
            cell_bead = beads[rep]
        cand = table[cells]                  # (cells, regions listed per cell), -1 padded
        jj = np.maximum(cand, 0)
        ok = cand >= 0
        for k in range(3):
            ok &= (bhi[cell_bead, k][:, None] >= self.lo_cols[k][jj]) & \
                (blo[cell_bead, k][:, None] <= self.hi_cols[k][jj])
        r, c = np.nonzero(ok)                # row-major: in bead order
        return cell_bead[r], cand[r, c]

    # -- the domain at the first point of straight beads -----------------------------------------
    def _domains_at(self, pts, pb, pr) -> np.ndarray:
        """Domain id at each bead's point (pts (m, 3)), as :meth:`PoleMap.domain_ids` defines it
        (of the regions holding the point, the last in the map wins; a striped region's stripe by
        :meth:`Stripes.index`), from the candidate pairs (pb, pr) of a box around each point and the
        unbounded regions. Box membership is Box.contains's comparison, on the pairs at once."""
        regions = self.pmap.regions
        bead = [pb]
        reg = [pr]
        dom = [np.where(self.plain_box[pr], self.first_id[pr], -1)]
        q = pts[pb]
        if len(pb):
            lo, hi = self.box_lo_on[pr], self.box_hi_on[pr]
            ok = (q[:, 0] >= lo[:, 0]) & (q[:, 0] <= hi[:, 0])
            for k in (1, 2):
                ok &= (q[:, k] >= lo[:, k]) & (q[:, k] <= hi[:, k])
            dom[0] = np.where(ok, dom[0], -1)
            ask = np.flatnonzero(~self.plain_box[pr])
            if len(ask):
                for k in np.unique(pr[ask]).tolist():
                    sel = ask[pr[ask] == k]
                    dom[0][sel] = self._region_domains(regions[k], k, q[sel])
        m = len(pts)
        for k in self.unbounded.tolist():
            bead.append(np.arange(m))
            reg.append(np.full(m, k, dtype=np.int64))
            dom.append(self._region_domains(regions[k], k, pts))
        bead, reg, dom = np.concatenate(bead), np.concatenate(reg), np.concatenate(dom)
        hit = dom >= 0
        # the latest region holding the point: the largest (region, domain) code per bead
        code = np.full(m, -1, dtype=np.int64)
        np.maximum.at(code, bead[hit], reg[hit] * self.n_ids + dom[hit])
        return np.where(code >= 0, code % self.n_ids, 0)

    def _region_domains(self, r, k, pts) -> np.ndarray:
        """Domain id of region ``r`` (index k) at each point, -1 where it does not hold it."""
        inside = r.shape.contains(pts)
        if r.stripes is None:
            return np.where(inside, self.first_id[k], -1)
        idx = r.stripes.index(r.stripes.coordinate(pts))
        return np.where(inside & (idx >= 0), self.first_id[k] + idx, -1)

    # -- the bound at a set of points ----------------------------------------------------------------
    def _bound(self, pb, pr, pts, direction, hull_lo, hull_hi, n_beads, first, bead_pts,
               bead_dir, bead_hlo, bead_hhi) -> np.ndarray:
        """Per bead, the least bound over its pairs (pb, pr: bead and region of each pair, sorted by
        bead; pts, direction, hulls: one row per pair; first: index of each bead's first pair) and
        over the unbounded regions (bead_*: one row per bead)."""
        out = np.full(n_beads, np.inf)
        for k in self.unbounded.tolist():
            out = np.minimum(out, self._region_bound(k, bead_pts, bead_dir, bead_hlo, bead_hhi))
        if not len(pb):
            return out
        box = self.is_box[pr]
        if self.all_boxes:          # (a map of boxes: no copies of the pair rows)
            inside, b = box_membership_bound(self.box_lo[pr], self.box_hi[pr], pts, direction,
                                             hull_lo, hull_hi)
        else:
            inside = np.ones(len(pb), dtype=bool)
            b = np.full(len(pb), np.inf)
            sel = np.nonzero(box)[0]
            if len(sel):
                r = pr[sel]
                inside[sel], b[sel] = box_membership_bound(
                    self.box_lo[r], self.box_hi[r], pts[sel], _rows(direction, sel),
                    _rows(hull_lo, sel), _rows(hull_hi, sel))
        regions = self.pmap.regions
        other = np.zeros(0, dtype=np.int64) if self.all_boxes else np.nonzero(~box)[0]
        if len(other):
            for k in np.unique(pr[other]).tolist():
                sel = other[pr[other] == k]
                shape = regions[k].shape
                extra = {}
                if isinstance(shape, Cylinder) and self._arc_centres is not None \
                        and abs(abs(shape.axis[2]) - 1.0) < 1e-12:
                    # an arc about a vertical cylinder's axis runs at a fixed distance from it
                    cx, cy = self._arc_centres
                    beads = pb[sel]
                    extra["coaxial"] = (np.abs(cx[beads] - shape.base[0]) <= 1e-9) & \
                        (np.abs(cy[beads] - shape.base[1]) <= 1e-9)
                inside[sel], b[sel] = membership_bound(
                    shape, pts[sel], _rows(direction, sel), _rows(hull_lo, sel), _rows(hull_hi, sel), **extra)
        for k in self.striped:
            sel = np.nonzero((pr == k) & inside)[0]
            if len(sel):
                sb = _stripe_bound(regions[k].stripes, pts[sel], _rows(direction, sel),
                                   _rows(hull_lo, sel), _rows(hull_hi, sel))
                b[sel] = np.minimum(b[sel], sb)
        has = np.nonzero(np.diff(np.append(first, len(pb))) > 0)[0]
        out[has] = np.minimum(out[has], np.minimum.reduceat(b, first[has]))
        return out

    def _region_bound(self, k, pts, direction, hull_lo, hull_hi) -> np.ndarray:
        r = self.pmap.regions[k]
        inside, b = membership_bound(r.shape, pts, direction, hull_lo, hull_hi)
        if r.stripes is not None and inside.any():
            sel = np.nonzero(inside)[0]
            b[sel] = np.minimum(b[sel], _stripe_bound(r.stripes, pts[sel], _rows(direction, sel),
                                                      _rows(hull_lo, sel), _rows(hull_hi, sel)))
        return b

    # -- beads ---------------------------------------------------------------------------------------
    def lines(self, p0: np.ndarray, p1: np.ndarray, tol_mm: float = 0.0
              ) -> tuple[np.ndarray, dict[int, Pieces]]:
        """Straight beads p0 -> p1 ((m, 3) mm): (domain (m,) of each bead, {row: pieces} for the
        beads that change domain), pieces as (t_start, t_end, domain id) with t in [0, 1]."""
        d = p1 - p0
        length = np.sqrt(np.einsum("ij,ij->i", d, d))
        with np.errstate(divide="ignore", invalid="ignore"):
            u = np.where(length[:, None] > 0, d / length[:, None], 0.0)

        def point(rows, s):
            return p0[rows] + u[rows] * s[:, None]

        def hull(rows, s):
            a = point(rows, s)
            return np.minimum(a, p1[rows]), np.maximum(a, p1[rows])

        return self._trace(length, point, hull, u, tol_mm)

    def arcs(self, recs: np.ndarray, tol_mm: float = 0.0) -> tuple[np.ndarray, dict[int, Pieces]]:
        """G2/G3 beads (the reader's move records with ``arc`` != 0, helical in Z too); same answer
        shape as :meth:`lines`."""
        r, a0, sweep, length = arc_geometries(recs).T
        cx, cy, z0, z1 = (recs[k].astype(float) for k in ("cx", "cy", "z0", "z1"))
        blo, bhi = _arc_boxes(cx, cy, r, a0, sweep, z0, z1)

        def point(rows, s):
            with np.errstate(divide="ignore", invalid="ignore"):
                t = np.where(length[rows] > 0, s / length[rows], 0.0)
            return arc_point(cx[rows], cy[rows], r[rows], a0[rows], sweep[rows], z0[rows], z1[rows], t)

        def hull(rows, s):
            return blo[rows], bhi[rows]

        self._arc_centres = (cx, cy)
        try:
            return self._trace(length, point, hull, None, tol_mm)
        finally:
            self._arc_centres = None

    def _trace(self, length, point, hull, u, tol_mm):
        m = len(length)
        domain_ids = self.pmap.domain_ids
        allr = np.arange(m)
        zero = np.zeros(m)
        # Tracing starts (and stops) STEP_PAST_MM inside the bead: a bead that starts or ends on a
        # boundary (every piece of a processed file does) is not given a piece of no length there.
        s0 = np.where(length > 2 * STEP_PAST_MM, STEP_PAST_MM, length * 0.5)
        out: dict[int, Pieces] = {}
        if m == 0 or not self.n_regions:
            return domain_ids(point(allr, s0)).astype(np.int32), out
        blo, bhi = hull(allr, zero)
        if u is not None:
            # A straight bead's first point lies in its box: the pairs of the box, grown, list every
            # region that may hold it.
            pb, pr, exact = self._pairs(blo, bhi, _START_PAD_MM)
            dom = self._domains_at(point(allr, s0), pb, pr)
            pb, pr = pb[exact], pr[exact]
        else:
            dom = domain_ids(point(allr, s0)).astype(np.int64)
            pb, pr, _ = self._pairs(blo, bhi)
        # active beads: rows, their position s, current domain, stall counter
        rows = allr[length > 2 * STEP_PAST_MM]
        s = s0[rows]
        cur = dom[rows].copy()
        stall = np.zeros(len(rows), dtype=np.int64)
        br_bead, br_s, br_dom = [], [], []
        pos = np.full(m, -1, dtype=np.int64)
        while len(rows):
            pos[:] = -1
            pos[rows] = np.arange(len(rows))
            local = pos[pb]                              # pair -> position in rows (-1: done)
            sel = np.nonzero(local >= 0)[0]
            spb, spr, local = pb[sel], pr[sel], local[sel]
            first = np.searchsorted(local, np.arange(len(rows)))
            pts = point(rows, s)
            hlo, hhi = hull(rows, s) if self.needs_hull or u is None else (None, None)
            ur = None if u is None else u[rows]
            rho = self._bound(spb, spr, pts[local], _rows(ur, local), _rows(hlo, local),
                              _rows(hhi, local), len(rows), first, pts, ur, hlo, hhi)
            L = length[rows]
            go = s + rho < L - STEP_PAST_MM
            rows, s, cur, stall, rho, L = rows[go], s[go], cur[go], stall[go], rho[go], L[go]
            if not len(rows):
                break
            tiny = rho < FLOOR_MM
            stall = np.where(tiny, stall + 1, 0)
            floor = stall > _STALL
            s_new = np.minimum(np.where(floor, s + FLOOR_MM, s + rho + STEP_PAST_MM), L)
            d_new = domain_ids(point(rows, s_new)).astype(np.int64)
            changed = d_new != cur
            cert = changed & ~floor
            if cert.any():
                br_bead.append(rows[cert])
                br_s.append(np.minimum(s[cert] + rho[cert], L[cert]))
                br_dom.append(d_new[cert])
            bis = np.nonzero(changed & floor)[0]
            if len(bis):
                lo, hi = s[bis].copy(), s_new[bis].copy()
                for _ in range(_BISECT):
                    mid = (lo + hi) * 0.5
                    same = domain_ids(point(rows[bis], mid)) == cur[bis]
                    lo = np.where(same, mid, lo)
                    hi = np.where(same, hi, mid)
                d_hi = domain_ids(point(rows[bis], hi)).astype(np.int64)
                br_bead.append(rows[bis])
                br_s.append(hi)
                br_dom.append(d_hi)
                s_new[bis] = hi
                d_new[bis] = d_hi
            cur = np.where(changed, d_new, cur)
            stall = np.where(changed, 0, stall)
            s = s_new
            keep = s < L
            rows, s, cur, stall = rows[keep], s[keep], cur[keep], stall[keep]
        if br_bead:
            self._pieces(dom, out, length, np.concatenate(br_bead), np.concatenate(br_s),
                         np.concatenate(br_dom), tol_mm)
        return dom.astype(np.int32), out

    @staticmethod
    def _pieces(dom, out, length, bead, s, new, tol_mm) -> None:
        """Turn the changes (bead, s, new domain) into pieces; pieces shorter than ``tol_mm`` (or than
        the tracer's own resolution) join their longer neighbour."""
        tol = max(tol_mm, 2 * STEP_PAST_MM)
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


def _rows(a, sel):
    return None if a is None else a[sel]


def _stripe_bound(st, pts, direction, hull_lo, hull_hi) -> np.ndarray:
    """Bound for a region's stripe index and its [from, to] range at points inside its shape: the
    closed predicates c >= e for every edge but the last, and c <= to."""
    c = pts @ st.axis + _ON_MM  # as Stripes.index: an edge counts _ON_MM early
    e = st.edges
    e = np.concatenate([e[:-1], [e[-1] + 2.0 * _ON_MM]])
    g = np.concatenate([c[:, None] - e[None, :-1], (e[-1] - c)[:, None]], axis=1)
    if direction is not None:
        rate = direction @ st.axis
        return halfspace_ray_mm(g, np.concatenate(
            [np.repeat(rate[:, None], len(e) - 1, axis=1), -rate[:, None]], axis=1)).min(axis=1)
    b = np.abs(g)
    if hull_lo is not None:
        # the hull's range of c, shifted as c is (exact for an axis-aligned stripe axis), widened by
        # rounding's worth so that no point of the bead falls outside it
        a_lo, a_hi = hull_lo * st.axis, hull_hi * st.axis
        cmin = np.minimum(a_lo, a_hi).sum(axis=1) + _ON_MM
        cmax = np.maximum(a_lo, a_hi).sum(axis=1) + _ON_MM
        pad = 1e-12 * np.maximum(1.0, np.maximum(np.abs(cmin), np.abs(cmax)))
        cmin, cmax = (cmin - pad)[:, None], (cmax + pad)[:, None]
        gmin = np.concatenate([cmin - e[None, :-1], e[-1] - cmax], axis=1)
        gmax = np.concatenate([cmax - e[None, :-1], e[-1] - cmin], axis=1)
        b = np.where((gmin >= 0) | (gmax < 0), np.inf, b)
    return b.min(axis=1)


def _arc_boxes(cx, cy, r, a0, sweep, z0, z1):
    """Axis-aligned boxes holding each arc: its ends and every axis extreme of the circle it sweeps.

    Not padded: a flat arc's box must have no height, or a face in its plane would stall the tracer."""
    ends = [a0, a0 + sweep]
    xs = [cx + r * np.cos(a) for a in ends]
    ys = [cy + r * np.sin(a) for a in ends]
    lo_a = np.minimum(a0, a0 + sweep)
    hi_a = np.maximum(a0, a0 + sweep)
    full = np.abs(sweep) >= 2 * np.pi
    for q in range(4):
        ang = q * np.pi / 2
        # a multiple of 2 pi that puts this extreme at or above lo_a: is it within the sweep?
        k = np.ceil((lo_a - ang) / (2 * np.pi))
        within = full | (ang + k * 2 * np.pi <= hi_a)
        px = cx + r * np.cos(ang)
        py = cy + r * np.sin(ang)
        xs.append(np.where(within, px, xs[0]))
        ys.append(np.where(within, py, ys[0]))
    X, Y = np.array(xs), np.array(ys)
    lo = np.column_stack([X.min(axis=0), Y.min(axis=0), np.minimum(z0, z1)])
    hi = np.column_stack([X.max(axis=0), Y.max(axis=0), np.maximum(z0, z1)])
    return lo, hi


def coordinate_decimals(moves: np.ndarray, most: int = 6) -> int:
    """Decimals of the X/Y/Z coordinates of these move records (their end points): the fewest that
    write every one of them exactly (``most`` at the outside)."""
    if not len(moves):
        return 0
    v = np.concatenate([moves["x1"], moves["y1"], moves["z1"]])
    for d in range(most + 1):
        scaled = v * 10.0 ** d
        if np.all(np.abs(scaled - np.round(scaled)) <= 1e-9 * np.maximum(1.0, np.abs(scaled))):
            return d
    return most


def tolerance_mm(decimals: int) -> float:
    """What a mismatch must exceed to count: one unit of the file's last coordinate decimal, at least
    3 decimals (what ``process`` writes). Rounding each axis by half a unit moves a point by up to
    0.87 units, so a boundary written at that precision can land that far from the exact one."""
    return 10.0 ** -max(decimals, 3)
