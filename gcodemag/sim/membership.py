"""A pole map's regions evaluated at the points of (bead, region) pairs, for the check's own
placement (:mod:`.targets`): the domain there (:meth:`RegionMembership.domains_at`, as
:meth:`PoleMap.domain_ids` defines it), whether a bead's domain is certainly constant
(:meth:`~RegionMembership.constant_over_box`), and how far along it cannot change
(:meth:`~RegionMembership.bound`, from :mod:`.bounds`)."""

from __future__ import annotations

import numpy as np

from ..polemap.shapes import _ON_MM, Box, Cylinder, MeshShape, Prism
from .bounds import box_membership_bound, membership_bound, stripe_bound, stripes_constant

__all__ = ["RegionMembership", "take_rows"]


class RegionMembership:
    """Per-region tables of one pole map (which are boxes, their faces, their domain ids), and the
    evaluations on (bead, region) pairs that the tracer steps by."""

    def __init__(self, pmap) -> None:
        self.pmap = pmap
        regs = pmap.regions
        self.n_regions = len(regs)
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
        self.bounded_lo = np.array([bounds[k][0] for k in self.bounded]).reshape(-1, 3)
        self.bounded_hi = np.array([bounds[k][1] for k in self.bounded]).reshape(-1, 3)
        # Domain ids as the map numbers them: 0 the default, then each region's own in map order.
        self.first_id = 1 + np.concatenate([[0], np.cumsum([r.n_domains for r in regs])[:-1]]
                                           ).astype(np.int64)
        self.n_ids = 1 + sum(r.n_domains for r in regs)
        # Box.contains's own faces
        self.box_lo_on = self.box_lo - _ON_MM
        self.box_hi_on = self.box_hi + _ON_MM
        self.plain_box = self.is_box & np.array([r.stripes is None for r in regs], dtype=bool)

    def domains_at(self, pts, pb, pr) -> np.ndarray:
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
        if len(bead) == len(pb):
            # (pairs only, sorted by bead: the largest code of each bead's run of hits at once)
            hb = bead[hit]
            if len(hb):
                start = np.flatnonzero(np.concatenate([[True], hb[1:] != hb[:-1]]))
                code[hb[start]] = np.maximum.reduceat(reg[hit] * self.n_ids + dom[hit], start)
        else:
            np.maximum.at(code, bead[hit], reg[hit] * self.n_ids + dom[hit])
        return np.where(code >= 0, code % self.n_ids, 0)

    def _region_domains(self, r, k, pts) -> np.ndarray:
        """Domain id of region ``r`` (index k) at each point, -1 where it does not hold it."""
        inside = r.shape.contains(pts)
        if r.stripes is None:
            return np.where(inside, self.first_id[k], -1)
        idx = r.stripes.index(r.stripes.coordinate(pts))
        return np.where(inside & (idx >= 0), self.first_id[k] + idx, -1)

    def constant_over_box(self, pb, pr, hlo, hhi, m) -> np.ndarray:
        """Per bead (m,): True where no region's membership or stripe can change over the box [hlo,
        hhi] holding the rest of the bead: every pair (pb, pr: the regions that may matter, all of
        them) is a box whose closed set (Box.contains's faces) holds the whole of [hlo, hhi] or none
        of it, and a striped box holding it has no stripe edge predicate changing over it (the test of
        :func:`_stripe_bound`'s hull). Unbounded regions, or any other shape, leave the bead to the
        tracer."""
        if len(self.unbounded):
            return np.zeros(m, dtype=bool)
        inside = np.ones(len(pb), dtype=bool)
        apart = np.zeros(len(pb), dtype=bool)
        for k in range(3):
            lo_on, hi_on = self.box_lo_on[:, k][pr], self.box_hi_on[:, k][pr]
            h0, h1 = hlo[:, k][pb], hhi[:, k][pb]
            inside &= (h0 >= lo_on) & (h1 <= hi_on)
            apart |= (h1 < lo_on) | (h0 > hi_on)
        for k in self.striped:
            sel = np.flatnonzero(inside & (pr == k))
            if len(sel):
                inside[sel] = stripes_constant(self.pmap.regions[k].stripes, hlo[pb[sel]], hhi[pb[sel]])
        ok = self.is_box[pr] & (inside | apart)
        moving = np.zeros(m, dtype=bool)
        moving[pb[~ok]] = True
        return ~moving

    def bound(self, pb, pr, pts, direction, hull_lo, hull_hi, n_beads, first, bead_pts,
              bead_dir, bead_hlo, bead_hhi, arc_centres=None) -> np.ndarray:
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
                    self.box_lo[r], self.box_hi[r], pts[sel], take_rows(direction, sel),
                    take_rows(hull_lo, sel), take_rows(hull_hi, sel))
        regions = self.pmap.regions
        other = np.zeros(0, dtype=np.int64) if self.all_boxes else np.nonzero(~box)[0]
        if len(other):
            for k in np.unique(pr[other]).tolist():
                sel = other[pr[other] == k]
                shape = regions[k].shape
                extra = {}
                if isinstance(shape, Cylinder) and arc_centres is not None \
                        and abs(abs(shape.axis[2]) - 1.0) < 1e-12:
                    # an arc about a vertical cylinder's axis runs at a fixed distance from it
                    cx, cy = arc_centres
                    beads = pb[sel]
                    extra["coaxial"] = (np.abs(cx[beads] - shape.base[0]) <= 1e-9) & \
                        (np.abs(cy[beads] - shape.base[1]) <= 1e-9)
                inside[sel], b[sel] = membership_bound(
                    shape, pts[sel], take_rows(direction, sel), take_rows(hull_lo, sel), take_rows(hull_hi, sel), **extra)
        for k in self.striped:
            sel = np.nonzero((pr == k) & inside)[0]
            if len(sel):
                sb = stripe_bound(regions[k].stripes, pts[sel], take_rows(direction, sel),
                                   take_rows(hull_lo, sel), take_rows(hull_hi, sel))
                b[sel] = np.minimum(b[sel], sb)
        has = np.nonzero(np.diff(np.append(first, len(pb))) > 0)[0]
        out[has] = np.minimum(out[has], np.minimum.reduceat(b, first[has]))
        return out

    def _region_bound(self, k, pts, direction, hull_lo, hull_hi) -> np.ndarray:
        r = self.pmap.regions[k]
        inside, b = membership_bound(r.shape, pts, direction, hull_lo, hull_hi)
        if r.stripes is not None and inside.any():
            sel = np.nonzero(inside)[0]
            b[sel] = np.minimum(b[sel], stripe_bound(r.stripes, pts[sel], take_rows(direction, sel),
                                                      take_rows(hull_lo, sel), take_rows(hull_hi, sel)))
        return b


def take_rows(a, sel):
    return None if a is None else a[sel]
