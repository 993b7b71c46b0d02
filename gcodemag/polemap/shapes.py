"""Region shapes: closed point sets in bed millimetres, with their boundary surfaces.

Each shape answers two questions, both vectorised over many points or segments:

- ``contains(points)``: which points lie in the closed set (the boundary belongs to the shape);
- ``planes()`` / ``segment_crossings(p0, p1)``: where a straight segment may cross the boundary.

Crossing candidates may be a superset of the true crossings (a box face's plane is crossed outside
the face too); the splitter keeps only the candidates where the domain really changes, so a superset
costs time, never correctness.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Shape", "Box", "Halfspace", "Cylinder", "Prism", "MeshShape", "Everywhere", "TOL_MM"]

#: Geometric tolerance: boundary tests are exact, but pieces shorter than this are not created.
TOL_MM = 5e-4

#: A point this close to a shape counts as on its boundary, so inside: the closed sets stay closed
#: under rounding (a bead lying in a tilted face, on a cylinder wall, or on a face moved by a
#: part-frame offset would otherwise flicker in and out by one ulp).
_ON_MM = 1e-9


class Shape:
    """Base class. ``kind`` is the pole-map key that makes this shape."""

    kind = "shape"

    def contains(self, pts: np.ndarray) -> np.ndarray:
        """pts : (n, 3) float -> (n,) bool, True on the closed set."""
        raise NotImplementedError

    def planes(self) -> list[tuple[np.ndarray, float]]:
        """Boundary planes as (unit normal (3,), offset d) with n . p = d."""
        return []

    def segment_crossings(self, p0: np.ndarray, p1: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
        """Crossings with non-planar boundary parts: a list of (row indices, t in (0, 1))."""
        return []

    def translated(self, d: np.ndarray) -> "Shape":
        raise NotImplementedError

    def bounds(self) -> tuple[np.ndarray, np.ndarray] | None:
        """Axis-aligned bounds (min (3,), max (3,)) or None when unbounded."""
        return None

    def section(self, z_mm: float):
        """The shape's cut at height z as a shapely geometry (for pictures), or None if empty."""
        return None


def _unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


@dataclass(frozen=True)
class Box(Shape):
    lo: np.ndarray
    hi: np.ndarray
    kind = "box"

    def contains(self, pts):
        return np.all((pts >= self.lo - _ON_MM) & (pts <= self.hi + _ON_MM), axis=1)

    def planes(self):
        out = []
        for axis in range(3):
            n = np.zeros(3)
            n[axis] = 1.0
            out.append((n, float(self.lo[axis])))
            out.append((n, float(self.hi[axis])))
        return out

    def translated(self, d):
        return Box(self.lo + d, self.hi + d)

    def bounds(self):
        return self.lo, self.hi

    def section(self, z_mm):
        from shapely.geometry import box
        if not self.lo[2] <= z_mm <= self.hi[2]:
            return None
        return box(self.lo[0], self.lo[1], self.hi[0], self.hi[1])


@dataclass(frozen=True)
class Halfspace(Shape):
    point: np.ndarray
    normal: np.ndarray  # unit
    kind = "halfspace"

    def contains(self, pts):
        return (pts - self.point) @ self.normal >= -_ON_MM

    def planes(self):
        return [(self.normal, float(self.point @ self.normal))]

    def translated(self, d):
        return Halfspace(self.point + d, self.normal)

    def section(self, z_mm):
        from shapely.geometry import Polygon
        n, p = self.normal, self.point
        big = 1e4
        if abs(n[0]) < 1e-12 and abs(n[1]) < 1e-12:
            inside = (z_mm - p[2]) * n[2] >= 0
            return Polygon([(-big, -big), (big, -big), (big, big), (-big, big)]) if inside else None
        # In-plane line n_x x + n_y y = n . p - n_z z; keep the side where the normal points.
        c = float(n @ p - n[2] * z_mm)
        h = np.array([n[0], n[1]])
        h2 = h / np.linalg.norm(h)
        base = h * c / (h @ h)
        t = np.array([-h2[1], h2[0]])
        pts = [base - t * big, base + t * big, base + t * big + h2 * big, base - t * big + h2 * big]
        return Polygon(pts)


