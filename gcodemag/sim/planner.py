"""The look-ahead the way Marlin's planner does it: reverse and forward passes over the blocks.

Units: ``_mm`` distance, ``_mm_s`` speed, ``_mm_s2`` acceleration, ``_s`` time, ``_r`` a ratio.

The planner works in two stages, both vectorised with numpy:

1. :func:`.block_statics.block_statics` (per chunk of moves): length, nominal speed, acceleration,
   safe speed and junction limit of each block, under the limits of :mod:`.motion_limits`.
2. :class:`StreamPlanner` (chunk by chunk; :func:`plan` for one array): Marlin's reverse and forward passes, bounded by the planner
   buffer (a block must be able to stop by the end of the last block in the buffer) and cut at the
   points where the firmware drains the buffer (M400, G4, stop-synchronised coil commands, G28).
   Both passes are min-plus recurrences on squared speeds,
   ``w[i] = min(c[i], w[i+1] + 2 a[i] L[i])``, which a prefix sum turns into a cumulative minimum.
   Then each block's trapezoid (:mod:`.trapezoid`) gives its duration.

What is left out: stepper quantisation, S-curve, input shaping, linear advance, the acceleration and
jerk of the E axis on combined moves beyond the per-axis limits Marlin applies.
"""

from __future__ import annotations

import math

import numpy as np

from .block_statics import STATIC_DTYPE
from .trapezoid import trapezoid_times

__all__ = ["plan", "StreamPlanner", "make_planner", "MIN_PLANNER_SPEED_MM_S"]

_TINY = 1e-9
MIN_PLANNER_SPEED_MM_S = 0.05  # Marlin's MINIMUM_PLANNER_SPEED


def _seg_cummin(values: np.ndarray, seg: np.ndarray, reverse: bool) -> np.ndarray:
    """Cumulative minimum restarted at each segment (``seg`` non-decreasing ids).

    An offset per segment keeps the segments apart in one ``np.minimum.accumulate``; where the offsets
    would cost precision the work is done in groups of segments.
    """
    n = len(values)
    if n == 0:
        return values.copy()
    finite = values[np.isfinite(values)]
    span = (float(finite.max() - finite.min()) if len(finite) else 0.0) * 2.0 + 1.0
    group = max(1, int(1e12 / span))  # offsets up to ~1e12 keep ~1e-4 absolute precision
    out = np.empty(n)
    starts = np.searchsorted(seg, np.arange(seg[0], seg[-1] + 1, group))
    ends = list(starts[1:]) + [n]
    for a, b in zip(starts.tolist(), ends):
        v = values[a:b]
        s = (seg[a:b] - seg[a]).astype(np.float64)
        if reverse:
            off = s * span
            out[a:b] = np.minimum.accumulate((v + off)[::-1])[::-1] - off
        else:
            off = (s[-1] - s) * span
            out[a:b] = np.minimum.accumulate(v + off) - off
    return out


