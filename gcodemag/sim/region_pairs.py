"""Which regions of a pole map can matter to which bead, for the check's own placement
(:mod:`.targets`): (bead, region) pairs from the beads' boxes, through a grid over the regions' XY
extent when there are many."""

from __future__ import annotations

import math

import numpy as np

__all__ = ["RegionPairs", "REACH_MM"]

#: A bead's box is grown by this to list the regions that may hold any of its points: more than any
#: shape's closed set reaches past its bounds (_ON_MM, and rounding for curved shapes).
REACH_MM = 1e-5


class RegionPairs:
    """The bounded regions' boxes (``bounded``: their indices in the map; ``lo``, ``hi``: (n, 3) mm),
    and :meth:`pairs` of beads and the regions that may matter to them."""

    def __init__(self, bounded: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> None:
        self.bounded = bounded
        self.lo, self.hi = lo, hi
        self.lo_cols = [lo[:, k].copy() for k in range(3)]
        self.hi_cols = [hi[:, k].copy() for k in range(3)]
        self._grid()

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
        # padded with nb, a region that meets nothing (its box is empty: lo +inf, hi -inf), so the
        # padding fails the bounds test by itself
        table = np.full((g * g, width), nb, dtype=np.int64)
        for c, v in enumerate(lists):
            table[c, :len(v)] = v
        # each cell's regions' bounds, per axis, so a bead's cell gathers whole rows
        lo = [np.append(col, np.inf)[table] for col in self.lo_cols]
        hi = [np.append(col, -np.inf)[table] for col in self.hi_cols]
        self.grid = (g, glo, ghi, cell, table, lo, hi)

    def pairs(self, blo: np.ndarray, bhi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(bead, region) pairs, sorted by bead, of every bounded region whose bounds meet the bead's
        box grown by ``REACH_MM`` (a pair may repeat, or name a region that holds none of the bead:
        that costs time, never correctness). Unbounded regions meet every bead and are not listed.

        A region whose bounds miss the grown box holds none of the bead (its closed set reaches less
        than REACH_MM past its bounds): its membership is constant (false) along it, so it cannot
        change the domain there. The bounds alone would not do: a bead lying in a face's
        on-boundary band, just outside the nominal face, is held by the region."""
        if not len(self.bounded):
            z = np.zeros(0, dtype=np.int64)
            return z, z
        plo, phi = blo - REACH_MM, bhi + REACH_MM
        if self.grid is None:
            hit = np.all((phi[:, None, :] >= self.lo[None]) & (plo[:, None, :] <= self.hi[None]), axis=2)
            b, j = np.nonzero(hit)
        else:
            b, j = self._grid_pairs(plo, phi)
        return b, self.bounded[j]

    def _grid_pairs(self, blo, bhi):
        g, glo, ghi, cell, table, cell_lo, cell_hi = self.grid
        # (column by column: numpy reduces short trailing axes slowly, and this runs on every bead)
        c0 = np.clip(np.floor((blo[:, :2] - glo) / cell).astype(np.int64), 0, g - 1)
        c1 = np.clip(np.floor((bhi[:, :2] - glo) / cell).astype(np.int64), 0, g - 1)
        meets_grid = (bhi[:, 0] >= glo[0]) & (blo[:, 0] <= ghi[0]) & (bhi[:, 1] >= glo[1]) & \
            (blo[:, 1] <= ghi[1])
        every = bool(meets_grid.all())      # (then no gathers of the beads' boxes below)
        if every:
            beads, a0, a1 = np.arange(len(blo)), c0, c1
        else:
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
            every = False
        ok = None
        for k in range(3):
            b_lo = blo[:, k] if every else blo[cell_bead, k]
            b_hi = bhi[:, k] if every else bhi[cell_bead, k]
            hit = (b_hi[:, None] >= cell_lo[k][cells]) & (b_lo[:, None] <= cell_hi[k][cells])
            ok = hit if ok is None else ok & hit
        r, c = np.nonzero(ok)                # row-major: in bead order
        return cell_bead[r], table[cells[r], c]