@dataclass(frozen=True)
class Cylinder(Shape):
    base: np.ndarray
    axis: np.ndarray  # unit
    radius: float
    length: float
    kind = "cylinder"

    def _axial_radial2(self, pts):
        v = pts - self.base
        s = v @ self.axis
        # The radial part itself, not |v|^2 - s^2: that cancellation puts a point on the wall of a
        # vertical cylinder outside at some heights.
        radial = v - s[:, None] * self.axis
        return s, np.einsum("ij,ij->i", radial, radial)

    def contains(self, pts):
        s, r2 = self._axial_radial2(pts)
        r_on = self.radius + _ON_MM
        return (s >= -_ON_MM) & (s <= self.length + _ON_MM) & (r2 <= r_on * r_on)

    def planes(self):
        d0 = float(self.base @ self.axis)
        return [(self.axis, d0), (self.axis, d0 + self.length)]

    def segment_crossings(self, p0, p1):
        a = self.axis
        v0 = p0 - self.base
        d = p1 - p0
        # Radial components: |v0r + t dr|^2 = r^2
        v0r = v0 - np.outer(v0 @ a, a)
        dr = d - np.outer(d @ a, a)
        qa = np.einsum("ij,ij->i", dr, dr)
        qb = 2.0 * np.einsum("ij,ij->i", v0r, dr)
        qc = np.einsum("ij,ij->i", v0r, v0r) - self.radius ** 2
        disc = qb * qb - 4.0 * qa * qc
        # Tangent moves keep their (double) root, even when rounding makes disc a hair negative:
        # the touching point must be a candidate, or a piece's middle could fall on it.
        ok = (qa > 1e-18) & (disc >= -1e-12 * (qb * qb + np.abs(4.0 * qa * qc)))
        rows = np.nonzero(ok)[0]
        if rows.size == 0:
            return []
        sq = np.sqrt(np.maximum(disc[rows], 0.0))
        out = []
        for t in ((-qb[rows] - sq) / (2 * qa[rows]), (-qb[rows] + sq) / (2 * qa[rows])):
            keep = (t > 0.0) & (t < 1.0)
            out.append((rows[keep], t[keep]))
        return out

    def translated(self, d):
        return Cylinder(self.base + d, self.axis, self.radius, self.length)

    def bounds(self):
        ends = np.array([self.base, self.base + self.axis * self.length])
        ext = self.radius * np.sqrt(np.clip(1.0 - self.axis ** 2, 0.0, 1.0))
        return ends.min(axis=0) - ext, ends.max(axis=0) + ext

    def section(self, z_mm):
        from shapely.geometry import Point
        if abs(abs(self.axis[2]) - 1.0) < 1e-9:
            z0 = self.base[2]
            z1 = z0 + self.axis[2] * self.length
            if min(z0, z1) <= z_mm <= max(z0, z1):
                return Point(self.base[0], self.base[1]).buffer(self.radius, 64)
            return None
        return _sampled_section(self, z_mm)


@dataclass(frozen=True)
class Prism(Shape):
    """A vertical prism: a shapely polygon (with holes) between z0 and z1."""

    polygon: object  # shapely Polygon
    z0: float
    z1: float
    kind = "polygon"

    def contains(self, pts):
        import shapely
        inz = (pts[:, 2] >= self.z0 - _ON_MM) & (pts[:, 2] <= self.z1 + _ON_MM)
        out = np.zeros(len(pts), dtype=bool)
        if inz.any():
            out[inz] = shapely.intersects_xy(self._closed_polygon(), pts[inz, 0], pts[inz, 1])
        return out

    def _closed_polygon(self):
        """The polygon grown by _ON_MM (mitred, so vertices stay sharp), prepared once: a point on a
        tilted edge, one ulp outside after rounding, still counts as on the boundary."""
        cached = self.__dict__.get("_closed")
        if cached is None:
            import shapely
            cached = self.polygon.buffer(_ON_MM, join_style="mitre", mitre_limit=10.0)
            shapely.prepare(cached)
            self.__dict__["_closed"] = cached
        return cached

    def planes(self):
        out = [(np.array([0.0, 0.0, 1.0]), self.z0), (np.array([0.0, 0.0, 1.0]), self.z1)]
        rings = [self.polygon.exterior, *self.polygon.interiors]
        for ring in rings:
            xy = np.asarray(ring.coords)
            for (xa, ya), (xb, yb) in zip(xy[:-1], xy[1:]):
                n = np.array([yb - ya, xa - xb, 0.0])
                norm = np.linalg.norm(n)
                if norm > 0:
                    n /= norm
                    out.append((n, float(n[0] * xa + n[1] * ya)))
        return out

    def translated(self, d):
        from shapely import affinity
        return Prism(affinity.translate(self.polygon, d[0], d[1]), self.z0 + d[2], self.z1 + d[2])

    def bounds(self):
        x0, y0, x1, y1 = self.polygon.bounds
        return np.array([x0, y0, self.z0]), np.array([x1, y1, self.z1])

    def section(self, z_mm):
        return self.polygon if self.z0 <= z_mm <= self.z1 else None


