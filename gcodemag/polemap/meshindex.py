"""Closed triangle meshes as regions: point membership and segment crossings in bounded memory.

trimesh's own ``contains`` and ray queries build (query x candidate face) arrays over rays that run
to the mesh's bounds, so memory grows with faces x moves (and they need rtree and scipy). Here an XY
grid lists the faces whose XY bounds meet each cell, and every query looks only at the faces of its
own cells, in batches of at most ``_PAIRS`` (query, face) pairs.

- ``contains``: a vertical ray from each point upward, counted by parity. A ray through a shared
  edge or a vertex is the classic trap; the projected edge functions are computed from each edge's
  lower-numbered vertex, so the two faces of an edge see bit-identical values, and zeros are broken
  by simulation of simplicity (the point pushed by (e, e^2)): such a ray counts once, or twice where
  it grazes a silhouette. Points within ``_ON_MM`` of a face are inside (a closed set).
- ``crossings``: each segment is cut into pieces no longer than a cell; a piece meets the faces of
  the cells its bounds cover; a face's t is kept where the hit lies in the face grown by ``_EDGE_MM``
  (a superset of the true crossings, as the splitter expects).
"""

from __future__ import annotations

import numpy as np

__all__ = ["MeshIndex"]

#: Largest number of (query, face) pairs held at once: about 100 MB of temporaries.
_PAIRS = 1 << 19
#: Hits this close outside a face still give a crossing candidate (edges, vertices).
_EDGE_MM = 1e-6


