"""Distance bounds for the check's own placement: how far from a point a shape's membership can
change (the check's tracer, :mod:`.targets`, steps along beads by them).

Every shape is an AND of closed predicates g(q) >= 0 (half-spaces, a cylinder's wall, a polygon in
XY, a mesh's solid). :func:`membership_bound` gives, per point, whether it is inside and a lower bound
on how far from it the shape's membership can change:

- inside, membership changes only where some predicate turns false: the minimum of the predicates'
  bounds;
- outside, it can turn true only once every false predicate is true: the maximum of the false
  predicates' bounds.

Two kinds of bound: along a ray p + t u (t >= 0, ``direction`` given: straight beads) or anywhere in
the open ball around p (arcs). A hull [hull_lo, hull_hi] (the axis-aligned box holding the rest of
the bead) drops predicates that are constant over it, so a bead lying *in* a face's plane is not held
at distance 0 by that face: its edges are still edges of the other predicates.

The predicates are the ones each shape's ``contains`` tests (its faces ``_ON_MM`` outside the nominal
ones), so a bound never steps past a change ``contains`` would see. This is the check's code, kept
apart from the splitter's crossing search in :mod:`gcodemag.polemap.shapes`: one function per shape
type, looked up by type in ``_BOUNDS``.
"""

from __future__ import annotations

import numpy as np

from ..polemap.shapes import _ON_MM, Box, Cylinder, Everywhere, Halfspace, MeshShape, Prism

__all__ = ["membership_bound", "boundary_distance", "box_membership_bound", "halfspace_ray_mm",
           "stripe_bound", "stripes_constant"]


def membership_bound(shape, pts, direction=None, hull_lo=None, hull_hi=None, **extra):
    """(inside (n,) bool, bound (n,) mm): whether each point is in ``shape`` and a lower bound on
    how far from it the membership can change.

    pts : (n, 3). With ``direction`` (n, 3, unit rows): along the ray p + t u, t >= 0; without it,
    anywhere in the open ball around p. With ``hull_lo``/``hull_hi`` (n, 3): only changes at points
    of that axis-aligned box count (the rest of the bead lies in it). inf where none can happen.
    ``coaxial`` (cylinders only): see :func:`_cylinder`.
    """
    return _BOUNDS[type(shape)](shape, pts, direction, hull_lo, hull_hi, **extra)


def boundary_distance(shape, pts, direction=None, hull_lo=None, hull_hi=None) -> np.ndarray:
    """The bound of :func:`membership_bound` alone, for points given in any (n, 3)-shaped form."""
    pts = np.asarray(pts, dtype=float).reshape(-1, 3)
    return membership_bound(shape, pts, direction, hull_lo, hull_hi)[1]


def halfspace_ray_mm(g: np.ndarray, rate: np.ndarray) -> np.ndarray:
    """How far along a ray the closed predicate g >= 0 keeps its value, with g(t) = g + rate t.

    inf where it never changes; 0 where it holds with equality and the ray leaves it at once."""
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.where((g >= 0) & (rate < 0), g / -rate, np.inf)
        return np.where((g < 0) & (rate > 0), -g / rate, out)


def _linear_bound(g, rate, gmin, gmax):
    """Bound for the linear predicates g >= 0 (n unit): along the ray (rate = n . u), or in the ball
    (|g|, the distance to the plane), inf where the predicate is constant over the hull [gmin, gmax]."""
    if rate is not None:
        return halfspace_ray_mm(g, rate)
    b = np.abs(g)
    if gmin is not None:
        b = np.where((gmin >= 0) | (gmax < 0), np.inf, b)
    return b


