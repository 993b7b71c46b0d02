"""The pole map: ordered regions -> target polarity at any point of the bed.

A *domain* is one (region, stripe) pair, or the default. ``domain_ids(points)`` gives each point the
domain that applies there (regions in file order, the later one winning on overlaps and on shared
boundaries); ``domains[id]`` says its polarity and where it came from.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .index import NON_BOX_PAD_MM, RegionIndex
from .shapes import _ON_MM, Box, Everywhere, Halfspace, Prism, Shape

#: A plane is a candidate for a box that comes this close to it along its normal: well above the
#: rounding of a dot product, so the exact crossing test that follows sees every plane it would
#: have seen among all of them.
_PLANE_REACH_MM = 1e-6

__all__ = ["POLARITIES", "POLARITY_CODE", "polarity_codes", "Stripes", "Region", "Domain", "PoleMap"]

#: The polarities in the order of their codes: every int8 polarity array (the simulator's, the
#: preview's, the processor's) holds the index into this tuple, 0 off, 1 N, 2 S.
POLARITIES = ("off", "N", "S")
#: Polarity name -> its code.
POLARITY_CODE = {name: code for code, name in enumerate(POLARITIES)}


def polarity_codes(names) -> np.ndarray:
    """Polarity names ("N", "S", "off"), e.g. a map's ``polarity_of`` -> (n,) int8 codes."""
    return np.array([POLARITY_CODE[str(n)] for n in names], dtype=np.int8)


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
        self._build_index()

    # -- evaluation ---------------------------------------------------------------------------------
    def domain_ids(self, pts: np.ndarray) -> np.ndarray:
        """pts : (n, 3) float, bed mm -> (n,) int domain id (0 = default).

        Each point tests only the regions whose bounds it meets (:meth:`regions_near`); of those
        containing it, the last in the map wins.
        """
        pts = np.asarray(pts, dtype=float).reshape(-1, 3)
        n = len(pts)
        out = np.zeros(n, dtype=np.int32)
        if n == 0 or not self.regions:
            return out
        rows, regs = self._index.pairs(pts, pts)
        if not len(rows):
            return out
        dom = self._pair_domains(pts, rows, regs)
        hit = np.flatnonzero(dom >= 0)
        rows, dom = rows[hit], dom[hit]
        # Pairs come sorted by (point, region): the last hit of a point is its latest region.
        last = np.concatenate([rows[1:] != rows[:-1], [True]]) if len(rows) else rows.astype(bool)
        out[rows[last]] = dom[last]
        return out

    def _pair_domains(self, pts: np.ndarray, rows: np.ndarray, regs: np.ndarray) -> np.ndarray:
        """Domain id of each (point, region) pair, -1 where the region does not hold the point.

        A plain box holds every point its bounds test passed (that test is Box.contains); other
        regions are asked once each, for all their points.
        """
        dom = np.where(self._plain_box[regs], self._first_ids[regs], -1).astype(np.int64)
        ask = np.flatnonzero(~self._plain_box[regs])
        if not len(ask):
            return dom
        order = ask[np.argsort(regs[ask], kind="stable")]
        cut = np.flatnonzero(np.diff(regs[order])) + 1
        for grp in np.split(order, cut):
            k = int(regs[grp[0]])
            r = self.regions[k]
            sub = pts[rows[grp]]
            inside = r.shape.contains(sub)
            if r.stripes is None:
                dom[grp[inside]] = self._first_ids[k]
            else:
                idx = r.stripes.index(r.stripes.coordinate(sub))
                hit = inside & (idx >= 0)
                dom[grp[hit]] = self._first_ids[k] + idx[hit]
        return dom

    def regions_near(self, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Candidate regions for axis-aligned query boxes.

        lo, hi : (n, 3) float, bed mm (a point: lo = hi).
        Returns (rows, regions), both (k,) int64, sorted by row then region: every region that can
        hold a point of box ``rows[i]`` is listed (its bounds, grown by the shapes' on-boundary
        tolerance, meet the box); unbounded regions (half-spaces, ``everywhere``) are listed for
        every box. A superset: test ``contains`` on the candidates. Cost and memory grow with the
        pairs returned, not with boxes x regions.
        """
        lo = np.asarray(lo, dtype=float).reshape(-1, 3)
        hi = np.asarray(hi, dtype=float).reshape(-1, 3)
        return self._index.pairs(lo, hi)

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
        """The map's distinct planes in first-seen order, and per region the ids of its shape's
        planes and of its stripe edges (so a move's planes come from the regions near it)."""
        box_planes = self._box_planes()
        rows = [self._region_planes(r, box_planes.get(k)) for k, r in enumerate(self.regions)]
        n_shape = [len(sp) for sp, _ in rows]
        n_stripe = [len(ep) for _, ep in rows]
        # + 0.0: -0.0 and 0.0 are one plane.
        flat = np.concatenate([np.zeros((0, 4)), *(x for pair in rows for x in pair)]) + 0.0
        if not len(flat):
            self._shape_plane_ids = [np.zeros(0, dtype=np.int64) for _ in self.regions]
            self._stripe_plane_ids = [None] * len(self.regions)
            return np.zeros((0, 3)), np.zeros(0)
        uniq, ids = _first_seen_unique(flat)
        self._shape_plane_ids, self._stripe_plane_ids = [], []
        k = 0
        for r, a, b in zip(self.regions, n_shape, n_stripe):
            self._shape_plane_ids.append(ids[k:k + a])
            self._stripe_plane_ids.append(ids[k + a:k + a + b] if r.stripes is not None else None)
            k += a + b
        return uniq[:, :3].copy(), uniq[:, 3].copy()

    def _box_planes(self) -> dict[int, np.ndarray]:
        """The six face planes (6, 4) of every box region, built at once: maps of many boxes."""
        boxes = [k for k, r in enumerate(self.regions) if isinstance(r.shape, Box)]
        if not boxes:
            return {}
        lo = np.array([self.regions[k].shape.lo for k in boxes], dtype=float)
        hi = np.array([self.regions[k].shape.hi for k in boxes], dtype=float)
        out = np.empty((len(boxes), 6, 4))
        out[:, :, :3] = np.repeat(np.eye(3), 2, axis=0)        # x lo, x hi, y lo, y hi, z lo, z hi
        out[:, :, 3] = np.stack([lo, hi], axis=2).reshape(len(boxes), 6)
        return dict(zip(boxes, out))

    @staticmethod
    def _region_planes(r: Region, shape: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """(shape planes (a, 4), stripe edge planes (b, 4)) of one region, rows (nx, ny, nz, d);
        ``shape`` is given for a box (built in bulk)."""
        if shape is None:
            shape = np.array([(*map(float, n), float(d)) for n, d in r.shape.planes()],
                             dtype=float).reshape(-1, 4)
        if r.stripes is None:
            return shape, np.zeros((0, 4))
        e = np.asarray(r.stripes.edges, dtype=float)
        edges = np.column_stack([np.broadcast_to(r.stripes.axis.astype(float), (len(e), 3)), e])
        return shape, edges

    @property
    def planes(self) -> tuple[np.ndarray, np.ndarray]:
        """Every boundary plane of the map: normals (k, 3) and offsets (k,), n . p = d."""
        return self._planes

    def planes_near(self, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Candidate planes for query boxes: (rows, plane ids into :attr:`planes`), (k,) int64,
        sorted by row then plane, without repeats.

        lo, hi : (n, 3) float, bed mm. The planes of every region :meth:`regions_near` lists, and of
        a striped region only the stripe edges whose coordinate the box's range along the stripe
        axis reaches (a sorted search, so 100k stripes cost what the few near a move cost).
        """
        lo = np.asarray(lo, dtype=float).reshape(-1, 3)
        hi = np.asarray(hi, dtype=float).reshape(-1, 3)
        rows, regs = self._index.pairs(lo, hi)
        out_rows, out_planes = [], []
        counts = self._n_shape_planes[regs]
        out_rows.append(np.repeat(rows, counts))
        k = np.arange(int(counts.sum())) - np.repeat(np.cumsum(counts) - counts, counts)
        out_planes.append(self._shape_plane_flat[np.repeat(self._shape_plane_start[regs], counts) + k])
        striped = np.flatnonzero(self._striped[regs])
        if len(striped):
            order = striped[np.argsort(regs[striped], kind="stable")]
            cut = np.flatnonzero(np.diff(regs[order])) + 1
            for grp in np.split(order, cut):
                q, ids = self._stripe_planes_near(int(regs[grp[0]]), lo[rows[grp]], hi[rows[grp]])
                out_rows.append(rows[grp][q])
                out_planes.append(ids)
        r = np.concatenate(out_rows)
        p = np.concatenate(out_planes)
        n_planes = max(1, len(self._planes[1]))
        key = np.unique(r * n_planes + p)
        return key // n_planes, key % n_planes

    def _stripe_planes_near(self, k: int, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Stripe edges of region k within reach of each box: (box index, plane id)."""
        st = self.regions[k].stripes
        a = st.axis
        # The box's range along the axis, grown so rounding never drops an edge the box reaches.
        s_lo = np.minimum(lo * a, hi * a).sum(axis=1)
        s_hi = np.maximum(lo * a, hi * a).sum(axis=1)
        pad = _PLANE_REACH_MM + 1e-12 * np.maximum(np.abs(s_lo), np.abs(s_hi))
        i0 = np.searchsorted(st.edges, s_lo - pad, side="left")
        i1 = np.searchsorted(st.edges, s_hi + pad, side="right")
        counts = np.maximum(i1 - i0, 0)
        q = np.repeat(np.arange(len(lo)), counts)
        j = np.repeat(i0, counts) + np.arange(int(counts.sum())) - np.repeat(np.cumsum(counts) - counts,
                                                                             counts)
        return q, self._stripe_plane_ids[k][j]

    def segment_crossings(self, p0: np.ndarray, p1: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
        """Crossings with curved boundaries (cylinder walls, meshes): a list of (rows, t). Each
        curved region is asked only for the moves whose bounds meet its own."""
        if not self._curved.any():
            return []
        rows, regs = self._index.pairs(np.minimum(p0, p1), np.maximum(p0, p1))
        keep = self._curved[regs]
        rows, regs = rows[keep], regs[keep]
        out = []
        if not len(rows):
            return out
        order = np.argsort(regs, kind="stable")
        cut = np.flatnonzero(np.diff(regs[order])) + 1
        for grp in np.split(order, cut):
            sel = rows[grp]
            for sub_rows, t in self.regions[int(regs[grp[0]])].shape.segment_crossings(p0[sel], p1[sel]):
                out.append((sel[sub_rows], t))
        return out

    def _build_index(self) -> None:
        """The region grid and the per-region lookup tables the batched queries use."""
        n = len(self.regions)
        lo = np.full((n, 3), np.nan)
        hi = np.full((n, 3), np.nan)
        for k, b in enumerate(self._bounds):
            if b is not None:
                lo[k], hi[k] = b
        is_box = np.array([isinstance(r.shape, Box) for r in self.regions], dtype=bool)
        pad = np.where(is_box, 0.0, NON_BOX_PAD_MM)
        self._index = RegionIndex(lo, hi, pad)
        self._first_ids = np.array(self._first_id, dtype=np.int64)
        self._striped = np.array([r.stripes is not None for r in self.regions], dtype=bool)
        self._plain_box = is_box & ~self._striped
        self._curved = np.array([type(r.shape).segment_crossings is not Shape.segment_crossings
                                 for r in self.regions], dtype=bool)
        self._n_shape_planes = np.array([len(v) for v in self._shape_plane_ids], dtype=np.int64)
        self._shape_plane_start = np.concatenate([[0], np.cumsum(self._n_shape_planes)[:-1]]) \
            .astype(np.int64)
        self._shape_plane_flat = np.concatenate([np.zeros(0, dtype=np.int64), *self._shape_plane_ids])

    def translated(self, d) -> "PoleMap":
        d = np.asarray(d, dtype=float)
        extent = None if self.extent is None else (self.extent[0] + d, self.extent[1] + d)
        return PoleMap([r.translated(d) for r in self.regions], self.default, self.frame, extent,
                       self.source, self.offset_mm + d)


def _first_seen_unique(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distinct rows of a (n, 4) float array in the order they first appear, and each row's id."""
    order = np.lexsort(rows.T[::-1])                      # stable: a group starts at its first row
    s = rows[order]
    new = np.concatenate([[True], np.any(s[1:] != s[:-1], axis=1)])
    group = np.cumsum(new) - 1
    first = order[new]                                    # first original row of each group
    rank = np.empty(len(first), dtype=np.int64)
    rank[np.argsort(first, kind="stable")] = np.arange(len(first))
    ids = np.empty(len(rows), dtype=np.int64)
    ids[order] = rank[group]
    return rows[np.sort(first)], ids
