"""A uniform grid over the regions' axis-aligned bounds: which regions an AABB (or a point) may touch.

Maps of many regions are answered per query from the cells the query's box covers, so the cost
grows with the regions near a move, not with moves x regions. Unbounded regions (half-spaces,
``everywhere``) and regions covering a large part of the grid are listed for every query.

The candidates are a superset: a region is returned when its bounds, grown by ``pad_mm`` (0 for a
box, whose bounds are its closed set, a little more for curved or mitred shapes whose on-boundary
tolerance reaches past their exact bounds), meet the query's box grown by ``_ON_MM``. For a box and
a point this test is the box's own ``contains`` test, to the bit.
"""

from __future__ import annotations

import numpy as np

from .shapes import _ON_MM

__all__ = ["RegionIndex"]

#: A query box is grown by this before its cells are found, so a point within _ON_MM below a
#: cell edge still reaches the regions starting at that edge (floor() is monotone, this is a margin).
_CELL_MARGIN_MM = 1e-6

#: A region's bounds are grown by this when its shape's closed set may reach past them by rounding
#: (a cylinder's radial tolerance, a polygon buffered with mitred corners, a mesh's surface band).
NON_BOX_PAD_MM = 1e-6

#: At most this many cells per axis; and about this many cells per bounded region overall.
_MAX_CELLS_PER_AXIS = 512
_CELLS_PER_REGION = 2.0

#: A region covering more cells than this is listed for every query instead (keeps the grid small).
_MAX_CELLS_PER_REGION = 4096


