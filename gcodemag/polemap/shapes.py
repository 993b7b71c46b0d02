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