@dataclass(frozen=True)
class MeshShape(Shape):
    mesh: object  # trimesh.Trimesh, watertight
    kind = "mesh"

    def contains(self, pts):
        return self._index().contains(np.asarray(pts, dtype=float))

    def segment_crossings(self, p0, p1):
        rows, t = self._index().crossings(p0, p1)
        return [(rows, t)] if len(rows) else []

    def _index(self):
        """The face grid (built on first use, once per placed mesh): memory bounded by the query,
        not by faces x moves; on the surface counts as inside."""
        index = self.__dict__.get("_mesh_index")
        if index is None:
            from .meshindex import MeshIndex
            index = MeshIndex(self.mesh.vertices, self.mesh.faces, _ON_MM)
            self.__dict__["_mesh_index"] = index
        return index

    def translated(self, d):
        m = self.mesh.copy()
        m.apply_translation(d)
        return MeshShape(m)

    def bounds(self):
        lo, hi = self.mesh.bounds
        return np.asarray(lo), np.asarray(hi)

    def section(self, z_mm):
        lo, hi = self.mesh.bounds
        if not lo[2] <= z_mm <= hi[2]:
            return None
        # A cut exactly through a horizontal face has no segments there: draw the one just inside.
        for z_cut in (z_mm, z_mm - 1e-6, z_mm + 1e-6):
            if lo[2] <= z_cut <= hi[2]:
                sec = self._cut(z_cut)
                if sec is not None:
                    return sec
        return None

    def _cut(self, z_mm):
        """The cut's segments polygonised; a face of that arrangement is kept when its inner point
        is in the mesh (holes and nested shells fall out). No scipy or networkx, unlike trimesh's
        Path route. Ends are rounded to 1e-9 mm so both faces of an edge give the same point."""
        import shapely
        from trimesh.intersections import mesh_plane
        segments = mesh_plane(self.mesh, [0.0, 0.0, 1.0], [0.0, 0.0, z_mm])
        if not len(segments):
            return None
        lines = shapely.linestrings(np.round(segments[:, :, :2], 9))
        faces = shapely.get_parts(shapely.polygonize(lines))
        if not len(faces):
            return None
        inner = shapely.get_coordinates(shapely.point_on_surface(faces))
        keep = self.contains(np.column_stack([inner, np.full(len(inner), z_mm)]))
        return shapely.union_all(faces[keep]) if keep.any() else None


class Everywhere(Shape):
    kind = "everywhere"

    def contains(self, pts):
        return np.ones(len(pts), dtype=bool)

    def translated(self, d):
        return self

    def section(self, z_mm):
        from shapely.geometry import box
        return box(-1e4, -1e4, 1e4, 1e4)

    def __repr__(self):
        return "Everywhere()"


def _sampled_section(shape: Shape, z_mm: float, step_mm: float = 0.25):
    """Fallback section by sampling a grid (tilted cylinders): good enough for drawing."""
    b = shape.bounds()
    if b is None:
        return None
    lo, hi = b
    from shapely.geometry import box as sbox
    from shapely.ops import unary_union
    xs = np.arange(lo[0], hi[0] + step_mm, step_mm)
    ys = np.arange(lo[1], hi[1] + step_mm, step_mm)
    gx, gy = np.meshgrid(xs, ys)
    pts = np.column_stack([gx.ravel(), gy.ravel(), np.full(gx.size, z_mm)])
    inside = shape.contains(pts)
    if not inside.any():
        return None
    h = step_mm / 2
    return unary_union([sbox(x - h, y - h, x + h, y + h) for x, y, _ in pts[inside]])


# -- distance to where membership changes (for the check's independent placement) -----------------
#
# Every shape below is an AND of closed predicates g(q) >= 0 (half-spaces, a cylinder's wall, a
# polygon in XY, a mesh's solid). ``_membership_bound`` gives, per point, whether it is inside and a
# lower bound on how far from it the shape's membership can change:
#
# - inside, membership changes only where some predicate turns false: the minimum of the predicates'
#   bounds;
# - outside, it can turn true only once every false predicate is true: the maximum of the false
#   predicates' bounds.
#
# Two kinds of bound: along a ray p + t u (t >= 0, ``direction`` given: straight beads) or anywhere in
# the open ball around p (arcs). A hull [hull_lo, hull_hi] (the axis-aligned box holding the rest of
# the bead) drops predicates that are constant over it, so a bead lying *in* a face's plane is not held
# at distance 0 by that face: its edges are still edges of the other predicates.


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


def _shape_boundary_distance(shape, pts, direction=None, hull_lo=None, hull_hi=None) -> np.ndarray:
    pts = np.asarray(pts, dtype=float).reshape(-1, 3)
    return shape._membership_bound(pts, direction, hull_lo, hull_hi)[1]


