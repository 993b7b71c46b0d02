"""The placement stage of the streaming core: the timed moves that no future switch can reach get
their realised polarity (pieces, where a switch falls inside a move), their misplaced length, and
their place along the bead; the boundary matching (:mod:`.boundary_match`), the per-domain tally
(:mod:`.domain_tally`) and the undefined stretches (:mod:`.undefined`) are fed from here.
"""

from __future__ import annotations

import math

import numpy as np

from ..gcode.moves import Kind
from .accumulate import TopN
from .boundary_match import BoundaryMatcher
from .domain_tally import DomainTally
from .placement import flatten, sequence
from .trapezoid import distance_at
from .rows import EMPTY_ROWS, POL_NAME
from .switching import CoilSwitcher
from .undefined import UndefinedTally

__all__ = ["MovePlacer", "Totals"]

_TOL_S = 1e-9


class Totals:
    """Sums over the placed extrusions (E by polarity code: 0 off, 1 N, 2 S)."""

    def __init__(self):
        self.extruded_mm = 0.0
        self.extruded_e_mm = 0.0
        self.misplaced_mm = 0.0
        self.misplaced_e_mm = 0.0
        self.target_e_mm = [0.0, 0.0, 0.0]
        self.realised_e_mm = [0.0, 0.0, 0.0]


