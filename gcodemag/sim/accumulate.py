"""Accumulators of the streaming core: bounded or compact state kept for the whole file.

:class:`GrowingArray` holds a column of C numbers that grows (the applied switches); :class:`Duties`
the duty of every switch as a one-byte code; :class:`ValueCounts` a multiset of floats for an exact
median; :class:`TopN` the worst few cases of a kind.
"""

from __future__ import annotations

from array import array

import numpy as np

__all__ = ["GrowingArray", "Duties", "ValueCounts", "TopN", "WORST_LISTED"]

#: How many worst cases of each kind a report lists.
WORST_LISTED = 10


class GrowingArray:
    """A growable 1-d buffer of C numbers (``array.array``: about 1/8 spare room, not 2x);
    ``view`` is a numpy view without a copy (drop it before the next ``extend``)."""

    _CODES = {np.dtype(np.float64): "d", np.dtype(np.int8): "b", np.dtype(np.bool_): "B",
              np.dtype(np.int32): "i", np.dtype(np.uint8): "B"}

    def __init__(self, dtype):
        self.dtype = np.dtype(dtype)
        self.a = array(self._CODES[self.dtype])

    def extend(self, v) -> None:
        self.a.frombytes(np.ascontiguousarray(v, dtype=self.dtype).tobytes())

    @property
    def n(self) -> int:
        return len(self.a)

    @property
    def view(self) -> np.ndarray:
        return np.frombuffer(self.a, dtype=self.dtype) if len(self.a) else np.zeros(0, self.dtype)

    def copy(self) -> np.ndarray:
        return self.view.copy()


class Duties:
    """Duty of every applied switch: a one-byte code into the few distinct values (or doubles once
    there are more than 255 of them)."""

    def __init__(self):
        self.table: dict[float, int] = {}
        self.values: list[float] = []
        self.codes = GrowingArray(np.uint8)
        self.raw: GrowingArray | None = None

    def extend(self, d) -> None:
        d = np.asarray(d, dtype=np.float64)
        if self.raw is not None:
            self.raw.extend(d)
            return
        for v in np.unique(d).tolist():
            if v not in self.table:
                self.table[v] = len(self.values)
                self.values.append(v)
        if len(self.values) > 255:
            self.raw = GrowingArray(np.float64)
            self.raw.extend(self.block(0, self.codes.n))
            self.raw.extend(d)
            self.codes = GrowingArray(np.uint8)
            return
        lut_keys = np.array(self.values)
        order = np.argsort(lut_keys)
        codes = order[np.searchsorted(lut_keys[order], d)].astype(np.uint8)
        self.codes.extend(codes)

    def block(self, a: int, b: int) -> np.ndarray:
        if self.raw is not None:
            return self.raw.view[a:b].copy()
        return np.array(self.values, dtype=np.float64)[self.codes.view[a:b]] if b > a else np.zeros(0)


class ValueCounts:
    """A multiset of floats as (distinct value, count): the exact median of many values that take
    few distinct ones (the resolution of a domain depends on the feedrate at its start)."""

    def __init__(self):
        self.vals = np.zeros(0)
        self.counts = np.zeros(0, dtype=np.int64)
        self.buf: list[np.ndarray] = []
        self.n_buf = 0

    @property
    def n(self) -> int:
        return int(self.counts.sum()) + self.n_buf

    def add(self, v) -> None:
        v = np.asarray(v, dtype=np.float64)
        self.buf.append(v)
        self.n_buf += len(v)
        if self.n_buf > 65536:
            self._merge()

    def _merge(self) -> None:
        if not self.buf:
            return
        allv = np.concatenate([self.vals] + self.buf)
        allc = np.concatenate([self.counts, np.ones(self.n_buf, dtype=np.int64)])
        self.vals, inv = np.unique(allv, return_inverse=True)
        self.counts = np.bincount(inv.ravel(), weights=allc, minlength=len(self.vals)).astype(np.int64)
        self.buf, self.n_buf = [], 0

    def median(self) -> float:
        self._merge()
        cum = np.cumsum(self.counts)
        n = int(cum[-1])

        def nth(i):  # the i-th smallest (0-based)
            return float(self.vals[int(np.searchsorted(cum, i + 1))])

        if n % 2:
            return nth(n // 2)
        return (nth(n // 2 - 1) + nth(n // 2)) / 2.0


class TopN:
    """The N best rows by ``key`` (smallest first), ties by arrival order; rows are dicts."""

    def __init__(self, n: int = WORST_LISTED):
        self.n = n
        self.keys = np.zeros(0)
        self.seq = np.zeros(0, dtype=np.int64)
        self.rows: list = []
        self.count = 0

    def add(self, keys: np.ndarray, make_row) -> None:
        """keys (m,); make_row(i) builds the row of candidate i (only for the kept ones)."""
        m = len(keys)
        if not m:
            return
        keys = np.asarray(keys, dtype=np.float64)
        if m > self.n:
            cand = np.argsort(keys, kind="stable")[:self.n]
        else:
            cand = np.arange(m)
        new_keys = np.concatenate([self.keys, keys[cand]])
        new_seq = np.concatenate([self.seq, self.count + cand])
        new_rows = self.rows + [make_row(int(i)) for i in cand]
        order = np.lexsort((new_seq, new_keys))[:self.n]
        self.keys, self.seq = new_keys[order], new_seq[order]
        self.rows = [new_rows[i] for i in order.tolist()]
        self.count += m
