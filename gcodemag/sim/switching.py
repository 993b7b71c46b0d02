"""The switching stage of the streaming core: coil requests whose moves are timed become applied
switches by the profile's ``sync`` model (:mod:`.sync` describes the models).

:class:`CoilSwitcher` keeps the applied switches for the whole file (17 bytes each) and the
statistics of their spacing; Klipper's minimum interval gating (a change waits until
``min_interval_s`` after the last one, a newer request replaces a waiting one) is a small state
machine here.
"""

from __future__ import annotations

import math

import numpy as np

from ..profiles import Profile
from .accumulate import Duties, GrowingArray, TopN
from .events import EventReader
from .timing import MoveTimer

__all__ = ["CoilSwitcher"]

_TOO_CLOSE_LISTED = 20


class CoilSwitcher:
    def __init__(self, profile: Profile, events: EventReader, timer: MoveTimer, *, keep: bool = False):
        self.events = events
        self.timer = timer
        self.keep = keep
        self.sync = profile.sync
        self.planner_blocks = timer.planner_blocks
        coil = profile["coil"]
        self.min_interval_s = float(coil["min_interval_s"])
        self.gate = self.sync == "inline" and self.min_interval_s > 0
        self.pin_cumulative = coil["pin_requests"] == "cumulative"
        self.last_duty_r = None
        self.switch_t_s = GrowingArray(np.float64)
        self.switch_pol = GrowingArray(np.int8)
        self.switch_duty_r = Duties()
        self.switch_line = GrowingArray(np.int32)
        self.n_toggles = 0
        self.n_changes = 0
        self.new_change_t_s: list[float] = []     # changes of state not yet taken by the placement
        self.last_change: tuple[float, int] | None = None   # (t, line) of the last applied change
        self.prev_applied_pol = 0
        self.gap_limit_s = float(profile["limits"]["min_toggle_interval_s"])
        self.gap_count = 0
        self.gap_min_s: float | None = None
        self.gap_worst = TopN()
        self.gate_pending: list | None = None    # [t_s, pol, duty, line, requested t_s]
        self.gate_last_t_s = -math.inf
        self.prev_request_t_s: float | None = None
        self.prev_request_line = 0
        self.too_close: list[tuple[int, int, float]] = []
        self.too_close_count = 0
        self.delayed: list[tuple[int, float]] = []
        self.n_delayed = 0
        self.dropped: list[int] = []
        self.n_dropped = 0

    def take_changes(self) -> list[float]:
        out, self.new_change_t_s = self.new_change_t_s, []
        return out

    def advance(self, final: bool) -> float:
        """Time the requests whose moves are timed; return the time before which the applied
        switches are final."""
        timer = self.timer
        n = timer.n_timed
        requests = self.events.requests
        ready = requests if final else [r for r in requests if r[0] <= n]
        if ready:
            self.events.requests = requests[len(ready):]
            r = np.asarray(ready, dtype=np.float64)
            k = r[:, 0].astype(np.int64)
            end_prev = np.where(k > 0, timer.end_s(k - 1), 0.0)
            t_req = end_prev + r[:, 1]
            if self.sync == "immediate":
                # Marlin's block ring keeps one slot empty (planner.h: moves_free() is
                # BLOCK_BUFFER_SIZE - 1 - movesplanned()), so at most planner_blocks - 1 moves are
                # queued when the parser reaches the command: k-(planner_blocks-1)..k-1, the one
                # before them (k - planner_blocks) has just ended.
                j = k - self.planner_blocks
                d = r[:, 2].astype(np.int64)
                full = j >= d
                t_full = timer.end_s(j)
                t_fill = np.where(d < n, timer.start_s(d), end_prev)
                t_fill = np.where(d >= k, t_req, t_fill)
                t_req = np.where(full, t_full, t_fill)
            self._apply(t_req, r[:, 3].astype(np.int8), r[:, 4], r[:, 5].astype(np.int64))
        if final:
            if self.gate_pending is not None:
                self._emit_pending()
            return math.inf
        if self.sync == "immediate":
            j = n - self.planner_blocks - 1    # a request not yet timed comes before move n + 1 or later
        else:
            j = n - 1
        low = float(timer.end_s([j])[0]) if j >= 0 and n else 0.0
        if self.gate_pending is not None:
            if self.gate_pending[0] <= low:
                self._emit_pending()
            else:
                low = min(low, self.gate_pending[0])
        return low

    def _close(self, line_a: int, line_b: int, dt: float) -> None:
        self.too_close_count += 1
        if self.keep or len(self.too_close) < _TOO_CLOSE_LISTED:
            self.too_close.append((line_a, line_b, dt))

    def _apply(self, t, pol, duty, line) -> None:
        if not self.gate:
            if self.prev_request_t_s is not None:
                tt = np.concatenate([[self.prev_request_t_s], t])
                ll = np.concatenate([[self.prev_request_line], line])
            else:
                tt, ll = t, line
            dt = np.diff(tt)
            for i in np.nonzero(dt < self.min_interval_s)[0].tolist():
                self._close(int(ll[i]), int(ll[i + 1]), float(dt[i]))
            self.prev_request_t_s, self.prev_request_line = float(t[-1]), int(line[-1])
            self._applied(t, pol, duty, line)
            return
        gap = self.min_interval_s
        for tq, p, d, ln in zip(t.tolist(), pol.tolist(), duty.tolist(), line.tolist()):
            if self.prev_request_t_s is not None and tq - self.prev_request_t_s < gap:
                self._close(self.prev_request_line, ln, tq - self.prev_request_t_s)
            self.prev_request_t_s, self.prev_request_line = tq, ln
            if self.pin_cumulative:
                # Klipper before 6ade82ed7 (output_pin.py, 2024-08-15): every change waits for
                # last + PIN_MIN_TIME, none is dropped; a request for the value in force is ignored.
                if p == self.prev_applied_pol and (p == 0 or d == self.last_duty_r):
                    continue
                t_s = max(tq, self.gate_last_t_s + gap)
                self._applied(np.array([t_s]), np.array([p], np.int8), np.array([d]), np.array([ln]))
                self.last_duty_r = d
                if t_s > tq:
                    self.n_delayed += 1
                    if self.keep:
                        self.delayed.append((ln, t_s - tq))
                self.gate_last_t_s = t_s
                continue
            pend = self.gate_pending
            if pend is not None and pend[0] <= tq:
                self._emit_pending()
                pend = None
            if pend is not None:
                self.n_dropped += 1
                if self.keep:
                    self.dropped.append(pend[3])
                pend[1], pend[2], pend[3], pend[4] = p, d, ln, tq
                continue
            t_s = max(tq, self.gate_last_t_s + gap)
            if t_s <= tq:
                self._applied(np.array([tq]), np.array([p], np.int8), np.array([d]), np.array([ln]))
                self.gate_last_t_s = tq
            else:
                self.gate_pending = [t_s, p, d, ln, tq]

    def _emit_pending(self) -> None:
        p = self.gate_pending
        self.gate_pending = None
        self._applied(np.array([p[0]]), np.array([p[1]], np.int8), np.array([p[2]]), np.array([p[3]]))
        if p[0] > p[4]:
            self.n_delayed += 1
            if self.keep:
                self.delayed.append((p[3], p[0] - p[4]))
        self.gate_last_t_s = p[0]

    def _applied(self, t, pol, duty, line) -> None:
        if not len(t):
            return
        self.switch_t_s.extend(t)
        self.switch_pol.extend(pol)
        self.switch_duty_r.extend(duty)
        self.switch_line.extend(line)
        pol = np.asarray(pol, dtype=np.int8)
        prevp = np.concatenate([[self.prev_applied_pol], pol[:-1]])
        ch = np.nonzero(pol != prevp)[0]
        self.prev_applied_pol = int(pol[-1])
        if len(ch):
            self.n_toggles += len(ch)
            t_ch = np.asarray(t, dtype=np.float64)[ch]
            l_ch = np.asarray(line, dtype=np.int64)[ch]
            if self.last_change is not None:
                t_all = np.concatenate([[self.last_change[0]], t_ch])
                l_all = np.concatenate([[self.last_change[1]], l_ch])
            else:
                t_all, l_all = t_ch, l_ch
            gaps = np.diff(t_all)
            if len(gaps):
                g = float(gaps.min())
                self.gap_min_s = g if self.gap_min_s is None else min(self.gap_min_s, g)
                if self.gap_limit_s > 0:
                    ci = np.nonzero(gaps < self.gap_limit_s)[0]
                    self.gap_count += len(ci)
                    self.gap_worst.add(gaps[ci], lambda i: {
                        "line_a": int(l_all[ci[i]]), "line_b": int(l_all[ci[i] + 1]),
                        "dt_s": float(gaps[ci[i]])})
            self.last_change = (float(t_ch[-1]), int(l_ch[-1]))
            tc = t_ch.tolist()
            self.new_change_t_s.extend(tc)
            self.n_changes += len(tc)
