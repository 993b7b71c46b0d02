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
from .membership import RegionMembership, take_rows
from .pieces import pieces_from_changes
from .region_pairs import RegionPairs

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
Pieces = list[tuple[float, float, int]]


class TargetPlacer:
    """Domains along beads for one pole map: :meth:`lines` for straight moves, :meth:`arcs` for G2/G3."""

    def __init__(self, pmap) -> None:
        self.pmap = pmap
        self.regions = RegionMembership(pmap)
        self.region_pairs = RegionPairs(self.regions.bounded, self.regions.bounded_lo,
                                        self.regions.bounded_hi)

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

        return self._trace(length, point, hull, u, tol_mm, (np.minimum(p0, p1), np.maximum(p0, p1)))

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

        def stretch_box(s0):
            # the box of the sub-arc the tracer looks at (s0 to length - s0), grown by rounding's
            # worth so that every point arc_point gives on it lies inside
            with np.errstate(divide="ignore", invalid="ignore"):
                t0 = np.where(length > 0, s0 / length, 0.0)
            t1 = 1.0 - t0
            lo, hi = _arc_boxes(cx, cy, r, a0 + sweep * t0, sweep * (t1 - t0),
                                z0 + (z1 - z0) * t0, z0 + (z1 - z0) * t1)
            pad = 1e-12 * np.maximum(1.0, np.maximum(np.abs(lo), np.abs(hi)) + r[:, None])
            return lo - pad, hi + pad

        return self._trace(length, point, hull, None, tol_mm, arc_centres=(cx, cy),
                           stretch_box=stretch_box)

    def _trace(self, length, point, hull, u, tol_mm, start_box=None, arc_centres=None,
               stretch_box=None):
        """``start_box``: the beads' boxes, hull(all, 0), when the caller has them at hand;
        ``arc_centres``: (cx, cy) per bead for arcs; ``stretch_box(s0)``: for arcs, the boxes of the
        stretch traced (straight beads: the box of its two ends)."""
        m = len(length)
        domain_ids = self.pmap.domain_ids
        allr = np.arange(m)
        zero = np.zeros(m)
        # Tracing starts (and stops) STEP_PAST_MM inside the bead: a bead that starts or ends on a
        # boundary (every piece of a processed file does) is not given a piece of no length there.
        s0 = np.where(length > 2 * STEP_PAST_MM, STEP_PAST_MM, length * 0.5)
        out: dict[int, Pieces] = {}
        regions = self.regions
        if m == 0 or not regions.n_regions:
            return domain_ids(point(allr, s0)).astype(np.int32), out
        every = slice(None)      # all rows, as a view: no copies of the beads' arrays
        blo, bhi = hull(every, zero) if start_box is None else start_box
        q0 = point(every, s0)
        traced = length > 2 * STEP_PAST_MM
        pb, pr = self.region_pairs.pairs(blo, bhi)
        if u is not None:
            # a straight bead's first point lies in its box: its pairs list every region that may
            # hold it
            dom = regions.domains_at(q0, pb, pr)
            # Most beads lie, over the stretch the tracer looks at (s0 to length - s0), wholly inside
            # or wholly outside each box they meet: their domain cannot change there, and they need
            # no bound (it would reach past that stretch).
            q1 = point(every, length - s0)
            traced &= ~regions.constant_over_box(pb, pr, np.minimum(q0, q1), np.maximum(q0, q1), m)
        else:
            dom = domain_ids(q0).astype(np.int64)
            if stretch_box is not None:
                traced &= ~regions.constant_over_box(pb, pr, *stretch_box(s0), m)
        # active beads: rows, their position s, current domain, stall counter
        rows = allr[traced]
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
            pts = q0[rows] if q0 is not None else point(rows, s)
            q0 = None
            hlo, hhi = hull(rows, s) if regions.needs_hull or u is None else (None, None)
            ur = None if u is None else u[rows]
            rho = regions.bound(spb, spr, pts[local], take_rows(ur, local), take_rows(hlo, local),
                                take_rows(hhi, local), len(rows), first, pts, ur, hlo, hhi, arc_centres)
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
            # (pieces shorter than the tracer's own resolution are not targets either)
            pieces_from_changes(dom, out, length, np.concatenate(br_bead), np.concatenate(br_s),
                                np.concatenate(br_dom), max(tol_mm, 2 * STEP_PAST_MM))
        return dom.astype(np.int32), out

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
