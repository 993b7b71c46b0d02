"""The pole map: ordered regions -> target polarity at any point of the bed.

A *domain* is one (region, stripe) pair, or the default. ``domain_ids(points)`` gives each point the
domain that applies there (regions in file order, the later one winning on overlaps and on shared
boundaries); ``domains[id]`` says its polarity and where it came from.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .shapes import _ON_MM, Box, Everywhere, Halfspace, Prism, Shape

__all__ = ["POLARITIES", "Stripes", "Region", "Domain", "PoleMap"]

POLARITIES = ("N", "S", "off")


@dataclass(frozen=True)
class Stripes:
    """len(pattern) stripes along unit ``axis`` between ``edges[0]`` and ``edges[-1]`` (mm).

    A stripe covers [start, end) except the last, which covers [start, to]: a point exactly on an
    inner edge takes the upper stripe.
    """

    axis: np.ndarray
    edges: np.ndarray          # (k + 1,) increasing
    pattern: tuple[str, ...]   # polarity per stripe: "N", "S" or "off"

    def coordinate(self, pts: np.ndarray) -> np.ndarray:
        return pts @ self.axis

    def index(self, s: np.ndarray) -> np.ndarray:
        """Stripe index per coordinate, -1 outside [from, to]."""
        # Within _ON_MM of an edge counts as on it (the upper stripe), as for the shapes' faces.
        idx = np.searchsorted(self.edges[1:-1], s + _ON_MM, side="right")
        outside = (s < self.edges[0] - _ON_MM) | (s > self.edges[-1] + _ON_MM)
        return np.where(outside, -1, idx)

    def translated(self, d: np.ndarray) -> "Stripes":
        return Stripes(self.axis, self.edges + float(d @ self.axis), self.pattern)


@dataclass(frozen=True)
class Region:
    name: str
    index: int                 # position in the map (0-based)
    shape: Shape
    polarity: str | None = None
    stripes: Stripes | None = None

    @property
    def n_domains(self) -> int:
        return len(self.stripes.pattern) if self.stripes is not None else 1

    def translated(self, d: np.ndarray) -> "Region":
        return Region(self.name, self.index, self.shape.translated(d), self.polarity,
                      self.stripes.translated(d) if self.stripes is not None else None)


@dataclass(frozen=True)
class Domain:
    polarity: str
    region: str | None         # None for the map's default
    stripe: int | None = None  # 0-based stripe index
    stripes: int | None = None  # number of stripes in the region

    def label(self) -> str:
        if self.region is None:
            return f"{self.polarity}, default"
        text = f'{self.polarity}, region "{self.region}"'
        if self.stripe is not None:
            text += f", stripe {self.stripe + 1}/{self.stripes}"
        return text


@dataclass
class PoleMap:
    regions: list[Region]
    default: str = "off"
    frame: str = "bed"
    extent: tuple[np.ndarray, np.ndarray] | None = None
    source: str = "<map>"
    offset_mm: np.ndarray = field(default_factory=lambda: np.zeros(3))
    domains: list[Domain] = field(init=False)
    _first_id: list[int] = field(init=False)

    def __post_init__(self) -> None:
        self.domains = [Domain(self.default, None)]
        self._first_id = []
        for r in self.regions:
            self._first_id.append(len(self.domains))
            if r.stripes is None:
                self.domains.append(Domain(r.polarity, r.name))
            else:
                k = len(r.stripes.pattern)
                self.domains.extend(Domain(p, r.name, i, k) for i, p in enumerate(r.stripes.pattern))
        self.polarity_of = np.array([d.polarity for d in self.domains], dtype=object)
        self._bounds = [r.shape.bounds() for r in self.regions]
        #: Every boundary lies on the map's planes (no cylinder walls, no meshes).
        self.planar = all(isinstance(r.shape, (Box, Halfspace, Prism, Everywhere))
                          for r in self.regions)
        self._planes = self._collect_planes()
        self._boxes = _BoxIndex(self) if sum(isinstance(r.shape, Box) for r in self.regions) >= 8 \
            else None

    # -- evaluation ---------------------------------------------------------------------------------
    def domain_ids(self, pts: np.ndarray) -> np.ndarray:
        """pts : (n, 3) float, bed mm -> (n,) int domain id (0 = default)."""
        pts = np.asarray(pts, dtype=float).reshape(-1, 3)
        n = len(pts)
        out = np.zeros(n, dtype=np.int32)
        if n == 0 or not self.regions:
            return out
        if self._boxes is not None:
            return self._boxes.domain_ids(pts)
        # Later regions win, so walk them from the last and test only points still unclaimed; with
        # many regions, points sorted by x let each bounded region look only at its own x slab.
        claimed = np.zeros(n, dtype=bool)
        sort = len(self.regions) >= 8 and n >= 64
        if sort:
            order = np.argsort(pts[:, 0], kind="stable")
            xs = pts[order, 0]
        for r, first, bounds in zip(reversed(self.regions), reversed(self._first_id),
                                    reversed(self._bounds)):
            if sort and bounds is not None:
                lo = np.searchsorted(xs, bounds[0][0], side="left")
                hi = np.searchsorted(xs, bounds[1][0], side="right")
                cand = order[lo:hi]
            else:
                cand = np.arange(n)
            cand = cand[~claimed[cand]]
            if not len(cand):
                continue
            sub = pts[cand]
            inside = r.shape.contains(sub)
            if r.stripes is None:
                hit = inside
                out[cand[hit]] = first
            else:
                idx = r.stripes.index(r.stripes.coordinate(sub))
                hit = inside & (idx >= 0)
                out[cand[hit]] = first + idx[hit]
            claimed[cand[hit]] = True
        return out

    def polarity_at(self, pts: np.ndarray) -> np.ndarray:
        """(n, 3) bed mm -> (n,) array of "N" / "S" / "off"."""
        return self.polarity_of[self.domain_ids(pts)]

    def region_of_domain(self, domain_id: int) -> int | None:
        """Index of the region a domain id belongs to (None for the default)."""
        if domain_id == 0:
            return None
        for k in range(len(self._first_id) - 1, -1, -1):
            if domain_id >= self._first_id[k]:
                return k
        return None

    # -- boundaries --------------------------------------------------------------------------------
    def _collect_planes(self) -> tuple[np.ndarray, np.ndarray]:
        seen: dict[tuple, None] = {}
        for r in self.regions:
            planes = list(r.shape.planes())
            if r.stripes is not None:
                planes += [(r.stripes.axis, float(e)) for e in r.stripes.edges]
            for n, d in planes:
                # Exact values: a rounded plane would sit beside the face it stands for.
                seen.setdefault((*map(float, n), float(d)), None)
        if not seen:
            return np.zeros((0, 3)), np.zeros(0)
        arr = np.array(list(seen))
        return arr[:, :3].copy(), arr[:, 3].copy()

    @property
    def planes(self) -> tuple[np.ndarray, np.ndarray]:
        """Every boundary plane of the map: normals (k, 3) and offsets (k,), n . p = d."""
        return self._planes

    def segment_crossings(self, p0: np.ndarray, p1: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
        out = []
        for r in self.regions:
            out.extend(r.shape.segment_crossings(p0, p1))
        return out

    def translated(self, d) -> "PoleMap":
        d = np.asarray(d, dtype=float)
        extent = None if self.extent is None else (self.extent[0] + d, self.extent[1] + d)
        return PoleMap([r.translated(d) for r in self.regions], self.default, self.frame, extent,
                       self.source, self.offset_mm + d)


class _BoxIndex:
    """Domain lookup for maps of many boxes (checkerboards of domains).

    A grid over the boxes' XY extent lists the (stripe-less) boxes meeting each cell; every point
    tests only its cell's boxes, all points at once, instead of every region walking over all the
    points. Other regions are tested as usual. The winner is the last region containing the point.
    """

    def __init__(self, pmap: PoleMap, cells: int = 48) -> None:
        self.pmap = pmap
        regs = pmap.regions
        plain = [k for k, r in enumerate(regs) if isinstance(r.shape, Box) and r.stripes is None]
        self.box_rows = np.array(plain, dtype=np.int64)
        self.other_rows = [k for k in range(len(regs)) if k not in set(plain)]
        self.striped_rows = [k for k, r in enumerate(regs) if r.stripes is not None]
        lo = np.array([regs[k].shape.lo for k in plain]).reshape(-1, 3)
        hi = np.array([regs[k].shape.hi for k in plain]).reshape(-1, 3)
        self.lo, self.hi = lo, hi
        self.glo = lo[:, :2].min(axis=0)
        self.ghi = hi[:, :2].max(axis=0)
        self.n = cells
        self.cell = np.maximum((self.ghi - self.glo) / cells, 1e-9)
        lists: list[list[int]] = [[] for _ in range(cells * cells)]
        c0 = np.clip(np.floor((lo[:, :2] - self.glo) / self.cell).astype(int) - 1, 0, cells - 1)
        c1 = np.clip(np.floor((hi[:, :2] - self.glo) / self.cell).astype(int) + 1, 0, cells - 1)
        for j in range(len(lo)):  # one cell of margin: no point on a box face is missed
            for cx in range(c0[j, 0], c1[j, 0] + 1):
                for cy in range(c0[j, 1], c1[j, 1] + 1):
                    lists[cx * cells + cy].append(j)
        width = max(1, max(len(v) for v in lists))
        table = np.full((cells * cells, width), -1, dtype=np.int64)
        for c, v in enumerate(lists):
            table[c, :len(v)] = v
        self.table = table
        self.first_id = np.array([0] + [pmap._first_id[k] for k in range(len(regs))], dtype=np.int32)

    def domain_ids(self, pts: np.ndarray) -> np.ndarray:
        pmap = self.pmap
        n = len(pts)
        region = np.full(n, -1, dtype=np.int64)
        c = np.floor((pts[:, :2] - self.glo) / self.cell).astype(np.int64)
        near = np.flatnonzero(np.all((c >= -1) & (c <= self.n), axis=1))
        if len(near):
            cc = np.clip(c[near], 0, self.n - 1)
            cand = self.table[cc[:, 0] * self.n + cc[:, 1]]           # (r, width) box indices
            valid = cand >= 0
            j = np.where(valid, cand, 0)
            p = pts[near]
            hit = valid
            for k in range(3):
                v = p[:, k:k + 1]
                hit = hit & (v >= self.lo[j, k] - _ON_MM) & (v <= self.hi[j, k] + _ON_MM)
            region[near] = np.where(hit, self.box_rows[j], -1).max(axis=1)
        for k in self.other_rows:  # other shapes and striped regions: later regions still win
            r = pmap.regions[k]
            inside = r.shape.contains(pts)
            if r.stripes is not None:
                inside &= r.stripes.index(r.stripes.coordinate(pts)) >= 0
            region[inside & (region < k)] = k
        out = self.first_id[region + 1]
        for k in self.striped_rows:
            sel = np.flatnonzero(region == k)
            if len(sel):
                st = pmap.regions[k].stripes
                out[sel] += st.index(st.coordinate(pts[sel])).astype(np.int32)
        return out