def plan(st: np.ndarray, drain_before: np.ndarray, blocks: int, slowdown_s: float = 0.0
         ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Look-ahead over a whole array of blocks (:class:`StreamPlanner` fed once).

    Parameters
    ----------
    st : (n,) STATIC_DTYPE
    drain_before : (n,) bool, True where the firmware empties the planner before the move
        (the block before slows to a stop, this one starts from its safe speed)
    blocks : planner buffer length (look-ahead horizon)
    slowdown_s : Marlin's MIN_SEGMENT_TIME; applied to the blocks queued while the buffer refills
        after a drain (2 .. blocks/2 - 1 blocks in the queue), where Marlin's SLOWDOWN acts

    Returns
    -------
    v_in, v_out, v_nom : (n,) float, entry, exit and (possibly slowed) nominal speeds, mm/s
    """
    sp = StreamPlanner(blocks, slowdown_s)
    a = sp.feed(st, np.asarray(drain_before, dtype=bool))
    b = sp.finish()
    return tuple(np.concatenate([x, y]) for x, y in zip(a[:3], b[:3]))  # type: ignore[return-value]



class StreamPlanner:
    """:func:`plan` chunk by chunk, with bounded state: the same look-ahead, exact.

    Feed the blocks' statics in file order with their ``drain_before`` flags; each :meth:`feed` returns
    the blocks whose speeds are final, :meth:`finish` the rest. A block is final once everything that
    can still change it is known: its segment (the blocks up to the next drain or zero-length block)
    is closed, or its reverse-pass value is at most what any later block could give. Later blocks ``j``
    contribute ``J[j] + P[j] >= P[j]`` (P the running sum of ``2 a L``), so the blocks whose reverse
    minimum is already below ``P`` at the first block without a final horizon cannot change; in
    practice a block is final about ``planner_blocks`` blocks later. The forward pass carries one value
    (the entry speed the previous block allows) and the slow-down its position in the segment.

    Returns from :meth:`feed` / :meth:`finish`: ``(v_in, v_out, v_nom, dur_s)`` of the newly final blocks
    (``dur_s`` the trapezoid time plus the block's fixed time).
    """

    def __init__(self, blocks: int, slowdown_s: float = 0.0):
        self.blocks = int(blocks)
        self.slowdown_s = float(slowdown_s)
        self._st = np.zeros(0, dtype=STATIC_DTYPE)
        self._drain = np.zeros(0, dtype=bool)
        self._slow = np.zeros(0)
        self._started = False       # a block was ever fed (the first one is a cut)
        self._prev_moving = True    # moving flag of the block before the pending ones
        self._carry = math.inf      # forward-pass cap on entry^2 of the first pending block
        self._pos0 = 0              # position of the first pending block in its segment

    @property
    def pending(self) -> int:
        return len(self._st)

    def feed(self, st: np.ndarray, drain_before: np.ndarray, slowdown_s=None):
        """``slowdown_s``: per-block MIN_SEGMENT_TIME (the limits in force), else the constructor's."""
        if len(st):
            sl = (np.full(len(st), self.slowdown_s) if slowdown_s is None
                  else np.broadcast_to(np.asarray(slowdown_s, dtype=np.float64), (len(st),)))
            self._st = np.concatenate([self._st, st]) if len(self._st) else st
            self._drain = (np.concatenate([self._drain, drain_before]) if len(self._drain)
                           else np.asarray(drain_before, dtype=bool))
            self._slow = np.concatenate([self._slow, sl]) if len(self._slow) else np.array(sl)
        return self._run(final=False)

    def finish(self):
        return self._run(final=True)

    def _run(self, final: bool):
        st = self._st
        n = len(st)
        if n == 0:
            return np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0)
        blocks = self.blocks
        L = st["length_mm"]
        a = st["accel_mm_s2"]
        v_nom = st["v_nom_mm_s"].copy()
        safe = st["safe_mm_s"].copy()
        moving = L > 0
        cut = self._drain.copy()
        cut[0] |= not self._prev_moving
        cut[1:] |= ~moving[:-1]
        cut |= ~moving
        if not self._started:
            cut[0] = True
        seg = np.cumsum(cut)               # 0: the segment continued from before (if cut[0] is False)
        seg_start = np.concatenate([[0], np.nonzero(cut)[0]]) if not cut[0] else np.nonzero(cut)[0]
        if cut[0]:
            seg = seg - 1
        idx = np.arange(n)
        pos = idx - seg_start[seg]
        if not cut[0]:
            pos = np.where(seg == 0, pos + self._pos0, pos)
        slow_s = self._slow
        if (slow_s > 0).any():
            slow = (pos > 1) & (pos < blocks // 2) & moving
            t_seg = np.where(moving, L / np.maximum(v_nom, _TINY), 0.0)
            need = slow & (t_seg < slow_s)
            if need.any():
                q = pos[need].astype(np.float64)
                t_new = t_seg[need] + 2.0 * (slow_s[need] - t_seg[need]) / q
                v_nom[need] = L[need] / t_new
                safe = np.minimum(safe, v_nom)
        junction = np.minimum(st["junction_mm_s"], v_nom)
        start_v = np.where(cut, safe, junction)
        J = start_v ** 2
        dd = 2.0 * a * L
        Pg = np.concatenate([[0.0], np.cumsum(dd)])
        P = Pg[:-1] - Pg[seg_start[seg]]
        n_seg = len(seg_start)
        open_start = int(seg_start[-1])
        # Last block of each segment; the last segment is open unless this is the end of the file.
        seg_last = np.append(seg_start[1:] - 1, n - 1)
        if final:
            valid_end = n
        else:
            valid_end = max(open_start, min(n - blocks + 1, n - 1))
        j_end = np.minimum(idx + blocks - 1, seg_last[seg])
        horizon = MIN_PLANNER_SPEED_MM_S ** 2 + (Pg[j_end + 1] - Pg[idx])
        J = np.minimum(J, horizon)
        last = np.zeros(n, dtype=bool)
        last[seg_last[:-1]] = True
        if final:
            last[n - 1] = True
        end_v2 = np.where(last, MIN_PLANNER_SPEED_MM_S ** 2, np.inf)
        Jp = np.where(last, np.minimum(J, end_v2 + dd), J)
        m = valid_end                      # blocks [0, m) have their final horizon
        X = Jp[:m] + P[:m]
        R = _seg_cummin(X, seg[:m], reverse=True) if m else X
        if final:
            f = n
        else:
            # Closed segments are final; in the open one, the blocks whose reverse minimum no later
            # block can lower (later blocks give at least P at the first block without a final horizon).
            f = open_start
            if m > open_start:
                bound = Pg[m] - Pg[open_start]
                over = np.nonzero(R[open_start:m] > bound)[0]
                f_rev = open_start + (int(over[0]) if len(over) else m - open_start)
                f = max(open_start, f_rev - 1)   # v_out needs the next block's entry speed
                if f_rev <= open_start:
                    f = open_start
        k = max(f, 0)
        kk = min(k + 1, m)  # one more block for the exit speed of block k - 1
        B = R[:kk] - 2.0 * P[:kk]
        if not cut[0] and kk:
            B[0] = min(B[0], self._carry)
        F = _seg_cummin(B, seg[:kk], reverse=False) if kk else B
        F = F + P[:kk]
        Fc = np.maximum(F, 0.0)
        v_in = np.sqrt(Fc[:k])
        exit2 = np.empty(k)
        if k:
            exit2[:-1] = Fc[1:k]
            exit2[-1] = Fc[k] if kk > k else 0.0
        exit2 = np.where(last[:k], np.minimum(Fc[:k] + dd[:k], end_v2[:k]), exit2)
        v_out = np.sqrt(np.maximum(exit2, 0.0))
        vn = v_nom[:k]
        v_in = np.minimum(v_in, vn)
        v_out = np.minimum(v_out, vn)
        dur = trapezoid_times(L[:k], a[:k], v_in, v_out, vn) + st["fixed_s"][:k]
        if k:
            self._started = True
            self._prev_moving = bool(moving[k - 1])
            if k < n and not cut[k]:
                self._carry = float(F[k - 1] + dd[k - 1])
                self._pos0 = int(pos[k])
            else:
                self._carry = math.inf
                self._pos0 = 0
            self._st = st[k:].copy()
            self._drain = self._drain[k:].copy()
            self._slow = self._slow[k:].copy()
        del n_seg
        return v_in, v_out, vn, dur


def make_planner(lim):
    """The look-ahead of the firmware ``lim`` belongs to: Klipper's own (time-bounded, with its
    minimum cruise ratio), else Marlin's buffer of ``planner_blocks``."""
    if lim.klipper:
        from .klipper_lookahead import KlipperLookahead
        return KlipperLookahead()
    return StreamPlanner(lim.planner_blocks, 0.0)