class RegionIndex:
    """Grid over region bounds.

    lo, hi : (r, 3) float, bounds per region, NaN rows for unbounded regions (mm)
    pad_mm : (r,) float, how far each region's closed set may reach past its bounds
    """

    def __init__(self, lo: np.ndarray, hi: np.ndarray, pad_mm: np.ndarray) -> None:
        n = len(lo)
        bounded = ~np.isnan(lo).any(axis=1) if n else np.zeros(0, dtype=bool)
        self.lo = np.where(bounded[:, None], lo - pad_mm[:, None], -np.inf) if n else np.zeros((0, 3))
        self.hi = np.where(bounded[:, None], hi + pad_mm[:, None], np.inf) if n else np.zeros((0, 3))
        rows = np.flatnonzero(bounded)
        if len(rows):
            self.glo = self.lo[rows].min(axis=0)
            span = self.hi[rows].max(axis=0) - self.glo
            self.cell_mm = _cell_size_mm(self.hi[rows] - self.lo[rows], span, len(rows))
            self.shape = np.maximum(np.floor(span / self.cell_mm).astype(np.int64) + 1, 1)
            c0, c1 = self._cells(self.lo[rows], self.hi[rows])
            n_cells = np.prod(c1 - c0 + 1, axis=1)
            wide = n_cells > _MAX_CELLS_PER_REGION
        else:
            self.glo, self.cell_mm = np.zeros(3), np.ones(3)
            self.shape = np.ones(3, dtype=np.int64)
            c0 = c1 = np.zeros((0, 3), dtype=np.int64)
            wide = np.zeros(0, dtype=bool)
        #: Regions every query lists: unbounded ones and those too wide for the grid.
        self.always = np.sort(np.concatenate([np.flatnonzero(~bounded), rows[wide]])).astype(np.int64)
        keep = ~wide
        self._build_cells(rows[keep], c0[keep], c1[keep])

    # -- construction ------------------------------------------------------------------------------
    def _cells(self, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Cell ranges (inclusive, clipped to the grid) of boxes given in mm."""
        top = self.shape - 1
        c0 = np.clip(np.floor((lo - self.glo) / self.cell_mm), 0, top).astype(np.int64)
        c1 = np.clip(np.floor((hi - self.glo) / self.cell_mm), 0, top).astype(np.int64)
        return c0, c1

    def _build_cells(self, regions: np.ndarray, c0: np.ndarray, c1: np.ndarray) -> None:
        """CSR lists: cell -> regions meeting it, regions ascending within each cell."""
        q, cell = self._expand(c0, c1)
        reg = regions[q]
        order = np.lexsort((reg, cell))
        n_cells = int(np.prod(self.shape))
        self.cell_start = np.concatenate([[0], np.cumsum(np.bincount(cell, minlength=n_cells))])
        self.cell_regions = reg[order]

    def _expand(self, c0: np.ndarray, c1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Every cell of every range: (range index, flat cell id), both (total,)."""
        ext = c1 - c0 + 1
        counts = np.prod(ext, axis=1)
        q = np.repeat(np.arange(len(c0)), counts)
        k = np.arange(int(counts.sum())) - np.repeat(np.cumsum(counts) - counts, counts)
        ny_nz = ext[q, 1] * ext[q, 2]
        ix, rem = np.divmod(k, ny_nz)
        iy, iz = np.divmod(rem, ext[q, 2])
        cx, cy, cz = c0[q, 0] + ix, c0[q, 1] + iy, c0[q, 2] + iz
        return q, (cx * self.shape[1] + cy) * self.shape[2] + cz

    # -- queries -----------------------------------------------------------------------------------
    def pairs(self, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Candidate (query, region) pairs for query boxes lo, hi : (n, 3) mm.

        Returns (rows, regions), both (k,) int64, sorted by row then region, without repeats.
        A region is a candidate when its padded bounds meet the query box within _ON_MM.
        """
        n = len(lo)
        if n == 0 or len(self.lo) == 0:
            return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
        rows, regs = self._grid_pairs(lo, hi)
        if len(self.always):
            rows = np.concatenate([rows, np.repeat(np.arange(n), len(self.always))])
            regs = np.concatenate([regs, np.tile(self.always, n)])
        # The exact test; for a point and a box region it is Box.contains itself.
        ok = np.all((hi[rows] >= self.lo[regs] - _ON_MM) & (lo[rows] <= self.hi[regs] + _ON_MM),
                    axis=1)
        rows, regs = rows[ok], regs[ok]
        # sorted, repeats dropped: np.unique hashes first (numpy >= 2.3), many times slower here
        key = np.sort(rows * len(self.lo) + regs)
        key = key[np.diff(key, prepend=-1) != 0]   # keys are >= 0
        return key // len(self.lo), key % len(self.lo)

    def _grid_pairs(self, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(query, region) pairs from the cells each query box covers (repeats included)."""
        if len(self.cell_regions) == 0:
            return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
        glo, ghi = self.glo, self.glo + self.shape * self.cell_mm
        qlo, qhi = lo - _CELL_MARGIN_MM, hi + _CELL_MARGIN_MM
        near = np.flatnonzero(np.all((qhi >= glo) & (qlo <= ghi), axis=1))
        if not len(near):
            return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
        c0, c1 = self._cells(qlo[near], qhi[near])
        q, cell = self._expand(c0, c1)
        start = self.cell_start[cell]
        counts = self.cell_start[cell + 1] - start
        rows = np.repeat(near[q], counts)
        k = np.arange(int(counts.sum())) - np.repeat(np.cumsum(counts) - counts, counts)
        return rows, self.cell_regions[np.repeat(start, counts) + k]


def _cell_size_mm(ext: np.ndarray, span: np.ndarray, n_regions: int) -> np.ndarray:
    """Cells about as large as the typical region (median extent), fewer than a few per region."""
    typical = np.median(ext, axis=0)
    cell = np.maximum(typical, span / _MAX_CELLS_PER_AXIS)
    cell = np.where(cell > 0, cell, 1.0)
    n_cells = np.prod(np.floor(span / cell) + 1)
    limit = max(64.0, _CELLS_PER_REGION * n_regions)
    if n_cells > limit:
        cell = cell * (n_cells / limit) ** (1.0 / 3.0)
    return cell