def _and_bound(g: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(inside, bound) of the AND of predicates with values g (n, k) and bounds b (n, k)."""
    inside = np.all(g >= 0, axis=1)
    b_in = b.min(axis=1)
    b_out = np.where(g < 0, b, 0.0).max(axis=1)
    return inside, np.where(inside, b_in, b_out)


def _hull_range(normal: np.ndarray, offset, hull_lo, hull_hi):
    """Range of normal . q - offset over the boxes [hull_lo, hull_hi] (rows), or (None, None)."""
    if hull_lo is None:
        return None, None
    c = (hull_lo + hull_hi) * 0.5
    h = (hull_hi - hull_lo) * 0.5
    mid = c @ normal - offset
    w = h @ np.abs(normal)
    # widened by rounding's worth, so no point of the hull falls outside the range
    w = w + 1e-12 * np.maximum(1.0, np.abs(mid) + w)
    return mid - w, mid + w


def box_membership_bound(lo, hi, pts, direction=None, hull_lo=None, hull_hi=None):
    """(inside, bound) for axis-aligned boxes; lo, hi (3,) or one row per point (many boxes at once).

    The faces are where :meth:`Box.contains` changes: _ON_MM outside the box's own."""
    lo = np.asarray(lo, dtype=float) - _ON_MM
    hi = np.asarray(hi, dtype=float) + _ON_MM
    if direction is not None:
        # The six face predicates along the ray, per axis (the same bound as _and_bound's, in half
        # the passes: the check runs this on every bead).
        d_lo = pts - lo                      # the same comparisons as Box.contains
        d_hi = hi - pts
        u = direction
        below, above = d_lo < 0, d_hi < 0
        out = below | above
        # (column by column: numpy reduces short trailing axes slowly, and this runs on every bead)
        inside = ~(out[:, 0] | out[:, 1] | out[:, 2])
        with np.errstate(divide="ignore", invalid="ignore"):
            # inside: where the ray reaches the face it is heading for (nan: in the face's plane)
            t_exit = np.where(u > 0, d_hi, d_lo) / np.abs(u)
            exit_ = np.fmin(np.fmin(t_exit[:, 0], t_exit[:, 1]), t_exit[:, 2])
            # outside: when every violated face predicate holds again (inf: moving away)
            gap = np.where(below, -d_lo, np.where(above, -d_hi, 0.0))
            toward = np.where(below, u, np.where(above, -u, 1.0))
            t_in = np.where(toward > 0, gap / toward, np.inf)
            entry = np.maximum(np.maximum(t_in[:, 0], t_in[:, 1]), t_in[:, 2])
        b = np.where(inside, exit_, entry)
        return inside, np.where(np.isnan(b), np.inf, b)
    g = np.concatenate([pts - lo, hi - pts], axis=1)  # the same comparisons as Box.contains
    b = np.abs(g)
    if hull_lo is not None:
        gmin = np.concatenate([hull_lo - lo, hi - hull_hi], axis=1)
        gmax = np.concatenate([hull_hi - lo, hi - hull_lo], axis=1)
        b = np.where((gmin >= 0) | (gmax < 0), np.inf, b)
    return _and_bound(g, b)


def _box(shape, pts, direction=None, hull_lo=None, hull_hi=None):
    return box_membership_bound(shape.lo, shape.hi, pts, direction, hull_lo, hull_hi)


def _halfspace(shape, pts, direction=None, hull_lo=None, hull_hi=None):
    g = (pts - shape.point) @ shape.normal + _ON_MM  # as Halfspace.contains
    rate = None if direction is None else direction @ shape.normal
    gmin, gmax = _hull_range(shape.normal, float(shape.point @ shape.normal) - _ON_MM, hull_lo, hull_hi)
    return g >= 0, _linear_bound(g, rate, gmin, gmax)


def _cylinder(shape, pts, direction=None, hull_lo=None, hull_hi=None, coaxial=None):
    """``coaxial`` (n,) bool: the rest of the bead keeps its distance to the axis (an arc about
    it), so the wall predicate is constant along it."""
    a = shape.axis
    v = pts - shape.base
    s, r2 = shape._axial_radial2(pts)  # as Cylinder.contains, _ON_MM outside the nominal surface
    rad = shape.radius + _ON_MM
    rr = rad * rad
    length = shape.length + 2.0 * _ON_MM
    s_on = s + _ON_MM
    g = np.column_stack([s_on, length - s_on, rr - r2])
    d0 = float(shape.base @ a) - _ON_MM
    if direction is not None:
        ua = direction @ a
        caps = halfspace_ray_mm(g[:, :2], np.column_stack([ua, -ua]))
        # Wall along the ray: |v_perp + t u_perp|^2 = r^2, roots in their cancellation-free forms.
        up = direction - np.outer(ua, a)
        vp = v - np.outer(s, a)
        qa = np.einsum("ij,ij->i", up, up)
        qb = 2.0 * np.einsum("ij,ij->i", vp, up)
        qc = -g[:, 2]
        disc = qb * qb - 4.0 * qa * qc
        sq = np.sqrt(np.maximum(disc, 0.0))
        with np.errstate(divide="ignore", invalid="ignore"):
            # inside (qc <= 0): the larger root, where the ray leaves the wall
            t_out = np.where(qb > 0, -2.0 * qc / (qb + sq), (-qb + sq) / (2.0 * qa))
            # outside (qc > 0): the smaller root if the ray meets the wall ahead
            t_in = np.where(qb < 0, 2.0 * qc / (-qb + sq), (-qb - sq) / (2.0 * qa))
        ok = qa > 0
        wall = np.where(qc <= 0, np.where(ok, t_out, np.inf),
                        np.where(ok & (disc >= 0) & (t_in >= 0), t_in, np.inf))
        wall = np.where(np.isnan(wall), np.inf, wall)
        b = np.column_stack([caps, np.maximum(wall, 0.0)])
    else:
        g0min, g0max = _hull_range(a, d0, hull_lo, hull_hi)
        caps = np.column_stack([
            _linear_bound(g[:, 0], None, g0min, g0max),
            _linear_bound(g[:, 1], None, None if g0min is None else length - g0max,
                          None if g0min is None else length - g0min)])
        wall = np.abs(np.sqrt(np.maximum(r2, 0.0)) - rad)
        if hull_lo is not None:
            # the disc is convex: a hull whose 8 corners are within the radius never meets the wall
            corners = np.stack([np.column_stack([np.where(k & 1, hull_hi[:, 0], hull_lo[:, 0]),
                                                 np.where(k & 2, hull_hi[:, 1], hull_lo[:, 1]),
                                                 np.where(k & 4, hull_hi[:, 2], hull_lo[:, 2])])
                                for k in range(8)])
            cv = corners - shape.base
            cs = cv @ a  # (the radial part only: the axial shift does not matter)
            cr2 = np.einsum("kij,kij->ki", cv, cv) - cs * cs
            wall = np.where(np.all(cr2 <= rr, axis=0), np.inf, wall)
        if coaxial is not None:
            wall = np.where(coaxial, np.inf, wall)
        b = np.column_stack([caps, wall])
    return _and_bound(g, b)


def _prism(shape, pts, direction=None, hull_lo=None, hull_hi=None):
    import shapely
    n = len(pts)
    poly = shape._closed_polygon()  # as Prism.contains: the faces _ON_MM outside the nominal ones
    zg = np.column_stack([pts[:, 2] - (shape.z0 - _ON_MM), (shape.z1 + _ON_MM) - pts[:, 2]])
    inxy = shapely.intersects_xy(poly, pts[:, 0], pts[:, 1])
    dxy = shapely.distance(poly.boundary, shapely.points(pts[:, 0], pts[:, 1]))
    if direction is not None:
        zb = halfspace_ray_mm(zg, np.column_stack([direction[:, 2], -direction[:, 2]]))
        pb = _polygon_ray_mm(poly, pts, direction)
    else:
        if hull_lo is None:
            zb = np.abs(zg)
        else:
            zmin = np.column_stack([hull_lo[:, 2] - (shape.z0 - _ON_MM), (shape.z1 + _ON_MM) - hull_hi[:, 2]])
            zmax = np.column_stack([hull_hi[:, 2] - (shape.z0 - _ON_MM), (shape.z1 + _ON_MM) - hull_lo[:, 2]])
            zb = np.where((zmin >= 0) | (zmax < 0), np.inf, np.abs(zg))
        pb = dxy.astype(float)
    if hull_lo is not None and n:
        # The hull's XY extent all inside or all outside the polygon: the XY predicate is constant.
        xs = np.column_stack([hull_lo[:, 0], hull_hi[:, 0], hull_hi[:, 0], hull_lo[:, 0]]).ravel()
        ys = np.column_stack([hull_lo[:, 1], hull_lo[:, 1], hull_hi[:, 1], hull_hi[:, 1]]).ravel()
        hull = shapely.convex_hull(shapely.multipoints(shapely.points(xs, ys),
                                                       indices=np.repeat(np.arange(n), 4)))
        const = shapely.covers(poly, hull) | shapely.disjoint(poly, hull)
        pb = np.where(const, np.inf, pb)
    g = np.column_stack([zg, np.where(inxy, 1.0, -1.0)])
    return _and_bound(g, np.column_stack([zb, pb]))


def _polygon_ray_mm(polygon, pts, direction) -> np.ndarray:
    """How far along each ray its XY trace first meets an edge of the polygon (rings and holes).

    Edges parallel to the trace are skipped: a trace along an edge stays on the (closed) boundary
    until it reaches an end of that edge, which a neighbouring, non-parallel edge shares."""
    rings = [polygon.exterior, *polygon.interiors]
    xy = [np.asarray(r.coords)[:, :2] for r in rings]
    a = np.concatenate([c[:-1] for c in xy])
    e = np.concatenate([c[1:] - c[:-1] for c in xy])
    o = pts[:, None, :2] - a[None]                      # (n, k, 2) from each edge's start
    w = direction[:, None, :2]
    den = w[..., 0] * e[None, :, 1] - w[..., 1] * e[None, :, 0]     # cross(w, e)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (e[None, :, 0] * o[..., 1] - e[None, :, 1] * o[..., 0]) / den   # cross(e, o) / cross(w, e)
        lam = (w[..., 0] * o[..., 1] - w[..., 1] * o[..., 0]) / den         # cross(w, o) / cross(w, e)
    slack = 1e-9
    hit = (den != 0) & (t >= -slack) & (lam >= -slack) & (lam <= 1 + slack)
    return np.maximum(np.where(hit, t, np.inf).min(axis=1), 0.0)


def _mesh(shape, pts, direction=None, hull_lo=None, hull_hi=None):
    inside = shape.contains(pts)
    b = np.full(len(pts), np.inf)
    lo, hi = shape.mesh.bounds
    near = np.ones(len(pts), dtype=bool) if hull_lo is None else \
        np.all((hull_hi >= lo) & (hull_lo <= hi), axis=1)
    if near.any():
        q = pts[near]
        # in batches: trimesh's query holds every candidate triangle of every point at once
        dist = np.concatenate([shape.mesh.nearest.on_surface(q[k:k + 256])[1]
                               for k in range(0, len(q), 256)]) if len(q) else np.zeros(0)
        # contains() takes points within _ON_MM of the surface as on it
        b[near] = np.where(inside[near], dist, np.maximum(dist - _ON_MM, 0.0))
    return inside, b


def _everywhere(shape, pts, direction=None, hull_lo=None, hull_hi=None):
    return np.ones(len(pts), dtype=bool), np.full(len(pts), np.inf)


_BOUNDS = {Box: _box, Halfspace: _halfspace, Cylinder: _cylinder, Prism: _prism, MeshShape: _mesh,
           Everywhere: _everywhere}


def stripe_bound(st, pts, direction, hull_lo, hull_hi) -> np.ndarray:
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


def stripes_constant(st, hull_lo, hull_hi) -> np.ndarray:
    """Per box row: True where no edge predicate of :func:`stripe_bound` changes value over the box
    (the same padded range of the stripe coordinate as there).

    Predicate c >= e_i keeps its value over [cmin, cmax] unless cmin < e_i <= cmax: as many edges lie
    at or below cmin as at or below cmax. The last, top >= c, keeps it unless cmin <= top < cmax."""
    e = st.edges
    top = e[-1] + 2.0 * _ON_MM
    a_lo, a_hi = hull_lo * st.axis, hull_hi * st.axis
    cmin = np.minimum(a_lo, a_hi).sum(axis=1) + _ON_MM
    cmax = np.maximum(a_lo, a_hi).sum(axis=1) + _ON_MM
    pad = 1e-12 * np.maximum(1.0, np.maximum(np.abs(cmin), np.abs(cmax)))
    cmin, cmax = cmin - pad, cmax + pad
    lower = e[:-1]
    same = np.searchsorted(lower, cmin, side="right") == np.searchsorted(lower, cmax, side="right")
    return same & ~((cmin <= top) & (top < cmax))