class MovePlacer:
    def __init__(self, pmap, pol_code, switcher: CoilSwitcher, *, switch_time_s: float,
                 transition_mm: float, gap_s: float, keep: bool = False):
        self.pmap = pmap
        self.pol_code = pol_code
        self.switcher = switcher
        self.keep = keep
        self.unplaced_rows = EMPTY_ROWS            # timed, not yet placed
        self.unplaced_splits: dict[int, list] = {}
        self.n_placed = 0
        self.switch_next = 0                       # first switch not yet given to a move
        self.bead_end_mm = 0.0
        self.last_line = 0                         # line of the last placed move
        self.totals = Totals()
        self.worst = TopN()
        self.undefined = UndefinedTally(switch_time_s, transition_mm)
        self.boundaries = BoundaryMatcher(transition_mm=transition_mm, switch_time_s=switch_time_s,
                                          gap_s=gap_s)
        self.domains = DomainTally(pmap, pol_code)
        self.kept_rows: list[np.ndarray] = []
        self.kept_splits: dict[int, list] = {}

    def add_timed(self, rows: np.ndarray) -> None:
        if len(rows):
            self.unplaced_rows = (np.concatenate([self.unplaced_rows, rows]) if len(self.unplaced_rows)
                                  else rows)

    def advance(self, low: float, final: bool) -> None:
        """Place the moves that start before ``low`` (every applied switch before it is final)."""
        self.undefined.add_changes(self.switcher.take_changes())
        q = self.unplaced_rows
        if not len(q):
            return
        if final:
            c, t_bound = len(q), math.inf
        else:
            c = int(np.searchsorted(q["t0_s"], low - 1e-6, side="left")) - 1
            if c <= 0:
                return
            t_bound = float(q["t0_s"][c])
        rows, self.unplaced_rows = q[:c], q[c:]
        a = self.n_placed
        splits = {}
        if self.unplaced_splits:
            for k in [k for k in self.unplaced_splits if k < a + c]:
                splits[k - a] = self.unplaced_splits.pop(k)
        self._place(rows, splits, a, t_bound, final)
        self.n_placed = a + c
        if self.keep:
            self.kept_rows.append(rows)
            self.kept_splits.update({a + k: v for k, v in splits.items()})

    def finish(self) -> None:
        self.undefined.pair(self.bead_end_mm)
        self.domains.finish()

    def _switches_inside(self, t0, t1, t_bound: float, final: bool):
        """Switches strictly inside a move, among those not given to earlier moves."""
        TS = self.switcher.switch_t_s.view
        POL = self.switcher.switch_pol.view
        hi = len(TS) if final else int(np.searchsorted(TS, t_bound, side="left"))
        inside: dict[int, list[tuple[float, int]]] = {}
        if hi > self.switch_next:
            ts = TS[self.switch_next:hi]
            m = np.searchsorted(t0, ts, side="right") - 1
            mm = np.maximum(m, 0)
            ok = (m >= 0) & (ts > t0[mm] + _TOL_S) & (ts < t1[mm] - _TOL_S)
            for jj in np.nonzero(ok)[0].tolist():
                inside.setdefault(int(m[jj]), []).append((float(ts[jj]), int(POL[self.switch_next + jj])))
            self.switch_next = hi
        return inside

    def _place(self, rows, splits, a, t_bound, final) -> None:
        n = len(rows)
        t0 = rows["t0_s"]
        t1 = rows["t1_s"]
        TS = self.switcher.switch_t_s.view
        POL = self.switcher.switch_pol.view
        j = np.searchsorted(TS, t0 + _TOL_S, side="right") - 1
        real = np.where(j >= 0, POL[np.maximum(j, 0)] if len(TS) else 0, 0).astype(np.int8)
        rows["realised"] = real
        inside = self._switches_inside(t0, t1, t_bound, final)
        is_ext = rows["kind"] == Kind.EXTRUDE
        L = rows["length_mm"]
        e = rows["e_mm"]
        target = rows["target"]
        have_map = self.pmap is not None
        pol_code = self.pol_code
        mis = np.where(is_ext & (target >= 0) & (real != target), L, 0.0)
        tgt_flat = flatten(splits, pol_code) if (splits and have_map) else None
        if tgt_flat is not None:
            fk, fa, fb, fp = tgt_flat
            plain = ~np.isin(fk, np.fromiter(inside.keys(), dtype=np.int64, count=len(inside)))
            wrong = np.where(plain & (fp != real[fk]), fb - fa, 0.0)
            sums = np.bincount(fk, weights=wrong, minlength=n)
            moves_plain = np.unique(fk[plain])
            mis[moves_plain] = np.where(is_ext[moves_plain], sums[moves_plain] * L[moves_plain], 0.0)
        pieces_r: dict[int, list[tuple[float, float, int]]] = {}
        for k in sorted(inside):
            row = rows[k]
            if k in splits and have_map:
                tp = [(p0, p1, int(pol_code[d])) for p0, p1, d in splits[k]]
            else:
                tp = [(0.0, 1.0, int(target[k]))]
            rp = []
            u, cur = 0.0, int(real[k])
            for t_sw, p in inside[k]:
                dist = distance_at(t_sw - row["t0_s"], float(row["length_mm"]), float(row["accel_mm_s2"]),
                                   float(row["v_in_mm_s"]), float(row["v_out_mm_s"]),
                                   float(row["v_nom_mm_s"]))
                v = min(max(dist / max(float(row["length_mm"]), 1e-12), u), 1.0)
                if v > u:
                    rp.append((u, v, cur))
                u, cur = v, p
            rp.append((u, 1.0, cur))
            pieces_r[k] = rp
            best = max(rp, key=lambda q: q[1] - q[0])
            rows["realised"][k] = best[2]
            if is_ext[k] and have_map:
                wrong_u = 0.0
                for pa, pb, p in tp:
                    for c, d, q in rp:
                        lo, hi2 = max(pa, c), min(pb, d)
                        if hi2 > lo and p != q:
                            wrong_u += hi2 - lo
                mis[k] = wrong_u * float(row["length_mm"])
        rows["mismatch_mm"] = mis
        real = rows["realised"]
        acc = self.totals
        ext = np.nonzero(is_ext)[0]
        e_ext = e[ext]
        acc.extruded_mm += float(L[ext].sum())
        acc.extruded_e_mm += float(e_ext.sum())
        with np.errstate(divide="ignore", invalid="ignore"):
            wrong_frac = np.where(L[ext] > 0, mis[ext] / L[ext], 0.0)
        acc.misplaced_e_mm += float((e_ext * wrong_frac).sum())
        acc.misplaced_mm += float(mis.sum())
        if have_map:
            for code in range(3):
                acc.target_e_mm[code] += float(e_ext[target[ext] == code].sum())
        for code in range(3):
            acc.realised_e_mm[code] += float(e_ext[real[ext] == code].sum())
        # A move a switch cuts counts by piece, not all to its longest piece's polarity.
        for k, rp in pieces_r.items():
            if is_ext[k]:
                e_k = float(e[k])
                acc.realised_e_mm[int(real[k])] -= e_k
                for u, v, p in rp:
                    acc.realised_e_mm[p] += e_k * (v - u)
        lines = rows["line"]
        pos = np.nonzero(mis > 0)[0]
        self.worst.add(-mis[pos], lambda i: {
            "line": int(lines[pos[i]]),
            "target": POL_NAME[target[pos[i]]] if target[pos[i]] >= 0 else None,
            "realised": POL_NAME[real[pos[i]]], "mismatch_mm": float(mis[pos[i]])})
        # -- positions along the bead
        step = np.where(is_ext, L, 0.0)
        s_start = self.bead_end_mm + np.concatenate([[0.0], np.cumsum(step)])[:-1]
        s_after = float(s_start[-1] + step[-1])
        self.undefined.place(rows, s_start, is_ext, t_bound, final)
        if have_map and len(ext):
            prev_line = np.concatenate([[self.last_line], lines[:-1]])
            tgt = sequence(ext, s_start, L, target, tgt_flat)
            rl = sequence(ext, s_start, L, real, flatten(pieces_r, None) if pieces_r else None)
            self.boundaries.add(tgt, rl, rows, prev_line, a)
            dom = sequence(ext, s_start, L, rows["domain"], flatten(splits, None) if splits else None)
            self.domains.add(dom, rl, s_after, lines)
        self.bead_end_mm = s_after
        self.last_line = int(lines[-1])
        if have_map:
            self.boundaries.resolve(final, self.bead_end_mm)