class MeshIndex:
    """vertices : (nv, 3) float mm, faces : (nf, 3) int, a closed mesh; on_mm : surface tolerance."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, on_mm: float) -> None:
        self.on_mm = on_mm
        v = np.asarray(vertices, dtype=np.float64)
        f = np.asarray(faces, dtype=np.int64)
        tri = v[f]                                            # (nf, 3, 3)
        self.tri = tri
        self.lo = tri.min(axis=1) - on_mm
        self.hi = tri.max(axis=1) + on_mm
        normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        norm = np.linalg.norm(normal, axis=1)
        self.normal = normal / np.where(norm > 0, norm, 1.0)[:, None]
        self.offset = np.einsum("ij,ij->i", self.normal, tri[:, 0])
        # In-plane inward edge normals: a point's distance inside each edge.
        edge = np.roll(tri, -1, axis=1) - tri
        inward = np.cross(self.normal[:, None, :], edge)
        self.inward = inward / np.maximum(np.linalg.norm(inward, axis=2), 1e-300)[:, :, None]
        self._projected_edges(v, f)
        self._grid(len(f))

    # -- set-up ------------------------------------------------------------------------------------
    def _projected_edges(self, v: np.ndarray, f: np.ndarray) -> None:
        """Per face and edge: origin and delta from the lower vertex index (canonical), the sign
        that turns the canonical edge function into the face's, and the tie-break sign."""
        a, b = f, np.roll(f, -1, axis=1)
        lo_idx, hi_idx = np.minimum(a, b), np.maximum(a, b)
        self.e_org = v[lo_idx][..., :2]                       # (nf, 3, 2)
        self.e_dir = v[hi_idx][..., :2] - self.e_org
        dx, dy = self.e_dir[..., 0], self.e_dir[..., 1]
        self.e_tie = np.sign(np.where(dy != 0.0, -dy, dx))    # f at p + (e, e^2) when f(p) = 0
        t = self.tri
        area = ((t[:, 1, 0] - t[:, 0, 0]) * (t[:, 2, 1] - t[:, 0, 1]) -
                (t[:, 1, 1] - t[:, 0, 1]) * (t[:, 2, 0] - t[:, 0, 0]))
        orient = np.sign(area)
        self.e_sign = np.where(a == lo_idx, 1.0, -1.0) * orient[:, None]
        self.projects = orient != 0.0                         # vertical faces project to lines

    def _grid(self, nf: int) -> None:
        self.glo = self.lo[:, :2].min(axis=0)
        ghi = self.hi[:, :2].max(axis=0)
        self.n = int(np.clip(np.sqrt(nf / 2.0), 1, 1024))
        self.cell = np.maximum((ghi - self.glo) / self.n, 1e-9)
        c0 = self._cell_xy(self.lo[:, :2])
        c1 = self._cell_xy(self.hi[:, :2])
        wx, wy = c1[:, 0] - c0[:, 0] + 1, c1[:, 1] - c0[:, 1] + 1
        per = wx * wy
        face = np.repeat(np.arange(nf), per)
        k = np.arange(per.sum()) - np.repeat(np.cumsum(per) - per, per)
        cells = (c0[face, 0] + k // wy[face]) * self.n + c0[face, 1] + k % wy[face]
        order = np.argsort(cells, kind="stable")
        self.cell_faces = face[order]
        self.cell_start = np.searchsorted(cells[order], np.arange(self.n * self.n + 1))

    def _cell_xy(self, xy: np.ndarray) -> np.ndarray:
        return np.clip(np.floor((xy - self.glo) / self.cell).astype(np.int64), 0, self.n - 1)

    def _on_grid(self, xy: np.ndarray) -> np.ndarray:
        ghi = self.glo + self.cell * self.n
        return np.all((xy >= self.glo) & (xy <= ghi), axis=1)

    # -- batches -----------------------------------------------------------------------------------
    def _batches(self, counts: np.ndarray):
        """Index ranges of queries whose pair counts sum to at most _PAIRS (at least one each)."""
        ends = np.cumsum(counts)
        start = 0
        while start < len(counts):
            base = ends[start - 1] if start else 0
            stop = max(int(np.searchsorted(ends, base + _PAIRS, side="right")), start + 1)
            yield start, stop
            start = stop

    def _pairs(self, cells: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(query index, face index) for every face listed in each query's cell."""
        first, last = self.cell_start[cells], self.cell_start[cells + 1]
        cnt = last - first
        q = np.repeat(np.arange(len(cells)), cnt)
        k = np.arange(cnt.sum()) - np.repeat(np.cumsum(cnt) - cnt, cnt)
        return q, self.cell_faces[first[q] + k]

    # -- membership --------------------------------------------------------------------------------
    def contains(self, pts: np.ndarray) -> np.ndarray:
        """pts : (n, 3) float mm -> (n,) bool, True inside or within on_mm of the surface."""
        out = np.zeros(len(pts), dtype=bool)
        near = np.flatnonzero(self._on_grid(pts[:, :2]))
        if not len(near):
            return out
        cells = self._cell_xy(pts[near, :2])
        cells = cells[:, 0] * self.n + cells[:, 1]
        counts = self.cell_start[cells + 1] - self.cell_start[cells]
        for a, b in self._batches(counts):
            out[near[a:b]] = self._contains_batch(pts[near[a:b]], cells[a:b])
        return out

    def _contains_batch(self, pts: np.ndarray, cells: np.ndarray) -> np.ndarray:
        q, fi = self._pairs(cells)
        p = pts[q]
        # Within the face's z range: is the point on the face (closed set)?
        zok = (p[:, 2] >= self.lo[fi, 2]) & (p[:, 2] <= self.hi[fi, 2])
        on = np.zeros(len(pts), dtype=bool)
        if zok.any():
            on[q[zok][self._on_face(p[zok], fi[zok])]] = True
        # Parity of the faces above the point along +z.
        keep = self.projects[fi] & (p[:, 2] <= self.hi[fi, 2])
        q, fi, p = q[keep], fi[keep], p[keep]
        rel = p[:, None, :2] - self.e_org[fi]                      # (k, 3, 2)
        fval = self.e_dir[fi, :, 0] * rel[..., 1] - self.e_dir[fi, :, 1] * rel[..., 0]
        side = np.where(fval != 0.0, np.sign(fval), self.e_tie[fi]) * self.e_sign[fi]
        inside = np.all(side > 0.0, axis=1)
        q, fi, p = q[inside], fi[inside], p[inside]
        n = self.normal[fi]
        z_face = (self.offset[fi] - n[:, 0] * p[:, 0] - n[:, 1] * p[:, 1]) / n[:, 2]
        above = np.bincount(q[z_face > p[:, 2]], minlength=len(pts))
        return on | (above % 2 == 1)

    def _on_face(self, p: np.ndarray, fi: np.ndarray) -> np.ndarray:
        """Whether each point is within on_mm of its face (plane distance and inside every edge)."""
        plane = np.abs(np.einsum("ij,ij->i", self.normal[fi], p) - self.offset[fi]) <= self.on_mm
        rel = p[:, None, :] - self.tri[fi]
        inner = np.einsum("ijk,ijk->ij", rel, self.inward[fi])
        return plane & np.all(inner >= -self.on_mm, axis=1)

    # -- crossings ---------------------------------------------------------------------------------
    def crossings(self, p0: np.ndarray, p1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(rows, t) where segments p0 -> p1 ((m, 3) mm) may cross the surface, t in (0, 1)."""
        lo, hi = np.minimum(p0, p1), np.maximum(p0, p1)
        near = np.flatnonzero(np.all((hi >= self.lo.min(axis=0)) & (lo <= self.hi.max(axis=0)),
                                     axis=1))
        pieces = self._pieces(p1[near] - p0[near])
        rows_out, t_out = [np.zeros(0, dtype=np.int64)], [np.zeros(0)]
        for a, b in self._batches(pieces):
            group = near[a:b]
            seg, cells = self._segment_cells(p0[group], p1[group], pieces[a:b])
            counts = self.cell_start[cells + 1] - self.cell_start[cells]
            for c, e in self._batches(counts):
                q, fi = self._pairs(cells[c:e])
                s = seg[c:e][q]
                key = np.unique(s * len(self.tri) + fi)        # a face met in two cells counts once
                s, fi = group[key // len(self.tri)], key % len(self.tri)
                r, t = self._segment_hits(p0[s], p1[s], fi)
                rows_out.append(s[r])
                t_out.append(t)
        return np.concatenate(rows_out), np.concatenate(t_out)

    def _pieces(self, d: np.ndarray) -> np.ndarray:
        """How many pieces no longer than a cell each segment (deltas (m, 3)) is cut into."""
        return np.maximum(np.ceil(np.max(np.abs(d[:, :2]) / self.cell, axis=1)), 1).astype(np.int64)

    def _segment_cells(self, p0: np.ndarray, p1: np.ndarray, pieces: np.ndarray
                       ) -> tuple[np.ndarray, np.ndarray]:
        """(segment, cell) pairs, sorted by segment: the cells that pieces of each segment no
        longer than a cell cover (so a long diagonal move does not take its whole bounding box)."""
        d = p1 - p0
        seg = np.repeat(np.arange(len(p0)), pieces)
        k = np.arange(pieces.sum()) - np.repeat(np.cumsum(pieces) - pieces, pieces)
        ta, tb = k / pieces[seg], (k + 1) / pieces[seg]
        a = p0[seg, :2] + ta[:, None] * d[seg, :2]
        b = p0[seg, :2] + tb[:, None] * d[seg, :2]
        lo, hi = np.minimum(a, b), np.maximum(a, b)
        ghi = self.glo + self.cell * self.n
        meets = np.all((hi >= self.glo) & (lo <= ghi), axis=1)
        seg, lo, hi = seg[meets], lo[meets], hi[meets]
        c0, c1 = self._cell_xy(lo), self._cell_xy(hi)
        parts = []
        for dx in (0, 1):
            for dy in (0, 1):
                cx, cy = c0[:, 0] + dx, c0[:, 1] + dy
                ok = (cx <= c1[:, 0]) & (cy <= c1[:, 1])
                parts.append(seg[ok] * (self.n * self.n) + cx[ok] * self.n + cy[ok])
        key = np.unique(np.concatenate(parts))
        return key // (self.n * self.n), key % (self.n * self.n)

    def _segment_hits(self, p0: np.ndarray, p1: np.ndarray, fi: np.ndarray):
        """(pair index, t) where each segment meets its face's plane within the grown face."""
        lo, hi = np.minimum(p0, p1), np.maximum(p0, p1)
        box = np.all((hi >= self.lo[fi]) & (lo <= self.hi[fi]), axis=1)
        idx = np.flatnonzero(box)
        n = self.normal[fi[idx]]
        d = p1[idx] - p0[idx]
        den = np.einsum("ij,ij->i", n, d)
        num = self.offset[fi[idx]] - np.einsum("ij,ij->i", n, p0[idx])
        with np.errstate(divide="ignore", invalid="ignore"):
            t = num / den
        ok = (den != 0.0) & (t > 0.0) & (t < 1.0)
        idx, t, d = idx[ok], t[ok], d[ok]
        hit = p0[idx] + t[:, None] * d
        rel = hit[:, None, :] - self.tri[fi[idx]]
        inner = np.einsum("ijk,ijk->ij", rel, self.inward[fi[idx]])
        keep = np.all(inner >= -_EDGE_MM, axis=1)
        return idx[keep], t[keep]
