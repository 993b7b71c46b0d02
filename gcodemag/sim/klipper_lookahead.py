"""Klipper's look-ahead, move by move as klippy/toolhead.py does it (Klipper commit 84104bbb,
2026-08): ``LookAheadQueue.flush`` with the ``minimum_cruise_ratio`` pass, flushed lazily when the
queued moves add up to the flush time, and completely where the firmware drains (G4, M400, G28).

Why not :class:`.planner.StreamPlanner`: Klipper's queue is bounded by time, not by a block count,
and ``minimum_cruise_ratio`` caps each move's cruise speed at the peak of a second, gentler
profile (acceleration ``max_accel * (1 - minimum_cruise_ratio)``), which is not a min-plus pass.

Units: ``_mm`` distance, ``_mm_s`` speed, ``_v2`` squared speed (mm^2/s^2), ``_s`` time.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["KlipperLookahead"]

LOOKAHEAD_FLUSH_TIME_S = 0.150   # toolhead.py LOOKAHEAD_FLUSH_TIME
BUFFER_TIME_HIGH_S = 1.0         # toolhead.py BUFFER_TIME_HIGH: the flush time after a full flush


class _Move:
    __slots__ = ("k", "length", "accel", "delta_v2", "mcr_delta_v2", "max_cruise_v2", "junction_v2",
                 "max_start_v2", "max_mcr_start_v2")

    def __init__(self, k, length, accel, mcr_accel, v_nom, junction):
        self.k = k
        self.length = length
        self.accel = accel
        self.delta_v2 = 2.0 * length * accel
        self.mcr_delta_v2 = 2.0 * length * mcr_accel
        self.max_cruise_v2 = v_nom * v_nom
        self.junction_v2 = junction * junction
        self.max_start_v2 = 0.0
        self.max_mcr_start_v2 = 0.0


class KlipperLookahead:
    """Same interface as :class:`.planner.StreamPlanner`: :meth:`feed` the blocks' statics with their
    ``drain_before`` flags, get back ``(v_in, v_out, v_nom, dur_s)`` of the blocks whose plan is final
    (``v_nom`` the cruise speed Klipper reaches), then :meth:`finish`."""

    def __init__(self):
        self._queue: list[_Move] = []
        self._flush_s = BUFFER_TIME_HIGH_S
        self._res: list = []        # per fed block, (v_in, v_out, v_cruise, dur) or None while queued
        self._fixed: list[float] = []
        self._first = 0             # global index of self._res[0]
        self._n = 0

    @property
    def pending(self) -> int:
        return len(self._res)

    def feed(self, st: np.ndarray, drain_before: np.ndarray, slowdown_s=None):
        L = st["length_mm"].tolist()
        a = st["accel_mm_s2"].tolist()
        am = st["mcr_accel_mm_s2"].tolist()
        vn = st["v_nom_mm_s"].tolist()
        jn = st["junction_mm_s"].tolist()
        fx = st["fixed_s"].tolist()
        tm = st["min_time_s"].tolist()
        drain = np.asarray(drain_before, dtype=bool).tolist()
        res, fixed = self._res, self._fixed
        for i in range(len(L)):
            if drain[i] or fx[i] > 0:
                self._flush(lazy=False)
                self._flush_s = BUFFER_TIME_HIGH_S
            k = self._n
            self._n += 1
            fixed.append(fx[i])
            if L[i] <= 0:
                res.append((0.0, 0.0, 0.0, fx[i]))   # Klipper drops a move of no length
                continue
            res.append(None)
            m = _Move(k, L[i], a[i], am[i], vn[i], jn[i])
            q = self._queue
            q.append(m)
            if len(q) == 1:
                continue
            p = q[-2]
            # Move.calc_junction: the junction limit (block statics) and the forward term.
            m.max_start_v2 = min(m.junction_v2, p.max_start_v2 + p.delta_v2)
            m.max_mcr_start_v2 = min(m.max_start_v2, p.max_mcr_start_v2 + p.mcr_delta_v2)
            self._flush_s -= tm[i]
            if self._flush_s <= 0.0:
                self._flush(lazy=True)
        return self._take()

    def finish(self):
        self._flush(lazy=False)
        return self._take()

    def _take(self):
        res = self._res
        c = 0
        while c < len(res) and res[c] is not None:
            c += 1
        if not c:
            z = np.zeros(0)
            return z, z, z, z
        out = np.array(res[:c], dtype=np.float64).reshape(c, 4)
        del res[:c]
        del self._fixed[:c]
        self._first += c
        return out[:, 0], out[:, 1], out[:, 2], out[:, 3]

    def _flush(self, lazy: bool) -> None:
        """toolhead.py LookAheadQueue.flush, line for line."""
        self._flush_s = LOOKAHEAD_FLUSH_TIME_S
        q = self._queue
        update_flush_count = lazy
        flush_count = len(q)
        info = [None] * flush_count
        next_start_v2 = next_mcr_start_v2 = peak_cruise_v2 = 0.0
        pending = 0
        for i in range(flush_count - 1, -1, -1):
            m = q[i]
            reachable_start_v2 = next_start_v2 + m.delta_v2
            start_v2 = min(m.max_start_v2, reachable_start_v2)
            cruise_v2 = None
            pending += 1
            reach_mcr_start_v2 = next_mcr_start_v2 + m.mcr_delta_v2
            mcr_start_v2 = min(m.max_mcr_start_v2, reach_mcr_start_v2)
            if mcr_start_v2 < reach_mcr_start_v2:
                # the move can accelerate: it sets (or shares) a peak of the smoothed profile
                if mcr_start_v2 + m.mcr_delta_v2 > next_mcr_start_v2 or pending > 1:
                    if update_flush_count and peak_cruise_v2:
                        flush_count = i + pending
                        update_flush_count = False
                    peak_cruise_v2 = (mcr_start_v2 + reach_mcr_start_v2) * 0.5
                cruise_v2 = min((start_v2 + reachable_start_v2) * 0.5, m.max_cruise_v2, peak_cruise_v2)
                pending = 0
            info[i] = (start_v2, cruise_v2, next_start_v2)
            next_start_v2 = start_v2
            next_mcr_start_v2 = mcr_start_v2
        if update_flush_count or not flush_count:
            return
        prev_cruise_v2 = 0.0
        res, first = self._res, self._first
        for i in range(flush_count):
            start_v2, cruise_v2, nxt_v2 = info[i]
            if cruise_v2 is None:
                cruise_v2 = min(prev_cruise_v2, start_v2)
            m = q[i]
            res[m.k - first] = _timing(m, min(start_v2, cruise_v2), cruise_v2, min(nxt_v2, cruise_v2),
                                       self._fixed[m.k - first])
            prev_cruise_v2 = cruise_v2
        del q[:flush_count]


def _timing(m: _Move, start_v2: float, cruise_v2: float, end_v2: float, fixed_s: float):
    """Move.set_junction: accelerate, cruise, decelerate; time = distance / mean speed."""
    half_inv_accel = 0.5 / m.accel
    accel_d = (cruise_v2 - start_v2) * half_inv_accel
    decel_d = (cruise_v2 - end_v2) * half_inv_accel
    cruise_d = m.length - accel_d - decel_d
    sv, cv, ev = math.sqrt(start_v2), math.sqrt(cruise_v2), math.sqrt(end_v2)
    if cv <= 0.0:
        return (0.0, 0.0, 0.0, fixed_s)
    t = accel_d / ((sv + cv) * 0.5) + cruise_d / cv + decel_d / ((ev + cv) * 0.5)
    return (sv, ev, cv, t + fixed_s)
