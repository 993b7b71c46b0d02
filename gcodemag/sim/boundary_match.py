"""Boundary matching along the bead: each intended change of target polarity is matched with the
nearest realised change to the same polarity inside its window (from the boundary before to the
boundary after), and the runs between two boundaries that are shorter than the coil can resolve
are counted as short domains."""

from __future__ import annotations

import numpy as np

from .accumulate import TopN, ValueCounts
from .rows import POL_NAME

__all__ = ["BoundaryMatcher"]


class BoundaryMatcher:
    def __init__(self, *, transition_mm: float, switch_time_s: float, gap_s: float):
        self.transition_mm = transition_mm
        self.switch_time_s = switch_time_s
        self.gap_s = gap_s                  # the firmware's minimum interval (inline sync), else 0
        self.target_prev: int | None = None
        self.realised_prev: int | None = None
        # intended boundaries not yet matched: (s_mm, polarity, k, line of k, line before k,
        # v_nom_mm_s of k, t0_s of k)
        self.pending: list[tuple] = []
        self.prev_boundary_mm = 0.0
        # realised changes that an open window may still choose: (s_mm, polarity, line)
        self.realised_changes = (np.zeros(0), np.zeros(0, np.int8), np.zeros(0, np.int64))
        self.count = self.landed = self.n_missing = 0
        self.max_mm = 0.0
        self.sum_mm = 0.0
        self.worst = TopN()
        self.short_count = 0
        self.short_worst = TopN()
        self.resolution_mm = ValueCounts()    # resolution of every inner run (for the median)

    def add(self, tgt, rl, rows, prev_line, a) -> None:
        """The target and realised sequences (s, polarity, row) of newly placed rows."""
        ts_, tp_, tk_ = tgt
        prev = self.target_prev
        pp = np.concatenate([[tp_[0] if prev is None else prev], tp_[:-1]])
        b = np.nonzero(tp_ != pp)[0]
        self.target_prev = int(tp_[-1])
        if len(b):
            kk = tk_[b]
            self.pending.extend(zip(ts_[b].tolist(), tp_[b].tolist(), (kk + a).tolist(),
                                    rows["line"][kk].tolist(), prev_line[kk].tolist(),
                                    rows["v_nom_mm_s"][kk].astype(np.float64).tolist(),
                                    rows["t0_s"][kk].tolist()))
        rs_, rp_, rk_ = rl
        prev = self.realised_prev
        pp = np.concatenate([[rp_[0] if prev is None else prev], rp_[:-1]])
        rb = np.nonzero(rp_ != pp)[0]
        self.realised_prev = int(rp_[-1])
        if len(rb):
            s, p, ln = self.realised_changes
            self.realised_changes = (np.concatenate([s, rs_[rb]]),
                                     np.concatenate([p, rp_[rb].astype(np.int8)]),
                                     np.concatenate([ln, rows["line"][rk_[rb]]]))

    def resolve(self, final: bool, s_done: float) -> None:
        """Match the intended boundaries whose window is closed (the bead is placed up to
        ``s_done``) with the realised changes."""
        bnd = self.pending
        if not bnd:
            return
        # Boundary i needs boundary i + 1 (the end of its window) and every realised change up to it.
        nb = len(bnd)
        bs = np.fromiter((x[0] for x in bnd), dtype=np.float64, count=nb)
        if final:
            cnt = nb
            hi = np.append(bs[1:], s_done)
        else:
            ok = bs[1:] + 1e-9 < s_done
            cnt = int(np.argmin(ok)) if not ok.all() else len(ok)
            if not cnt:
                return
            hi = bs[1:cnt + 1]
        sb = bs[:cnt]
        lo = np.concatenate([[self.prev_boundary_mm], bs[:cnt - 1]])
        bp = np.fromiter((x[1] for x in bnd[:cnt]), dtype=np.int8, count=cnt)
        rs, rp, rl = self.realised_changes
        dist = np.full(cnt, np.inf)
        land = np.full(cnt, -1, dtype=np.int64)
        for p in (0, 1, 2):
            sel_b = np.nonzero(bp == p)[0]
            sel_r = np.nonzero(rp == p)[0]
            if not len(sel_b) or not len(sel_r):
                continue
            r_s = rs[sel_r]
            s_b = sb[sel_b]
            pos = np.searchsorted(r_s, s_b)
            best = np.full(len(s_b), np.inf)
            best_j = np.full(len(s_b), -1, dtype=np.int64)
            for cand in (pos - 1, pos):
                okc = (cand >= 0) & (cand < len(r_s))
                cc = np.clip(cand, 0, len(r_s) - 1)
                d = np.abs(r_s[cc] - s_b)
                ins = okc & (r_s[cc] >= lo[sel_b] - 1e-9) & (r_s[cc] <= hi[sel_b] + 1e-9)
                better = ins & (d < best)
                best = np.where(better, d, best)
                best_j = np.where(better, cc, best_j)
            dist[sel_b] = best
            land[sel_b] = np.where(best_j >= 0, rl[sel_r][np.maximum(best_j, 0)], -1)
        landed = np.isfinite(dist)
        self.count += cnt
        self.landed += int(landed.sum())
        self.n_missing += int((~landed).sum())
        if landed.any():
            self.max_mm = max(self.max_mm, float(dist[landed].max()))
            self.sum_mm += float(dist[landed].sum())
        recs = bnd[:cnt]
        self.worst.add(-np.where(landed, dist, np.inf), lambda i: {
            "line": int(recs[i][3]), "to": POL_NAME[recs[i][1]],
            "lands_line": int(land[i]) if land[i] >= 0 else None,
            "distance_mm": float(dist[i]) if np.isfinite(dist[i]) else None,
            "_landed": bool(landed[i]), "_d": float(dist[i])})
        self._short_runs(bs, cnt, nb)
        self.prev_boundary_mm = float(bs[cnt - 1])
        del bnd[:cnt]
        # Realised changes left of every open window can no longer be chosen.
        keep = rs >= self.prev_boundary_mm - 1e-9
        if not keep.all():
            self.realised_changes = (rs[keep], rp[keep], rl[keep])

    def _short_runs(self, bs, cnt: int, nb: int) -> None:
        """Runs that start and end at a boundary: domains too short to resolve."""
        bnd = self.pending
        n_run = min(cnt, nb - 1)      # run i needs boundary i + 1
        if n_run <= 0:
            return
        gap_s = self.gap_s
        inner = bs[1:n_run + 1] - bs[:n_run]
        v = np.fromiter((x[5] for x in bnd[:n_run]), dtype=np.float64, count=n_run)
        res = self.transition_mm + v * (self.switch_time_s + gap_s)
        t_a = np.fromiter((x[6] for x in bnd[:n_run]), dtype=np.float64, count=n_run)
        t_b = np.fromiter((x[6] for x in bnd[1:n_run + 1]), dtype=np.float64, count=n_run)
        short = inner < res
        if gap_s > 0:
            short |= (t_b - t_a) < gap_s
        self.short_count += int(short.sum())
        self.resolution_mm.add(res)
        idx = np.nonzero(short)[0]
        runs = bnd[:n_run + 1]
        self.short_worst.add((inner - res)[idx], lambda i: {
            "first_line": int(runs[idx[i]][3]),
            "last_line": int(runs[idx[i] + 1][4]) if runs[idx[i] + 1][2] - 1 > runs[idx[i]][2]
            else (int(runs[idx[i] + 1][4]) if runs[idx[i] + 1][2] - 1 == runs[idx[i]][2]
                  else int(runs[idx[i]][3])),
            "polarity": POL_NAME[runs[idx[i]][1]], "length_mm": float(inner[idx[i]]),
            "resolution_mm": float(res[idx[i]]), "duration_s": float(t_b[idx[i]] - t_a[idx[i]])})