def _box_mb(self, pts, direction=None, hull_lo=None, hull_hi=None):
    return box_membership_bound(self.lo, self.hi, pts, direction, hull_lo, hull_hi)


def _halfspace_mb(self, pts, direction=None, hull_lo=None, hull_hi=None):
    g = (pts - self.point) @ self.normal + _ON_MM  # as Halfspace.contains
    rate = None if direction is None else direction @ self.normal
    gmin, gmax = _hull_range(self.normal, float(self.point @ self.normal) - _ON_MM, hull_lo, hull_hi)
    return g >= 0, _linear_bound(g, rate, gmin, gmax)


def _cylinder_mb(self, pts, direction=None, hull_lo=None, hull_hi=None, coaxial=None):
    """``coaxial`` (n,) bool: the rest of the bead keeps its distance to the axis (an arc about
    it), so the wall predicate is constant along it."""
    a = self.axis
    v = pts - self.base
    s, r2 = self._axial_radial2(pts)  # as Cylinder.contains, _ON_MM outside the nominal surface
    rad = self.radius + _ON_MM
    rr = rad * rad
    length = self.length + 2.0 * _ON_MM
    s_on = s + _ON_MM
    g = np.column_stack([s_on, length - s_on, rr - r2])
    d0 = float(self.base @ a) - _ON_MM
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
            cv = corners - self.base
            cs = cv @ a  # (the radial part only: the axial shift does not matter)
            cr2 = np.einsum("kij,kij->ki", cv, cv) - cs * cs
            wall = np.where(np.all(cr2 <= rr, axis=0), np.inf, wall)
        if coaxial is not None:
            wall = np.where(coaxial, np.inf, wall)
        b = np.column_stack([caps, wall])
    return _and_bound(g, b)


def _prism_mb(self, pts, direction=None, hull_lo=None, hull_hi=None):
    import shapely
    n = len(pts)
    poly = self._closed_polygon()  # as Prism.contains: the faces _ON_MM outside the nominal ones
    zg = np.column_stack([pts[:, 2] - (self.z0 - _ON_MM), (self.z1 + _ON_MM) - pts[:, 2]])
    inxy = shapely.intersects_xy(poly, pts[:, 0], pts[:, 1])
    dxy = shapely.distance(poly.boundary, shapely.points(pts[:, 0], pts[:, 1]))
    if direction is not None:
        zb = halfspace_ray_mm(zg, np.column_stack([direction[:, 2], -direction[:, 2]]))
        pb = _polygon_ray_mm(poly, pts, direction)
    else:
        if hull_lo is None:
            zb = np.abs(zg)
        else:
            zmin = np.column_stack([hull_lo[:, 2] - (self.z0 - _ON_MM), (self.z1 + _ON_MM) - hull_hi[:, 2]])
            zmax = np.column_stack([hull_hi[:, 2] - (self.z0 - _ON_MM), (self.z1 + _ON_MM) - hull_lo[:, 2]])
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


def _mesh_mb(self, pts, direction=None, hull_lo=None, hull_hi=None):
    inside = self.contains(pts)
    b = np.full(len(pts), np.inf)
    lo, hi = self.mesh.bounds
    near = np.ones(len(pts), dtype=bool) if hull_lo is None else \
        np.all((hull_hi >= lo) & (hull_lo <= hi), axis=1)
    if near.any():
        q = pts[near]
        # in batches: trimesh's query holds every candidate triangle of every point at once
        dist = np.concatenate([self.mesh.nearest.on_surface(q[k:k + 256])[1]
                               for k in range(0, len(q), 256)]) if len(q) else np.zeros(0)
        # contains() takes points within _ON_MM of the surface as on it
        b[near] = np.where(inside[near], dist, np.maximum(dist - _ON_MM, 0.0))
    return inside, b


def _everywhere_mb(self, pts, direction=None, hull_lo=None, hull_hi=None):
    return np.ones(len(pts), dtype=bool), np.full(len(pts), np.inf)


def _add_bounds() -> None:
    doc = """Lower bound (mm) on how far from each point the shape's membership can change.

        pts : (n, 3). With ``direction`` (n, 3, unit rows): along the ray p + t u, t >= 0; without it,
        anywhere in the open ball around p. With ``hull_lo``/``hull_hi`` (n, 3): only changes at points
        of that axis-aligned box count (the rest of the bead lies in it). inf where none can happen.
        """
    for cls, fn in ((Box, _box_mb), (Halfspace, _halfspace_mb), (Cylinder, _cylinder_mb),
                    (Prism, _prism_mb), (MeshShape, _mesh_mb), (Everywhere, _everywhere_mb)):
        cls._membership_bound = fn
    Shape.boundary_distance = _shape_boundary_distance
    Shape.boundary_distance.__doc__ = doc


_add_bounds()
