"""The read stage of the streaming core: moves to rows with their planner statics and target
domains, and the events between them (limit commands, drains and dwells, coil requests, fan, layers).

:class:`EventReader` keeps the events keyed by the index of the move they come before; the timing
stage (:class:`.timing.MoveTimer`) takes the dwells and fan changes from it, the switching stage
(:class:`.switching.CoilSwitcher`) the coil requests.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..coil import CoilMatcher
from ..gcode.features import PAUSE_CODES
from ..gcode.moves import Kind
from ..gcode.reader import GcodeReader
from ..profiles import Profile
from . import motion_limits as ml
from .block_statics import block_statics, new_prev
from .limit_excess import LimitExcess
from .code_queue import CodeQueue, queued_by_rrf
from .fwretract import RETRACTION_CODES, apply_retraction_command
from .placement import classify
from .rows import POL_CODE, SIM_DTYPE
from .targets import TargetPlacer, coordinate_decimals, tolerance_mm

__all__ = ["EventReader", "ReadChunk", "CoilRequest"]

_DRAIN_CODES = frozenset({"M400", "M109", "M190", "M116", "M191"}) | PAUSE_CODES
_FAN_CODES = frozenset({"M106", "M107"})
_MISS = object()
_CACHE_MAX = 4096   # distinct event lines remembered
# move_events[k] = [drains, coil stop drains, M400s, coil requests] before move k
_DRAINS, _COIL_STOPS, _M400S, _REQUESTS = range(4)

#: A coil request not yet timed: (move index it comes before, dwell seconds before it on that
#: boundary, index of the last drain before it, polarity code, duty_r, line).
CoilRequest = tuple


def g4_seconds(words: dict[str, str]) -> float:
    try:
        if "S" in words:
            return max(float(words["S"]), 0.0)
        if "P" in words:
            return max(float(words["P"]) / 1000.0, 0.0)
    except ValueError:
        return 0.0
    return 0.0


@dataclass
class ReadChunk:
    """One chunk's moves, read: rows (untimed), planner statics, drain flags and MIN_SEGMENT_TIME."""

    rows: np.ndarray
    statics: np.ndarray
    drain: np.ndarray
    baseline_drain: np.ndarray | None   # drains without the coil's (the stop-sync baseline)
    min_segment_time_s: np.ndarray
    splits: dict[int, list]             # pieces of the moves that change domain, by move index


