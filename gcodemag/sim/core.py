"""The streaming core of :func:`~gcodemag.sim.simulate` and :func:`~gcodemag.sim.check`.

One pass over the file, chunk by chunk, in four stages that each keep only a bounded tail:

1. **read**: the reader's moves, the planner statics of every block (:func:`.planner.block_statics`),
   the pole-map domain of every extrusion (:mod:`.targets`, from point membership alone), and the events (limit
   commands, drains and dwells, coil requests, fan, layers);
2. **plan**: :class:`.planner.StreamPlanner` gives the speeds of the blocks whose look-ahead is final
   (about ``planner_blocks`` behind the reader), then their start and end times; the layer and
   line-range times and the fan times are taken here;
3. **switch**: the coil requests whose move times are known become switch times by the ``coil.sync``
   model (Klipper's minimum interval gating is a small state machine);
4. **place**: the moves that no future switch can reach (they end before the earliest time a request
   not yet timed could switch the coil) get their realised polarity, misplaced length, their pieces
   along the bead, the boundary matching and the short domains, each map domain's length and correct
   length, and the runs of one target polarity that are never realised, into accumulators.

What stays for the whole file is small: the applied switches (17 bytes each) and fan changes, the
layers, the line-range times, the top-N worst cases. With ``keep=True`` (:func:`simulate`, for the
preview and the guard) the placed per-move rows and pieces are kept as well.
"""

from __future__ import annotations

import math

import numpy as np

from ..coil import CoilMatcher
from ..gcode.moves import Kind
from ..gcode.reader import GcodeReader
from ..gcode.features import PAUSE_CODES
from ..profiles import Profile
from . import planner as pl
from .summary import DOMAIN_TOL_MM, summarise
from .accumulate import Duties, GrowingArray, TopN, ValueCounts
from .planner import distance_at
from .placement import classify, flatten, overlay, sequence
from .targets import TargetPlacer, coordinate_decimals, tolerance_mm

__all__ = ["Core", "SIM_DTYPE", "POL_CODE", "POL_NAME"]

POL_CODE = {"off": 0, "N": 1, "S": 2}
POL_NAME = ("off", "N", "S")

#: One row per move record (all kinds). ``target``/``realised``: 0 off, 1 N, 2 S, -1 not an extrusion
#: or no pole map. ``mismatch_mm``: length of the move laid down with the wrong polarity.
SIM_DTYPE = np.dtype([
    ("line", np.int64), ("kind", np.int8), ("feature", np.int16),
    ("x0", np.float64), ("y0", np.float64), ("z0", np.float64),
    ("x1", np.float64), ("y1", np.float64), ("z1", np.float64),
    ("e_mm", np.float64), ("length_mm", np.float64),
    ("t0_s", np.float64), ("t1_s", np.float64),
    ("v_in_mm_s", np.float32), ("v_nom_mm_s", np.float32), ("v_out_mm_s", np.float32),
    ("accel_mm_s2", np.float32),
    ("domain", np.int32), ("target", np.int8), ("realised", np.int8), ("mismatch_mm", np.float64),
])

_DRAIN_CODES = frozenset({"M400", "M109", "M190", "M116", "M191"}) | PAUSE_CODES
_FAN_CODES = frozenset({"M106", "M107"})
_MISS = object()
_CACHE_MAX = 4096   # distinct event lines remembered
_TOL_S = 1e-9
_MISSING_LISTED = 20
_NAMES = POL_NAME
_EMPTY_ROWS = np.zeros(0, dtype=SIM_DTYPE)


def _g4_seconds(words: dict[str, str]) -> float:
    try:
        if "S" in words:
            return max(float(words["S"]), 0.0)
        if "P" in words:
            return max(float(words["P"]) / 1000.0, 0.0)
    except ValueError:
        return 0.0
    return 0.0


