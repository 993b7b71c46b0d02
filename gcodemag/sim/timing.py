"""The timing stage of the streaming core: the planner's speeds and durations become each move's
start and end times (with the dwells before it); the fan changes, layer starts and line-range
starts are timed here, as their moves are.

:class:`MoveTimer` keeps the start and end times of the last ``planner_blocks + 2`` timed moves
(:meth:`MoveTimer.end_s` and :meth:`MoveTimer.start_s` look them up): what the switching stage
needs to time a coil request from the move it comes before.
"""

from __future__ import annotations

import math

import numpy as np

from ..gcode.moves import Kind
from .planner import make_planner
from .accumulate import GrowingArray
from .events import EventReader, ReadChunk
from .rows import EMPTY_ROWS

__all__ = ["MoveTimer"]


class MoveTimer:
    def __init__(self, events: EventReader, planner_blocks: int, *, with_baseline: bool,
                 line_range: int | None = None):
        self.events = events
        self.planner_blocks = planner_blocks
        self.planner = make_planner(events.limits)
        # the stop-sync baseline: the same file planned without the coil's drains
        self.baseline_planner = make_planner(events.limits) if with_baseline else None
        self.baseline_time_s = 0.0
        self.untimed_rows = EMPTY_ROWS           # read, their look-ahead not yet final
        self.n_timed = 0
        self.timed_end_s = 0.0                   # end of the last timed move (with the dwells before it)
        self.recent_start_s = np.zeros(0)        # t0/t1 of the last timed moves
        self.recent_end_s = np.zeros(0)
        self.recent_first = 0                    # move index of recent_*[0]
        self.home_time_s = 0.0
        self.fan_t_s = GrowingArray(np.float64)
        self.fan_on = GrowingArray(np.bool_)
        # layers: [k, line, z of the first extrusion or None, z1 of move k, t0 of move k, event index]
        self.layers_commented: list[list] = []
        self.layers_fallback: list[list] = []
        self.fallback_top_z = -math.inf
        self.layer_next = 0                      # next layer event to time
        self.open_layers: list[list] = []        # layers awaiting their first extrusion
        self.line_range = line_range
        self.line_range_next = 1
        self.line_range_t0_s: list[float] = []

    def feed(self, chunk: ReadChunk) -> np.ndarray:
        """Plan a chunk's moves; return the rows that became timed."""
        self.home_time_s += float(chunk.statics["fixed_s"].sum())
        rows = chunk.rows
        self.untimed_rows = np.concatenate([self.untimed_rows, rows]) if len(self.untimed_rows) else rows
        out = self.planner.feed(chunk.statics, chunk.drain, chunk.min_segment_time_s)
        if self.baseline_planner is not None:
            self.baseline_time_s += float(self.baseline_planner.feed(
                chunk.statics, chunk.baseline_drain, chunk.min_segment_time_s)[3].sum())
        return self._timed(*out)

    def finish(self) -> np.ndarray:
        out = self.planner.finish()
        if self.baseline_planner is not None:
            self.baseline_time_s += float(self.baseline_planner.finish()[3].sum())
        rows = self._timed(*out)
        self.time_fan()
        return rows

    def _timed(self, v_in, v_out, v_nom, dur) -> np.ndarray:
        c = len(dur)
        if not c:
            return EMPTY_ROWS
        rows, self.untimed_rows = self.untimed_rows[:c], self.untimed_rows[c:]
        a = self.n_timed
        dwell = np.zeros(c)
        dwells = self.events.dwell_before_s
        if dwells:
            for k in [k for k in dwells if k < a + c]:
                dwell[k - a] += dwells.pop(k)
        t1 = self.timed_end_s + np.cumsum(dwell + dur)
        t0 = t1 - dur
        rows["t0_s"], rows["t1_s"] = t0, t1
        rows["v_in_mm_s"], rows["v_out_mm_s"], rows["v_nom_mm_s"] = v_in, v_out, v_nom
        self.timed_end_s = float(t1[-1])
        h = self.planner_blocks + 2
        self.recent_start_s = np.concatenate([self.recent_start_s, t0])[-(h + c):]
        self.recent_end_s = np.concatenate([self.recent_end_s, t1])[-(h + c):]
        self.recent_first = a + c - len(self.recent_start_s)
        self.n_timed = a + c
        self.time_fan()
        self._layers(rows, a)
        self._line_ranges(rows)
        return rows

    def _recent(self, which: np.ndarray, idx) -> np.ndarray:
        j = np.clip(np.asarray(idx, dtype=np.int64) - self.recent_first, 0, max(len(which) - 1, 0))
        return which[j] if len(which) else np.zeros(len(j))

    def end_s(self, idx) -> np.ndarray:
        """t1 of global move indices within the kept history."""
        return self._recent(self.recent_end_s, idx)

    def start_s(self, idx) -> np.ndarray:
        """t0 of global move indices within the kept history."""
        return self._recent(self.recent_start_s, idx)

    def time_fan(self) -> None:
        pending = self.events.fan_pending
        if not pending:
            return
        n = self.n_timed
        keep = []
        for k, off, on in pending:
            if k <= n:
                t = (float(self.end_s([k - 1])[0]) if k > 0 else 0.0) + off
                self.fan_t_s.extend([t])
                self.fan_on.extend([on])
            else:
                keep.append((k, off, on))
        self.events.fan_pending = keep

    def _layers(self, rows: np.ndarray, a: int) -> None:
        c = len(rows)
        kind = rows["kind"]
        ext_loc = np.nonzero(kind == Kind.EXTRUDE)[0]
        ext_glob = ext_loc + a
        # Slicer layer comments: each layer's start time and its first extrusion's z.
        ev = self.events.layer_events
        while self.layer_next < len(ev) and ev[self.layer_next][0] < a + c:
            k, line = ev[self.layer_next]
            rec = [k, line, None, float(rows["z1"][k - a]), float(rows["t0_s"][k - a]), self.layer_next]
            self.layer_next += 1
            self.layers_commented.append(rec)
            self.open_layers.append(rec)
        if self.open_layers:
            still = []
            for rec in self.open_layers:
                j = rec[5]
                nxt = ev[j + 1][0] if j + 1 < len(ev) else 1 << 62
                q = int(np.searchsorted(ext_glob, rec[0]))
                if q < len(ext_glob) and ext_glob[q] < nxt:
                    rec[2] = float(rows["z1"][ext_loc[q]])
                elif nxt >= a + c:
                    still.append(rec)     # its window goes on past this batch
            self.open_layers = still
        # No layer comments (Slic3r): a layer starts at each flat extrusion that is higher.
        flat = ext_loc[rows["z0"][ext_loc] == rows["z1"][ext_loc]]
        if flat.size:
            z = rows["z1"][flat]
            top = np.maximum.accumulate(np.concatenate([[self.fallback_top_z], z]))
            new = z > top[:-1] + 0.005
            if self.fallback_top_z == -math.inf:
                new[0] = True
            for j in np.nonzero(new)[0].tolist():
                r = flat[j]
                self.layers_fallback.append([a + int(r), int(rows["line"][r]), float(z[j]), float(z[j]),
                                             float(rows["t0_s"][r])])
            self.fallback_top_z = float(top[-1])

    def _line_ranges(self, rows: np.ndarray) -> None:
        if not self.line_range:
            return
        lines = rows["line"]
        last = int(lines[-1])
        if self.line_range_next > last:
            return
        starts = np.arange(self.line_range_next, last + 1, self.line_range)
        k = np.searchsorted(lines, starts, side="left")
        self.line_range_t0_s.extend(rows["t0_s"][k].tolist())
        self.line_range_next = int(starts[-1]) + self.line_range