class EventReader:
    """Reads chunks of lines; keeps the events not yet taken by the later stages."""

    def __init__(self, profile: Profile, pmap=None, pol_code=None, *, file: str = "<input>",
                 with_baseline: bool = False):
        self.profile = profile
        self.pmap = pmap
        self.pol_code = pol_code
        self.with_baseline = with_baseline
        self.reader = GcodeReader(file=file, firmware=profile.firmware)
        self.matcher = CoilMatcher(profile)
        self.single_line = all(len(profile["coil"][key]) == 1 for key in ("n", "s", "off"))
        self.coil_line_cache: dict[str, object] = {}
        limits = ml.limits_from_profile(profile)
        self.limits = limits                     # in force after the last line read
        self.excess = LimitExcess(limits, profile.firmware)   # the file's limits above the profile's
        self.limits_index = {limits: 0}
        self.limits_seen = [limits]              # every distinct Limits, by id
        self.limits_id = 0
        self.planner_carry = new_prev()
        self.placer: TargetPlacer | None = None
        self.coordinate_decimals = 0
        self.n_moves = 0
        self.n_lines = 0
        self.n_extrusions = 0
        self.n_limit_commands = 0
        self.filament_diameter_mm = 1.75
        self.event_move = -1                     # move the last event came before
        self.event_offset_s = 0.0                # dwell seconds on that boundary before the next event
        self.last_drain_move = 0
        self.move_events: dict[int, list] = {}
        self.dwell_before_s: dict[int, float] = {}   # dwell seconds before move k (taken when timed)
        self.dwell_total_s = 0.0
        self.requests: list[CoilRequest] = []     # not yet timed
        self.n_requests = 0
        self.fan_pending: list[tuple] = []        # (k, dwell offset s, on), not yet timed
        self.layer_events: list[tuple[int, int]] = []   # (k, line) of each ;LAYER comment
        self.layer_seen: set[int] = set()
        self.pauses = 0
        self.any_coil_drain = False
        # RepRapFirmware's queue of codes run with the motion (reported, not timed)
        self.code_queue = (CodeQueue(limits.planner_blocks) if profile.firmware == "reprapfirmware"
                           else None)
        self.requested_pol = 0                       # polarity code of the last coil request
        self.n_direction_changes = 0                 # off_first changes N <-> S with no off between
        self.home_share: dict[int, float] = {}     # G28 move k -> share of a full homing's time
        self.n_homes = 0

    def read(self, buf: list[str]) -> ReadChunk | None:
        if "; filament_diameter = " in "".join(buf):  # one C-level search per chunk
            for raw in buf:
                if raw.startswith("; filament_diameter = "):
                    try:
                        self.filament_diameter_mm = float(raw.split("=", 1)[1].split(",")[0])
                    except ValueError:
                        pass
        ch = self.reader.read_chunk(buf)
        mv = ch.moves
        base = self.n_moves
        limits_ids = np.full(len(mv), self.limits_id, dtype=np.int64)
        self._events(ch, base, limits_ids)
        m = len(mv)
        self.n_lines += len(buf)
        if not m:
            return None
        st = block_statics(mv, limits_ids, self.limits_seen, self.planner_carry)
        for k, share in self.home_share.items():
            st["fixed_s"][k - base] *= share
        self.home_share = {}
        rows = np.zeros(m, dtype=SIM_DTYPE)
        for name in ("line", "kind", "feature", "x0", "y0", "z0", "x1", "y1", "z1", "e_mm"):
            rows[name] = mv[name]
        rows["length_mm"] = st["length_mm"]
        rows["accel_mm_s2"] = st["accel_mm_s2"]
        rows["target"] = -1
        rows["domain"] = -1
        splits: dict[int, list] = {}
        if self.pmap is not None:
            arc = np.nonzero(mv["arc"] != 0)[0]
            if self.placer is None or self.placer.pmap is not self.pmap:
                self.placer, self.coordinate_decimals = TargetPlacer(self.pmap), 0
            # the finest coordinate precision seen so far (a chunk of round numbers says little)
            self.coordinate_decimals = max(self.coordinate_decimals,
                                           coordinate_decimals(mv[mv["kind"] == Kind.EXTRUDE]))
            splits = classify(rows, arc, mv[arc], self.pmap, self.pol_code, base, self.placer,
                              tolerance_mm(self.coordinate_decimals))
        drain, baseline_drain = self._drain_flags(base, m)
        self.n_moves += m
        self.n_extrusions += int(np.count_nonzero(mv["kind"] == Kind.EXTRUDE))
        # MIN_SEGMENT_TIME of the limits in force at each block (M205 B where the file sets it).
        seg_t = np.array([x.min_segment_time_s for x in self.limits_seen])[limits_ids]
        return ReadChunk(rows, st, drain, baseline_drain, seg_t, splits)

    def _drain_flags(self, base: int, m: int):
        # Drain flags of this chunk's moves are final (later events come after its last move); the
        # events at the next move boundary (k = base + m) stay in move_events for the next chunk.
        drain = np.zeros(m, dtype=bool)
        baseline = np.zeros(m, dtype=bool) if self.with_baseline else None
        evd = self.move_events
        for k in [k for k in evd if k < base + m]:
            ev = evd.pop(k)
            drain[k - base] = ev[_DRAINS] > 0
            coil_drains = ev[_COIL_STOPS] + (ev[_M400S] if ev[_REQUESTS] else 0)
            if coil_drains:
                self.any_coil_drain = True
            if baseline is not None:
                baseline[k - base] = ev[_DRAINS] - coil_drains > 0
        return drain, baseline

    def _set_limits(self, new: ml.Limits, k: int, base: int, limits_ids: np.ndarray) -> None:
        if new != self.limits:
            self.limits = new
            if new not in self.limits_index:
                self.limits_index[new] = len(self.limits_seen)
                self.limits_seen.append(new)
            self.limits_id = self.limits_index[new]
            limits_ids[k - base:] = self.limits_id

    def _events(self, ch, base: int, limits_ids: np.ndarray) -> None:
        profile = self.profile
        idx = ch.moves["idx"]
        events = ch.events
        ev_k = (base + np.searchsorted(idx, np.fromiter((ev[0] for ev in events), dtype=np.int64,
                                                         count=len(events)))).tolist()
        evd = self.move_events
        matcher = self.matcher
        lines = ch.lines
        first_line = ch.first_line
        cur_k, cur_off, last_drain = self.event_move, self.event_offset_s, self.last_drain_move
        stop_sync = profile.sync == "stop"
        # One-line coil commands: the answer depends on the line's text alone, so it is cached by
        # the raw line (a processed file repeats a few of them by the ten thousand).
        cache = self.coil_line_cache if self.single_line else None
        req = self.requests
        off_first = profile["coil"]["direction_change"] == "off_first"
        dir_dwell_s = float(profile["coil"]["direction_change_dwell_s"])
        code_queue = self.code_queue
        for (i, code, words), k in zip(events, ev_k):
            if k != cur_k:
                cur_k, cur_off = k, 0.0
            if code_queue is not None and queued_by_rrf(code, words):
                code_queue.note(k, first_line + i, idle=last_drain == k)
            if code in ml.LIMIT_CODES:
                new = ml.apply_limit_command(self.limits, code, words, lines[i], profile.firmware)
                self.excess.note(first_line + i, code, words, lines[i], new)
                self.n_limit_commands += 1
                self._set_limits(new, k, base, limits_ids)
                continue
            if code in RETRACTION_CODES:
                new = apply_retraction_command(self.limits, code, words, lines[i], profile.firmware)
                self._set_limits(new, k, base, limits_ids)
                continue
            if code == "G28":
                # The profile's home_time_s is a full homing; "G28 X0" (or "G28 X0 U0" on an XYZ
                # machine: U is no axis there) homes one axis of three. The reader makes the G28's
                # own move the one this event comes before.
                n_axes = sum(1 for a in "XYZ" if a in words) or 3
                self.home_share[k] = n_axes / 3.0
                self.n_homes += 1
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
                    e[_DRAINS] += 1
                    e[_M400S] += 1
                    last_drain = k
                if coil[0] is not None:
                    if stop_sync and code != "M400":
                        e[_DRAINS] += 1
                        e[_COIL_STOPS] += 1
                        last_drain = k
                    e[_REQUESTS] += 1
                    pol = coil[1]
                    if off_first and pol and self.requested_pol and pol != self.requested_pol:
                        # SPINDLE_STOP_ON_DIR_CHANGE: the output goes off, the firmware dwells
                        # (head stopped), then comes on the other way.
                        req.append((k, cur_off, last_drain, 0, 0.0, first_line + i))
                        e[_DRAINS] += 1
                        e[_COIL_STOPS] += 1
                        last_drain = k
                        self.dwell_before_s[k] = self.dwell_before_s.get(k, 0.0) + dir_dwell_s
                        cur_off += dir_dwell_s
                        self.n_direction_changes += 1
                    self.requested_pol = pol
                    req.append((k, cur_off, last_drain, pol, coil[2], first_line + i))
                    self.n_requests += 1
                continue
            if code == "G4":
                s = g4_seconds(words)
                evd.setdefault(k, [0, 0, 0, 0])[_DRAINS] += 1
                last_drain = k
                self.dwell_before_s[k] = self.dwell_before_s.get(k, 0.0) + s
                self.dwell_total_s += s
                cur_off += s
            elif code in _DRAIN_CODES:
                evd.setdefault(k, [0, 0, 0, 0])[_DRAINS] += 1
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
        self.event_move, self.event_offset_s, self.last_drain_move = cur_k, cur_off, last_drain