class Core:
    """Feed chunks of lines with :meth:`feed`, then :meth:`finish` for the results."""

    CHUNK_LINES = 16384

    def __init__(self, profile: Profile, pmap=None, *, file: str = "<input>", keep: bool = False,
                 with_stop_baseline: bool = True, line_range: int | None = None):
        self.profile = profile
        self.pmap = pmap
        self.file = file
        self.keep = keep
        self.reader = GcodeReader(file=file, firmware=profile.firmware)
        self.matcher = CoilMatcher(profile)
        self.single_line = all(len(profile["coil"][key]) == 1 for key in ("n", "s", "off"))
        self.feed_cache: dict[str, object] = {}
        lim = pl.limits_from_profile(profile)
        self.lim = lim
        self.lim_index = {lim: 0}
        self.lim_list = [lim]
        self.cur_lim = 0
        self.prev = pl.new_prev()
        self.stop_sync = profile.sync == "stop"
        self.sync = profile.sync
        self.planner_blocks = lim.planner_blocks
        coil = profile["coil"]
        self.min_interval_s = float(coil["min_interval_s"])
        self.switch_time_s = float(coil["switch_time_s"])
        self.transition_mm = float(coil["transition_mm"])
        self.gate = self.sync == "inline" and self.min_interval_s > 0
        self.pol_code = (np.array([POL_CODE[p] for p in pmap.polarity_of], dtype=np.int8)
                         if pmap is not None else None)
        # -- read stage
        self.n_moves = 0
        self.n_lines = 0
        self.filament_diameter_mm = 1.75
        self.n_limit_commands = 0
        self.cur_move, self.cur_offset_s, self.last_drain = -1, 0.0, 0
        self.events_at: dict[int, list] = {}          # k -> [drains, coil stop drains, M400s, requests]
        self.dwell_before_s: dict[int, float] = {}      # dwell seconds before move k
        self.dwell_total_s = 0.0
        self.requests: list[tuple] = []             # (k, off, last_drain, pol, duty, line), not yet timed
        self.n_requests = 0
        self.fan_pending: list[tuple] = []     # (k, off, on)
        self.layer_events: list[tuple[int, int]] = []
        self.layer_seen: set[int] = set()
        self.pauses = 0
        self.any_coil_drain = False
        self._n_ext = 0
        # -- plan stage
        self.planner = pl.StreamPlanner(self.planner_blocks, 0.0)
        self.base_planner = (pl.StreamPlanner(self.planner_blocks, 0.0)
                             if self.stop_sync and with_stop_baseline else None)
        self.base_time_s = 0.0
        self.untimed_rows = _EMPTY_ROWS                # read, not yet timed
        self.unplaced_splits: dict[int, list] = {}
        self.n_timed = 0
        self.timed_end_s = 0.0                         # end time of the last timed move (+ dwells before)
        self.recent_t0_s = np.zeros(0)                 # t0/t1 of the last timed moves
        self.recent_t1_s = np.zeros(0)
        self.recent_first = 0
        self.home_s = 0.0
        self.fan_t_s = GrowingArray(np.float64)
        self.fan_on = GrowingArray(np.bool_)
        # layers: [k, line, z_first_ext or None, z1_k, t0_k]
        self.layers_commented: list[list] = []
        self.layers_fallback: list[list] = []
        self.fallback_top_z = -math.inf
        self.layer_ptr = 0                       # next layer event to time
        self.open_layers: list[list] = []         # layers awaiting their first extrusion
        self.line_range = line_range
        self.line_range_next = 1
        self.line_range_t0_s: list[float] = []
        # -- switch stage
        self.switch_t_s = GrowingArray(np.float64)
        self.switch_pol = GrowingArray(np.int8)
        self.switch_duty_r = Duties()
        self.switch_line = GrowingArray(np.int32)
        self.n_toggles = 0
        self.last_change: tuple[float, int] | None = None   # (t, line) of the last applied change
        self.gap_limit_s = float(profile["limits"]["min_toggle_interval_s"])
        self.gap_count = 0
        self.gap_min_s: float | None = None
        self.gap_worst = TopN()
        self.gate_pending: list | None = None
        self.gate_last_t_s = -math.inf
        self.prev_request_t_s: float | None = None
        self.prev_request_line = 0
        self.too_close: list[tuple[int, int, float]] = []
        self.too_close_count = 0
        self.delayed: list[tuple[int, float]] = []
        self.n_delayed = 0
        self.dropped: list[int] = []
        self.n_dropped = 0
        self.prev_applied_pol = 0
        self.n_changes = 0
        # -- place stage
        self.unplaced_rows = _EMPTY_ROWS              # timed, not yet placed
        self.n_placed = 0
        self.switch_next = 0                           # first switch not yet assigned to a move
        self.bead_end_mm = 0.0
        self.last_line = 0                        # line of the last placed move
        self.totals = {"extruded_mm": 0.0, "extruded_e_mm": 0.0, "misplaced_mm": 0.0, "mis_e": 0.0,
                    "tgt": [0.0, 0.0, 0.0], "real": [0.0, 0.0, 0.0]}
        self.worst = TopN()
        self.undef_from_t_s: list[float] = []   # undefined: change times waiting for s, and s + switch time
        self.undef_to_t_s: list[float] = []
        self.undef_from_mm: list[float] = []
        self.undef_to_mm: list[float] = []
        self.undefined_mm = 0.0
        self.target_prev = None
        self.realised_prev = None
        # pending intended boundaries: s, p, k, line_k, line_prev, v_nom_k, t0_k, lo
        self.boundaries_pending: list[tuple] = []
        self.bnd_prev_mm = 0.0
        self.realised_changes = (np.zeros(0), np.zeros(0, np.int8), np.zeros(0, np.int64))  # s, p, line
        self.bnd_count = self.bnd_landed = self.bnd_missing = 0
        self.bnd_max_mm = 0.0
        self.bnd_sum_mm = 0.0
        self.bnd_worst = TopN()
        self.short_count = 0
        self.short_worst = TopN()
        self.resolution_mm = ValueCounts()                # resolution of every inner run (for the median)
        n_dom = len(pmap.domains) if pmap is not None else 0
        self.dom_target_mm = np.zeros(n_dom)      # bead length per map domain, and with its polarity
        self.dom_correct_mm = np.zeros(n_dom)
        # the run of one target polarity still open at the end of the placed bead:
        # [polarity, first domain, first line, last line, length_mm, correct_mm]
        self.run_open: list | None = None
        self.missing: list[dict] = []             # runs the part reaches but never realised
        self.n_missing = 0
        self.kept_rows: list[np.ndarray] = []
        self.kept_splits: dict[int, list] = {}

    # ------------------------------------------------------------------------------------ read
    def feed(self, buf: list[str]) -> None:
        if "; filament_diameter = " in "".join(buf):  # one C-level search per chunk
            for raw in buf:
                if raw.startswith("; filament_diameter = "):
                    try:
                        self.filament_diameter_mm = float(raw.split("=", 1)[1].split(",")[0])
                    except ValueError:
                        pass
        self._read(buf)
        self._advance(final=False)

    def _read(self, buf: list[str]) -> None:
        profile = self.profile
        ch = self.reader.read_chunk(buf)
        mv = ch.moves
        idx = mv["idx"]
        base = self.n_moves
        lim_ids = np.full(len(mv), self.cur_lim, dtype=np.int64)
        events = ch.events
        ev_k = (base + np.searchsorted(idx, np.fromiter((ev[0] for ev in events), dtype=np.int64,
                                                         count=len(events)))).tolist()
        evd = self.events_at
        matcher = self.matcher
        lines = ch.lines
        first_line = ch.first_line
        cur_k, cur_off, last_drain = self.cur_move, self.cur_offset_s, self.last_drain
        stop_sync = self.stop_sync
        # One-line coil commands: the answer depends on the line's text alone, so it is cached by
        # the raw line (a processed file repeats a few of them by the ten thousand).
        cache = self.feed_cache if self.single_line else None
        req = self.requests
        for (i, code, words), k in zip(events, ev_k):
            if k != cur_k:
                cur_k, cur_off = k, 0.0
            if code in pl.LIMIT_CODES:
                new = pl.apply_limit_command(self.lim, code, words, lines[i], profile.firmware)
                self.n_limit_commands += 1
                if new != self.lim:
                    self.lim = new
                    if new not in self.lim_index:
                        self.lim_index[new] = len(self.lim_list)
                        self.lim_list.append(new)
                    self.cur_lim = self.lim_index[new]
                    lim_ids[k - base:] = self.cur_lim
                continue
            if code[0] == ";":
                if code == ";LAYER" and k not in self.layer_seen:
                    self.layer_seen.add(k)
                    self.layer_events.append((k, first_line + i))
                continue
            raw = lines[i]
            coil = _MISS if cache is None else cache.get(raw, _MISS)
            if coil is _MISS:
                semi = raw.find(";")
                text = raw if semi < 0 else raw[:semi]
                if not matcher.is_candidate(text):
                    coil = None
                else:
                    ev = matcher.feed(text)
                    coil = (ev,) if ev is None else (ev, POL_CODE[ev.polarity], ev.duty_r)
                if cache is not None:
                    if len(cache) >= _CACHE_MAX:
                        cache.clear()
                    cache[raw] = coil
            if coil is not None:
                e = evd.get(k)
                if e is None:
                    e = evd[k] = [0, 0, 0, 0]
                if code == "M400":
                    e[0] += 1
                    e[2] += 1
                    last_drain = k
                if coil[0] is not None:
                    if stop_sync and code != "M400":
                        e[0] += 1
                        e[1] += 1
                        last_drain = k
                    e[3] += 1
                    req.append((k, cur_off, last_drain, coil[1], coil[2], first_line + i))
                    self.n_requests += 1
                continue
            if code == "G4":
                s = _g4_seconds(words)
                evd.setdefault(k, [0, 0, 0, 0])[0] += 1
                last_drain = k
                self.dwell_before_s[k] = self.dwell_before_s.get(k, 0.0) + s
                self.dwell_total_s += s
                cur_off += s
            elif code in _DRAIN_CODES:
                evd.setdefault(k, [0, 0, 0, 0])[0] += 1
                last_drain = k
                if code in PAUSE_CODES:
                    self.pauses += 1
            elif code in _FAN_CODES:
                on = code == "M106"
                if on:
                    try:
                        on = float(words.get("S", "255") or 255) > 0
                    except ValueError:
                        on = True
                self.fan_pending.append((k, cur_off, on))
        self.cur_move, self.cur_offset_s, self.last_drain = cur_k, cur_off, last_drain
        m = len(mv)
        self.n_lines += len(buf)
        if not m:
            return
        st = pl.block_statics(mv, lim_ids, self.lim_list, self.prev)
        rows = np.zeros(m, dtype=SIM_DTYPE)
        for name in ("line", "kind", "feature", "x0", "y0", "z0", "x1", "y1", "z1", "e_mm"):
            rows[name] = mv[name]
        rows["length_mm"] = st["length_mm"]
        rows["accel_mm_s2"] = st["accel_mm_s2"]
        rows["target"] = -1
        rows["domain"] = -1
        if self.pmap is not None:
            arc = np.nonzero(mv["arc"] != 0)[0]
            if getattr(self, "placer", None) is None or self.placer.pmap is not self.pmap:
                self.placer, self.decimals = TargetPlacer(self.pmap), 0
            # the finest coordinate precision seen so far (a chunk of round numbers says little)
            self.decimals = max(self.decimals, coordinate_decimals(mv[mv["kind"] == Kind.EXTRUDE]))
            self.unplaced_splits.update(classify(rows, arc, mv[arc], self.pmap, self.pol_code, base,
                                          self.placer, tolerance_mm(self.decimals)))
        self.home_s += float(st["fixed_s"].sum())
        # Drain flags of this chunk's moves are final (later events come after its last move); the
        # events at the next move boundary (k = base + m) stay in self.events_at for the next chunk.
        drain = np.zeros(m, dtype=bool)
        bdrain = np.zeros(m, dtype=bool) if self.base_planner is not None else None
        done = [k for k in evd if k < base + m]
        for k in done:
            nd, nc, n4, nr = evd.pop(k)
            drain[k - base] = nd > 0
            coil_d = nc + (n4 if nr else 0)
            if coil_d:
                self.any_coil_drain = True
            if bdrain is not None:
                bdrain[k - base] = nd - coil_d > 0
        self.n_moves += m
        self._n_ext += int(np.count_nonzero(mv["kind"] == Kind.EXTRUDE))
        self.untimed_rows = np.concatenate([self.untimed_rows, rows]) if len(self.untimed_rows) else rows
        # MIN_SEGMENT_TIME of the limits in force at each block (M205 B where the file sets it).
        seg_t = np.array([x.min_segment_time_s for x in self.lim_list])[lim_ids]
        out = self.planner.feed(st, drain, seg_t)
        if self.base_planner is not None:
            self.base_time_s += float(self.base_planner.feed(st, bdrain, seg_t)[3].sum())
        self._timed(*out)

    # ------------------------------------------------------------------------------------ plan
    def _timed(self, v_in, v_out, v_nom, dur) -> None:
        c = len(dur)
        if not c:
            return
        rows, self.untimed_rows = self.untimed_rows[:c], self.untimed_rows[c:]
        a = self.n_timed
        ex = np.zeros(c)
        if self.dwell_before_s:
            for k in [k for k in self.dwell_before_s if k < a + c]:
                ex[k - a] += self.dwell_before_s.pop(k)
        t1 = self.timed_end_s + np.cumsum(ex + dur)
        t0 = t1 - dur
        rows["t0_s"], rows["t1_s"] = t0, t1
        rows["v_in_mm_s"], rows["v_out_mm_s"], rows["v_nom_mm_s"] = v_in, v_out, v_nom
        self.timed_end_s = float(t1[-1])
        h = self.planner_blocks + 2
        self.recent_t0_s = np.concatenate([self.recent_t0_s, t0])[-(h + c):]
        self.recent_t1_s = np.concatenate([self.recent_t1_s, t1])[-(h + c):]
        self.recent_first = a + c - len(self.recent_t0_s)
        self.n_timed = a + c
        self._fan_times()
        self._layers(rows, a)
        self._line_ranges(rows)
        self.unplaced_rows = np.concatenate([self.unplaced_rows, rows]) if len(self.unplaced_rows) else rows

    def _t_at(self, which: np.ndarray, idx: np.ndarray) -> np.ndarray:
        """t0 or t1 (``which``) of global move indices within the kept history."""
        j = np.clip(np.asarray(idx, dtype=np.int64) - self.recent_first, 0, max(len(which) - 1, 0))
        return which[j] if len(which) else np.zeros(len(j))

    def _fan_times(self) -> None:
        if not self.fan_pending:
            return
        n = self.n_timed
        keep = []
        for k, off, on in self.fan_pending:
            if k <= n:
                t = (float(self._t_at(self.recent_t1_s, [k - 1])[0]) if k > 0 else 0.0) + off
                self.fan_t_s.extend([t])
                self.fan_on.extend([on])
            else:
                keep.append((k, off, on))
        self.fan_pending = keep

    def _layers(self, rows: np.ndarray, a: int) -> None:
        c = len(rows)
        kind = rows["kind"]
        ext_loc = np.nonzero(kind == Kind.EXTRUDE)[0]
        ext_glob = ext_loc + a
        # Slicer layer comments: each layer's start time and its first extrusion's z.
        ev = self.layer_events
        while self.layer_ptr < len(ev) and ev[self.layer_ptr][0] < a + c:
            k, line = ev[self.layer_ptr]
            rec = [k, line, None, float(rows["z1"][k - a]), float(rows["t0_s"][k - a]), self.layer_ptr]
            self.layer_ptr += 1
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

    # ---------------------------------------------------------------------------------- switch
    def _switches(self, final: bool) -> float:
        """Time the requests whose moves are timed; return the time before which the applied
        switches are final."""
        n = self.n_timed
        ready = self.requests if final else [r for r in self.requests if r[0] <= n]
        if ready:
            self.requests = self.requests[len(ready):]
            r = np.asarray(ready, dtype=np.float64)
            k = r[:, 0].astype(np.int64)
            end_prev = np.where(k > 0, self._t_at(self.recent_t1_s, k - 1), 0.0)
            t_req = end_prev + r[:, 1]
            if self.sync == "immediate":
                j = k - 1 - self.planner_blocks
                d = r[:, 2].astype(np.int64)
                full = j >= d
                t_full = self._t_at(self.recent_t1_s, j)
                t_fill = np.where(d < n, self._t_at(self.recent_t0_s, d), end_prev)
                t_fill = np.where(d >= k, t_req, t_fill)
                t_req = np.where(full, t_full, t_fill)
            self._apply(t_req, r[:, 3].astype(np.int8), r[:, 4], r[:, 5].astype(np.int64))
        if final:
            if self.gate_pending is not None:
                self._emit_pending()
            return math.inf
        if self.sync == "immediate":
            j = n - 1 - self.planner_blocks - 1
        else:
            j = n - 1
        low = float(self._t_at(self.recent_t1_s, [j])[0]) if j >= 0 and n else 0.0
        if self.gate_pending is not None:
            if self.gate_pending[0] <= low:
                self._emit_pending()
            else:
                low = min(low, self.gate_pending[0])
        return low

    def _close(self, line_a: int, line_b: int, dt: float) -> None:
        self.too_close_count += 1
        if self.keep or len(self.too_close) < 20:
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
            self.undef_from_t_s.extend(tc)
            self.undef_to_t_s.extend([x + self.switch_time_s for x in tc])
            self.n_changes += len(tc)

    # ----------------------------------------------------------------------------------- place
    def _advance(self, final: bool) -> None:
        low = self._switches(final)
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

    def _place(self, rows, splits, a, t_bound, final) -> None:
        n = len(rows)
        t0 = rows["t0_s"]
        t1 = rows["t1_s"]
        TS = self.switch_t_s.view
        POL = self.switch_pol.view
        j = np.searchsorted(TS, t0 + _TOL_S, side="right") - 1
        real = np.where(j >= 0, POL[np.maximum(j, 0)] if len(TS) else 0, 0).astype(np.int8)
        rows["realised"] = real
        # Switches strictly inside a move, among those not given to earlier moves.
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
        acc["extruded_mm"] += float(L[ext].sum())
        acc["extruded_e_mm"] += float(e_ext.sum())
        with np.errstate(divide="ignore", invalid="ignore"):
            wrong_frac = np.where(L[ext] > 0, mis[ext] / L[ext], 0.0)
        acc["mis_e"] += float((e_ext * wrong_frac).sum())
        acc["misplaced_mm"] += float(mis.sum())
        if have_map:
            for code in range(3):
                acc["tgt"][code] += float(e_ext[target[ext] == code].sum())
        for code in range(3):
            acc["real"][code] += float(e_ext[real[ext] == code].sum())
        lines = rows["line"]
        pos = np.nonzero(mis > 0)[0]
        self.worst.add(-mis[pos], lambda i: {
            "line": int(lines[pos[i]]),
            "target": _NAMES[target[pos[i]]] if target[pos[i]] >= 0 else None,
            "realised": _NAMES[real[pos[i]]], "mismatch_mm": float(mis[pos[i]])})
        # -- positions along the bead
        step = np.where(is_ext, L, 0.0)
        s_start = self.bead_end_mm + np.concatenate([[0.0], np.cumsum(step)])[:-1]
        s_after = float(s_start[-1] + step[-1])
        self._undefined(rows, s_start, is_ext, t_bound, final, a)
        if have_map and len(ext):
            prev_line = np.concatenate([[self.last_line], lines[:-1]])
            tgt = sequence(ext, s_start, L, target, tgt_flat)
            rl = sequence(ext, s_start, L, real, flatten(pieces_r, None) if pieces_r else None)
            self._boundaries(tgt, rl, rows, prev_line, a)
            dom = sequence(ext, s_start, L, rows["domain"],
                           flatten(splits, None) if splits else None)
            self._domains(dom, rl, s_after, lines)
        self.bead_end_mm = s_after
        self.last_line = int(lines[-1])
        if have_map:
            self._resolve(final)

    def _undefined(self, rows, s_start, is_ext, t_bound, final, a) -> None:
        t0 = rows["t0_s"]
        t1 = rows["t1_s"]
        L = rows["length_mm"]

        def s_at(tt):
            tt = np.asarray(tt, dtype=np.float64)
            m = np.clip(np.searchsorted(t0, tt, side="right") - 1, 0, len(t0) - 1)
            dur = t1[m] - t0[m]
            with np.errstate(divide="ignore", invalid="ignore"):
                f = np.clip(np.where(dur > 0, (tt - t0[m]) / dur, 1.0), 0.0, 1.0)
            return s_start[m] + np.where(is_ext[m], f * L[m], 0.0)

        for q, r, plus in ((self.undef_from_t_s, self.undef_from_mm, 0.0), (self.undef_to_t_s, self.undef_to_mm, self.transition_mm)):
            if not q:
                continue
            cnt = len(q) if final else int(np.searchsorted(q, t_bound, side="left"))
            if cnt:
                r.extend((s_at(q[:cnt]) + plus).tolist())
                del q[:cnt]
        self._undef_sum(final)

    def _undef_sum(self, final: bool, s_end: float | None = None) -> None:
        s0, s1 = self.undef_from_mm, self.undef_to_mm
        m = min(len(s0) - 1, len(s1))
        if m > 0:
            a0 = np.asarray(s0[:m + 1])
            a1 = np.asarray(s1[:m])
            self.undefined_mm += float(np.clip(np.minimum(a1, a0[1:]) - a0[:-1], 0.0, None).sum())
            del s0[:m]
            del s1[:m]
        if s_end is not None and s0 and s1:
            self.undefined_mm += float(max(min(s1[0], s_end) - s0[0], 0.0))
            s0.clear()
            s1.clear()

    def _domains(self, dom, rl, s_end: float, lines: np.ndarray) -> None:
        """Per map domain, the bead length and how much of it has the domain's polarity; and the
        runs of one target polarity along the bead that are never realised (missing domains)."""
        xs, length, d, q, k = overlay(dom, rl, s_end)
        keep = length > 0
        xs, length, d, q, k = xs[keep], length[keep], d[keep], q[keep], k[keep]
        if not len(xs):
            return
        pol = self.pol_code[d]
        good = np.where(pol == q, length, 0.0)
        n_dom = len(self.dom_target_mm)
        self.dom_target_mm += np.bincount(d, weights=length, minlength=n_dom)
        self.dom_correct_mm += np.bincount(d, weights=good, minlength=n_dom)
        op = self.run_open
        new = np.empty(len(pol), dtype=bool)
        new[0] = op is None or pol[0] != op[0]
        new[1:] = pol[1:] != pol[:-1]
        rid = np.cumsum(new) - (1 if new[0] else 0)   # run 0 may go on from the last chunk
        nr = int(rid[-1]) + 1
        r_len = np.bincount(rid, weights=length, minlength=nr)
        r_good = np.bincount(rid, weights=good, minlength=nr)
        first = np.nonzero(new)[0]
        if not new[0]:
            first = np.concatenate([[0], first])
        last = np.append(first[1:] - 1, len(pol) - 1)
        ln = lines[k]
        # Only the first run (it may go on from the last chunk), the last (still open) and the
        # missing ones are needed one by one.
        pick = (r_len > DOMAIN_TOL_MM) & (r_good <= DOMAIN_TOL_MM)
        pick[0] = pick[-1] = True
        runs = [[int(pol[first[r]]), int(d[first[r]]), int(ln[first[r]]), int(ln[last[r]]),
                 float(r_len[r]), float(r_good[r])] for r in np.nonzero(pick)[0].tolist()]
        if not new[0]:   # the first run goes on from the previous chunk
            head = runs[0]
            op[3], op[4], op[5] = head[3], op[4] + head[4], op[5] + head[5]
            runs[0] = op
        elif op is not None:
            self._close_run(op)
        for run in runs[:-1]:
            self._close_run(run)
        self.run_open = runs[-1] if nr > 1 or new[0] else op

    @staticmethod
    def _missing(length_mm: float, correct_mm: float) -> bool:
        return length_mm > DOMAIN_TOL_MM and correct_mm <= DOMAIN_TOL_MM

    def _close_run(self, run: list) -> None:
        pol, d, first, last, length, good = run
        if self._missing(length, good):
            self.n_missing += 1
            if len(self.missing) < _MISSING_LISTED:
                self.missing.append({"domain": self.pmap.domains[d].label(), "polarity": _NAMES[pol],
                                     "first_line": first, "last_line": last, "length_mm": length})

    def _boundaries(self, tgt, rl, rows, prev_line, a) -> None:
        ts_, tp_, tk_ = tgt
        prev = self.target_prev
        pp = np.concatenate([[tp_[0] if prev is None else prev], tp_[:-1]])
        b = np.nonzero(tp_ != pp)[0]
        self.target_prev = int(tp_[-1])
        if len(b):
            kk = tk_[b]
            self.boundaries_pending.extend(zip(ts_[b].tolist(), tp_[b].tolist(), (kk + a).tolist(),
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
            self.realised_changes = (np.concatenate([s, rs_[rb]]), np.concatenate([p, rp_[rb].astype(np.int8)]),
                           np.concatenate([ln, rows["line"][rk_[rb]]]))

    def _resolve(self, final: bool) -> None:
        """Match the intended boundaries whose window is closed with the realised changes."""
        bnd = self.boundaries_pending
        if not bnd:
            return
        s_done = self.bead_end_mm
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
        lo = np.concatenate([[self.bnd_prev_mm], bs[:cnt - 1]])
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
        self.bnd_count += cnt
        self.bnd_landed += int(landed.sum())
        self.bnd_missing += int((~landed).sum())
        if landed.any():
            self.bnd_max_mm = max(self.bnd_max_mm, float(dist[landed].max()))
            self.bnd_sum_mm += float(dist[landed].sum())
        recs = bnd[:cnt]
        self.bnd_worst.add(-np.where(landed, dist, np.inf), lambda i: {
            "line": int(recs[i][3]), "to": _NAMES[recs[i][1]],
            "lands_line": int(land[i]) if land[i] >= 0 else None,
            "distance_mm": float(dist[i]) if np.isfinite(dist[i]) else None,
            "_landed": bool(landed[i]), "_d": float(dist[i])})
        # Runs that start and end at a boundary: domains too short to resolve.
        n_run = min(cnt, nb - 1)      # run i needs boundary i + 1
        if n_run > 0:
            coil = self.profile["coil"]
            gap_s = self.min_interval_s if self.sync == "inline" else 0.0
            inner = bs[1:n_run + 1] - bs[:n_run]
            v = np.fromiter((x[5] for x in bnd[:n_run]), dtype=np.float64, count=n_run)
            res = float(coil["transition_mm"]) + v * (self.switch_time_s + gap_s)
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
                "polarity": _NAMES[runs[idx[i]][1]], "length_mm": float(inner[idx[i]]),
                "resolution_mm": float(res[idx[i]]), "duration_s": float(t_b[idx[i]] - t_a[idx[i]])})
        self.bnd_prev_mm = float(bs[cnt - 1])
        del bnd[:cnt]
        # Realised changes left of every open window can no longer be chosen.
        keep = rs >= self.bnd_prev_mm - 1e-9
        if not keep.all():
            self.realised_changes = (rs[keep], rp[keep], rl[keep])

    # ---------------------------------------------------------------------------------- finish
    def finish(self) -> dict:
        out = self.planner.finish()
        if self.base_planner is not None:
            self.base_time_s += float(self.base_planner.finish()[3].sum())
        self._timed(*out)
        self._fan_times()
        self._advance(final=True)
        end_extra = sum(self.dwell_before_s.values())   # dwells after the last move
        total = self.timed_end_s + end_extra
        self._undef_sum(True, self.bead_end_mm)
        if self.run_open is not None:
            self._close_run(self.run_open)
            self.run_open = None
        return summarise(self, total)

    def n_ext_seen(self) -> int:
        return self._n_ext
