"""``simulate``: G-code lines -> motion timeline, coil timeline, placement and coil temperature.

One pass over the lines, chunk by chunk (constant memory but for one compact row per move): the reader
gives the moves, :mod:`.planner` their per-block limits; the events give the limit commands, dwells and
drains, fan and layer changes and (through :class:`~gcodemag.coilstate.CoilMatcher`) the coil commands
as they are written in the file. After the pass the look-ahead runs over all moves at once, the sync
model turns the coil commands into switch times, and :mod:`.placement` compares the polarity in effect
along every extrusion with the pole map.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from itertools import islice
from typing import Iterable

import numpy as np

from ..coilstate import CoilMatcher
from ..gcode.reader import GcodeReader, Kind
from ..polemap.model import PoleMap
from ..process import NON_OBJECT_FEATURES, PAUSE_CODES
from ..profiles import Profile
from ..split import arc_pieces
from . import fastmap
from . import planner as pl
from .sync import Switches, switch_times
from .thermal import Segment, coil_params, duty_stats, integrate, steady_state_c

__all__ = ["SIM_DTYPE", "SimResult", "simulate", "POL_CODE", "POL_NAME"]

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
CHUNK_LINES = 16384
_MISS = object()


@dataclass
class SimResult:
    """Everything :func:`simulate` found. Arrays are numpy; see :data:`SIM_DTYPE` for ``moves``."""

    moves: np.ndarray
    total_time_s: float
    layers: list[tuple[float, int, int, float, float]]   # (z_mm, first_line, last_line, t0_s, t1_s)
    coil: dict[str, np.ndarray]          # t_s, temp_c, on (thermal samples); sw_t_s, sw_pol, sw_duty_r
    summary: dict
    switches: Switches
    features: list[str] = field(default_factory=list)
    lines: int = 0
    filament_diameter_mm: float = 1.75
    splits: dict[int, list] = field(default_factory=dict)
    pole_map: PoleMap | None = None
    #: constant (duty, fan) stretches of the coil, for the thermal model and the guard
    thermal_segments: list[Segment] = field(default_factory=list)

    def time_at_line(self, line: int) -> float:
        """Estimated time (s) at which a G-code line starts executing."""
        k = int(np.searchsorted(self.moves["line"], line, side="left"))
        if k >= len(self.moves):
            return self.total_time_s
        return float(self.moves["t0_s"][k])

    def line_ranges(self, every_lines: int = 1000) -> list[tuple[int, int, float, float]]:
        """(first_line, last_line, t_start_s, t_end_s) for consecutive ranges of ``every_lines`` lines."""
        out = []
        if not self.lines:
            return out
        starts = np.arange(1, self.lines + 1, every_lines)
        lines = self.moves["line"]
        k = np.searchsorted(lines, starts, side="left")
        t = np.where(k < len(lines), self.moves["t0_s"][np.minimum(k, max(len(lines) - 1, 0))]
                     if len(lines) else 0.0, self.total_time_s)
        t_end = np.append(t[1:], self.total_time_s)
        for a, t_a, t_b in zip(starts.tolist(), t.tolist(), t_end.tolist()):
            out.append((a, min(a + every_lines - 1, self.lines), t_a, t_b))
        return out


@dataclass
class _Acc:
    """What the single pass collects, besides the moves."""

    drain_k: list[int] = field(default_factory=list)
    coil_drain_k: list[int] = field(default_factory=list)
    m400_k: list[int] = field(default_factory=list)   # M400 that may open a coil command
    dwell: list[tuple[int, float]] = field(default_factory=list)
    #: coil requests: (move index k, dwell offset s, last drain k, polarity, duty, line)
    req: list[tuple[int, float, int, int, float, int]] = field(default_factory=list)
    fan: list[tuple[int, float, bool]] = field(default_factory=list)
    layer: list[tuple[int, int]] = field(default_factory=list)   # (k, line)
    pauses: list[int] = field(default_factory=list)
    limit_cmds: int = 0
    cur_k: int = -1
    cur_off: float = 0.0
    last_drain: int = 0


def _g4_seconds(words: dict[str, str]) -> float:
    try:
        if "S" in words:
            return max(float(words["S"]), 0.0)
        if "P" in words:
            return max(float(words["P"]) / 1000.0, 0.0)
    except ValueError:
        return 0.0
    return 0.0


def simulate(lines: Iterable[str], profile: Profile, pole_map: PoleMap | None = None, *,
             file: str = "<input>", with_stop_baseline: bool = True) -> SimResult:
    """Run the timeline, the coil model and the placement check over G-code lines.

    Parameters
    ----------
    lines : iterable of str
        The G-code, line by line (a processed file, or any slicer file: then the coil is simply off).
    profile : Profile
        Firmware sync model, planner limits, coil and thermal figures, limits.
    pole_map : PoleMap, optional
        Target polarities. A map with ``frame = "part"`` is placed on the part's extrusions the way
        ``gcodemag process`` places it (centre of the object's XY extent, skirt/brim left out).
    with_stop_baseline : bool
        For ``sync = "stop"``, plan the file a second time without the coil stops to report the time
        they add.
    """
    reader = GcodeReader(file=file, g90_sets_e=profile.firmware != "reprapfirmware")
    matcher = CoilMatcher(profile)
    single_line = all(len(profile["coil"][key]) == 1 for key in ("n", "s", "off"))
    feed_cache: dict[str, object] = {}
    lim = pl.limits_from_profile(profile)
    lim_index: dict[pl.Limits, int] = {lim: 0}
    lim_list = [lim]
    cur_lim = 0
    prev = pl.new_prev()
    acc = _Acc()
    stop_sync = profile.sync == "stop"
    rows_list: list[np.ndarray] = []
    arc_list: list[tuple[np.ndarray, np.ndarray]] = []
    st_list: list[np.ndarray] = []
    n_moves = 0
    n_lines = 0
    filament_d = 1.75

    def run_chunk(buf: list[str]) -> None:
        nonlocal n_moves, cur_lim, lim, n_lines, filament_d
        ch = reader.read_chunk(buf)
        mv = ch.moves
        idx = mv["idx"]
        base = n_moves
        lim_ids = np.full(len(mv), cur_lim, dtype=np.int64)
        events = ch.events
        ev_k = (base + np.searchsorted(idx, np.fromiter((ev[0] for ev in events), dtype=np.int64,
                                                         count=len(events)))).tolist()
        for (i, code, words), k in zip(events, ev_k):
            if k != acc.cur_k:
                acc.cur_k, acc.cur_off = k, 0.0
            if code in pl.LIMIT_CODES:
                new = pl.apply_limit_command(lim, code, words, ch.lines[i], profile.firmware)
                acc.limit_cmds += 1
                if new != lim:
                    lim = new
                    if new not in lim_index:
                        lim_index[new] = len(lim_list)
                        lim_list.append(new)
                    cur_lim = lim_index[new]
                    lim_ids[k - base:] = cur_lim
                continue
            if code[0] == ";":
                if code == ";LAYER":
                    acc.layer.append((k, ch.first_line + i))
                continue
            raw = ch.lines[i]
            semi = raw.find(";")
            text = raw if semi < 0 else raw[:semi]
            if matcher.is_candidate(text):
                if single_line:
                    # One-line commands: the result depends on the text alone, so it is cached.
                    ev = feed_cache.get(text, _MISS)
                    if ev is _MISS:
                        ev = feed_cache[text] = matcher.feed(text)
                else:
                    ev = matcher.feed(text)
                if code == "M400":
                    acc.drain_k.append(k)
                    acc.m400_k.append(k)
                    acc.last_drain = k
                if ev is not None:
                    if stop_sync and code != "M400":
                        acc.drain_k.append(k)
                        acc.coil_drain_k.append(k)
                        acc.last_drain = k
                    acc.req.append((k, acc.cur_off, acc.last_drain, POL_CODE[ev.polarity], ev.duty_r,
                                    ch.first_line + i))
                continue
            if code == "G4":
                s = _g4_seconds(words)
                acc.drain_k.append(k)
                acc.last_drain = k
                acc.dwell.append((k, s))
                acc.cur_off += s
            elif code in _DRAIN_CODES:
                acc.drain_k.append(k)
                acc.last_drain = k
                if code in PAUSE_CODES:
                    acc.pauses.append(ch.first_line + i)
            elif code in _FAN_CODES:
                on = code == "M106"
                if on:
                    try:
                        on = float(words.get("S", "255") or 255) > 0
                    except ValueError:
                        on = True
                acc.fan.append((k, acc.cur_off, on))
        if len(mv):
            st = pl.block_statics(mv, lim_ids, lim_list, prev)
            rows = np.zeros(len(mv), dtype=SIM_DTYPE)
            for name in ("line", "kind", "feature", "x0", "y0", "z0", "x1", "y1", "z1", "e_mm"):
                rows[name] = mv[name]
            rows["length_mm"] = st["length_mm"]
            rows["accel_mm_s2"] = st["accel_mm_s2"]
            rows_list.append(rows)
            arc = np.nonzero(mv["arc"] != 0)[0]
            if len(arc):
                # SIM_DTYPE keeps no arc geometry: the few arcs keep their reader records.
                arc_list.append((base + arc, mv[arc].copy()))
            st_list.append(st)
            n_moves += len(mv)
        n_lines += len(buf)

    it = iter(lines)
    while True:
        chunk = list(islice(it, CHUNK_LINES))
        if "; filament_diameter = " in "".join(chunk):  # one C-level search per chunk
            for raw in chunk:
                if raw.startswith("; filament_diameter = "):
                    try:
                        filament_d = float(raw.split("=", 1)[1].split(",")[0])
                    except ValueError:
                        pass
        run_chunk(chunk)
        if len(chunk) < CHUNK_LINES:
            break

    # An M400 is part of a coil command (a coil stop) when a coil command follows at the same move
    # boundary; any other M400 is the file's own drain, kept in the plan without coil stops too.
    req_k = {r[0] for r in acc.req}
    acc.coil_drain_k.extend(k for k in acc.m400_k if k in req_k)
    moves = _join(rows_list, SIM_DTYPE)
    st = _join(st_list, pl.STATIC_DTYPE)
    n = len(moves)
    blocks = lim_list[0].planner_blocks

    # -- motion timeline ---------------------------------------------------------------------------
    drain = np.zeros(n + 1, dtype=bool)
    if acc.drain_k:
        drain[np.asarray(acc.drain_k)] = True
    extra = np.zeros(n + 1)
    if acc.dwell:
        dk = np.asarray([d[0] for d in acc.dwell])
        np.add.at(extra, dk, np.asarray([d[1] for d in acc.dwell]))
    t0, t1, v_in, v_out, v_nom = _timeline(st, drain[:n], extra, blocks, lim_list[-1].min_segment_time_s)
    total = float((t1[-1] if n else 0.0) + extra[n])
    moves["t0_s"], moves["t1_s"] = t0, t1
    moves["v_in_mm_s"], moves["v_out_mm_s"], moves["v_nom_mm_s"] = v_in, v_out, v_nom
    del v_in, v_out, v_nom
    home_s = float(st["fixed_s"].sum()) if n else 0.0
    stops_added = 0.0
    if stop_sync and with_stop_baseline and acc.coil_drain_k:
        other = np.zeros(n + 1, dtype=bool)
        counts: dict[int, int] = {}
        for k in acc.drain_k:
            counts[k] = counts.get(k, 0) + 1
        for k in acc.coil_drain_k:
            counts[k] -= 1
        for k, c in counts.items():
            if c > 0:
                other[k] = True
        b0, b1, *_ = _timeline(st, other[:n], extra, blocks, lim_list[-1].min_segment_time_s)
        base_total = float((b1[-1] if n else 0.0) + extra[n])
        stops_added = total - base_total
        if abs(stops_added) < 1e-9:
            stops_added = 0.0  # rounding of two equal plans
        del b0, b1
    del st
    t0, t1 = moves["t0_s"], moves["t1_s"]

    # -- coil switches -----------------------------------------------------------------------------
    coil = profile["coil"]
    if acc.req:
        r = np.asarray(acc.req, dtype=np.float64)
        sw = switch_times(profile.sync, r[:, 0].astype(np.int64), r[:, 1], r[:, 2].astype(np.int64),
                          r[:, 3].astype(np.int8), r[:, 4], r[:, 5].astype(np.int64), t0, t1,
                          blocks=blocks, min_interval_s=float(coil["min_interval_s"]))
    else:
        sw = switch_times(profile.sync, np.zeros(0, np.int64), np.zeros(0), np.zeros(0, np.int64),
                          np.zeros(0, np.int8), np.zeros(0), np.zeros(0, np.int64), t0, t1,
                          blocks=blocks, min_interval_s=float(coil["min_interval_s"]))

    # -- targets -----------------------------------------------------------------------------------
    splits: dict[int, list] = {}
    pmap = pole_map
    moves["target"] = -1
    moves["domain"] = -1
    frame_offset = None
    warnings: list[str] = []
    if pmap is not None:
        if pmap.frame == "part":
            off = _part_offset(moves, reader.features, pmap, file)
            pmap = pmap.translated(off)
            frame_offset = [float(v) for v in off]
            if not reader.features:
                warnings.append(f"{file}: no feature comments (;TYPE:); skirt and brim could not be "
                                "left out of the part's centre (frame = \"part\")")
        splits = _classify(moves, pmap, arc_list)

    from .placement import placement
    place = placement(moves, splits, sw, pmap, profile, total, filament_d)

    # -- thermal -----------------------------------------------------------------------------------
    therm, duty = _thermal(profile, sw, acc, t0, t1, total)

    layers = _layers(moves, acc.layer, n_lines, total)
    toggles = int(np.count_nonzero(np.diff(np.concatenate([[0], sw.pol])) != 0)) if len(sw.pol) else 0
    # The relay/driver limit: applied changes of state closer than limits.min_toggle_interval_s.
    gap_lim = float(profile["limits"]["min_toggle_interval_s"])
    changed = np.nonzero(np.diff(np.concatenate([[0], sw.pol])) != 0)[0] if len(sw.pol) else []
    t_change = sw.t_s[changed] if len(changed) else np.zeros(0)
    gaps = np.diff(t_change)
    close_idx = np.nonzero(gaps < gap_lim)[0] if gap_lim > 0 else np.zeros(0, dtype=np.int64)
    toggle_gaps = {"limit_s": gap_lim, "count": int(len(close_idx)),
                   "shortest_s": float(gaps.min()) if len(gaps) else None,
                   "worst": [{"line_a": int(sw.line[changed[i]]), "line_b": int(sw.line[changed[i + 1]]),
                              "dt_s": float(gaps[i])} for i in close_idx[np.argsort(gaps[close_idx])][:10]]}
    kinds = moves["kind"]
    summary = {
        "file": file,
        "profile": profile.name,
        "sync": profile.sync,
        "firmware": profile.firmware,
        "lines": n_lines,
        "moves": n,
        "extrusion_moves": int(np.count_nonzero(kinds == Kind.EXTRUDE)),
        "total_time_s": total,
        "dwell_s": float(extra.sum()),
        "home_s": home_s,
        "planner": {"mode": lim_list[-1].mode, "blocks": blocks, "limit_commands": acc.limit_cmds,
                    "final_limits": _limits_dict(lim_list[-1])},
        "coil_commands": len(acc.req),
        "toggles": toggles,
        "stops": len(acc.req) if stop_sync else 0,
        "stops_time_added_s": stops_added,
        "pauses": len(acc.pauses),
        "min_interval_s": float(coil["min_interval_s"]),
        "delayed_switches": len(sw.delayed),
        "dropped_switches": len(sw.dropped),
        "too_close": [{"line_a": a, "line_b": b, "dt_s": dt} for a, b, dt in sw.too_close[:20]],
        "too_close_count": len(sw.too_close),
        "toggle_gaps": toggle_gaps,
        "frame_offset_mm": frame_offset,
        "warnings": warnings,
        **place,
        **duty,
        **therm["summary"],
    }
    coil_arrays = {"t_s": therm["t_s"], "temp_c": therm["temp_c"], "on": therm["on"],
                   "sw_t_s": sw.t_s, "sw_pol": sw.pol, "sw_duty_r": sw.duty_r}
    return SimResult(moves, total, layers, coil_arrays, summary, sw, list(reader.features), n_lines,
                     filament_d, splits, pmap, therm["segments"])


def _join(parts: list[np.ndarray], dtype) -> np.ndarray:
    """Concatenate chunk arrays, freeing each as it is copied (peak: the result plus one chunk)."""
    out = np.empty(sum(len(p) for p in parts), dtype=dtype)
    pos = 0
    parts.reverse()
    while parts:
        p = parts.pop()
        out[pos:pos + len(p)] = p
        pos += len(p)
    return out


def _limits_dict(lim: pl.Limits) -> dict:
    return {"max_feed_mm_s": list(lim.max_feed_mm_s), "max_accel_mm_s2": list(lim.max_accel_mm_s2),
            "print_accel_mm_s2": lim.print_accel_mm_s2, "retract_accel_mm_s2": lim.retract_accel_mm_s2,
            "travel_accel_mm_s2": lim.travel_accel_mm_s2,
            "jerk_mm_s": list(lim.jerk_mm_s) if lim.jerk_mm_s else None,
            "junction_deviation_mm": lim.junction_deviation_mm,
            "square_corner_velocity_mm_s": lim.square_corner_velocity_mm_s,
            "min_feed_mm_s": lim.min_feed_mm_s, "min_travel_feed_mm_s": lim.min_travel_feed_mm_s,
            "min_segment_time_s": lim.min_segment_time_s}


def _timeline(st, drain, extra, blocks, slowdown_s):
    v_in, v_out, v_nom = pl.plan(st, drain, blocks, slowdown_s)
    dur = pl.trapezoid_times(st["length_mm"], st["accel_mm_s2"], v_in, v_out, v_nom) + st["fixed_s"]
    n = len(st)
    step = extra[:n] + dur
    t1 = np.cumsum(step)
    t0 = t1 - dur
    return t0, t1, v_in, v_out, v_nom


def _part_offset(moves: np.ndarray, features: list[str], pmap: PoleMap, file: str) -> np.ndarray:
    """The same placement as :func:`gcodemag.process.part_offset`, from the moves already read."""
    from ..errors import InputError
    keep = moves["kind"] == Kind.EXTRUDE
    if features:
        bad = [k for k, name in enumerate(features) if any(s in name.lower() for s in NON_OBJECT_FEATURES)]
        feat = moves["feature"]
        keep &= ~np.isin(feat, bad) & (feat >= 0)
    idx = np.nonzero(keep)[0]   # field by field: no copy of the wide records
    if not len(idx):
        raise InputError('frame = "part": the file has no extrusion moves to place the map on',
                         file=file)
    xs = np.concatenate([moves["x0"][idx], moves["x1"][idx]])
    ys = np.concatenate([moves["y0"][idx], moves["y1"][idx]])
    centre = np.array([(xs.min() + xs.max()) / 2.0, (ys.min() + ys.max()) / 2.0])
    lo, hi = pmap.extent
    mc = (np.asarray(lo)[:2] + np.asarray(hi)[:2]) / 2.0
    return np.array([centre[0] - mc[0], centre[1] - mc[1], 0.0])


def _classify(moves: np.ndarray, pmap: PoleMap, arc_list) -> dict[int, list]:
    """Fill ``domain`` and ``target`` of the extrusion moves; return the pieces of crossing moves."""
    is_ext = moves["kind"] == Kind.EXTRUDE
    arc_idx = np.concatenate([a for a, _ in arc_list]) if arc_list else np.zeros(0, dtype=np.int64)
    straight = is_ext.copy()
    straight[arc_idx] = False
    ext = np.nonzero(straight)[0]
    pol_code = np.array([POL_CODE[p] for p in pmap.polarity_of], dtype=np.int8)
    splits: dict[int, list] = {}
    block = 262144  # bounded temporaries whatever the file's size
    for a in range(0, len(ext), block):
        rows = ext[a:a + block]
        p0 = np.column_stack([moves["x0"][rows], moves["y0"][rows], moves["z0"][rows]])
        p1 = np.column_stack([moves["x1"][rows], moves["y1"][rows], moves["z1"][rows]])
        dom, sp = fastmap.classify(pmap, p0, p1)
        moves["domain"][rows] = dom
        splits.update({int(rows[r]): pieces for r, pieces in sp.items()})
    if arc_list:
        recs = np.concatenate([r for _, r in arc_list])
        keep = is_ext[arc_idx]
        if keep.any():
            dom, sp = arc_pieces(pmap, recs[keep])
            rows = arc_idx[keep]
            moves["domain"][rows] = dom
            splits.update({int(rows[r]): pieces for r, pieces in sp.items()})
    all_ext = np.nonzero(is_ext)[0]
    moves["target"][all_ext] = pol_code[moves["domain"][all_ext]]
    for k, pieces in splits.items():
        # "Polarity over most of the move" for the per-move column; the pieces keep the detail.
        best = max(pieces, key=lambda p: p[1] - p[0])
        moves["domain"][k] = best[2]
        moves["target"][k] = pol_code[best[2]]
    return splits


def _thermal(profile: Profile, sw: Switches, acc: _Acc, t0, t1, total: float):
    p = coil_params(profile)
    limits = profile["limits"]
    limit_c = float(limits["max_coil_temp_c"])
    n = len(t0)
    # Fan changes, timed like the coil's inline changes (at the end of the move before them).
    fan_t, fan_on = [], []
    for k, off, on in acc.fan:
        t = (t1[k - 1] if 0 < k <= n else 0.0) + off
        fan_t.append(t)
        fan_on.append(on)
    duty_now = np.where(sw.pol > 0, sw.duty_r, 0.0)
    events = sorted([(t, 0, d) for t, d in zip(sw.t_s.tolist(), duty_now.tolist())] +
                    [(t, 1, o) for t, o in zip(fan_t, fan_on)])
    segs = []
    t_prev, duty, fan = 0.0, 0.0, False
    for t, what, val in events:
        t = min(max(t, 0.0), total)
        if t > t_prev:
            segs.append(Segment(t_prev, t, duty, fan))
            t_prev = t
        if what == 0:
            duty = val
        else:
            fan = bool(val)
    if total > t_prev or not segs:
        segs.append(Segment(t_prev, max(total, t_prev), duty, fan))
    res = integrate(p, segs, limit_c)
    overall, worst, worst_t = duty_stats(sw.t_s, duty_now, total, float(limits["duty_window_s"]))
    fan_off_while_on = any((not s.fan_on) and s.duty_r > 0 for s in segs)
    r_th = p.r_th_nofan_k_w if (p.fan_follows_file and fan_off_while_on) else p.r_th_fan_k_w
    ss = steady_state_c(p, worst, r_th)
    summary = {
        "coil_peak_c": res.peak_c, "coil_peak_t_s": res.peak_t_s, "coil_above_limit_s": res.above_s,
        "coil_first_above_t_s": res.first_above_t_s, "coil_end_c": res.end_temp_c,
        "coil_steady_worst_c": ss, "coil_steady_r_th_k_w": r_th,
    }
    duty = {"duty_r": overall, "duty_worst_r": worst, "duty_worst_start_s": worst_t,
            "duty_window_s": float(limits["duty_window_s"])}
    return {"t_s": res.t_s, "temp_c": res.temp_c, "on": res.on, "summary": summary,
            "segments": segs}, duty


def _layers(moves: np.ndarray, layer_events: list[tuple[int, int]], n_lines: int, total: float):
    """(z_mm, first_line, last_line, t_start_s, t_end_s) per layer."""
    n = len(moves)
    starts: list[tuple[int, int]] = []
    if layer_events:
        seen = set()
        for k, line in layer_events:
            if k not in seen:
                starts.append((k, line))
                seen.add(k)
    else:
        # No layer comments (Slic3r): a layer starts at each flat extrusion that is higher.
        ext = np.nonzero((moves["kind"] == Kind.EXTRUDE) & (moves["z0"] == moves["z1"]))[0]
        if len(ext):
            z = moves["z1"][ext]
            top = np.maximum.accumulate(z)
            new = np.concatenate([[True], z[1:] > top[:-1] + 0.005])
            for k in ext[new].tolist():
                starts.append((k, int(moves["line"][k])))
    out = []
    ext_all = np.nonzero(moves["kind"] == Kind.EXTRUDE)[0]
    z1 = moves["z1"]
    for j, (k, line) in enumerate(starts):
        k_next, line_next = (starts[j + 1] if j + 1 < len(starts) else (n, n_lines + 1))
        q = int(np.searchsorted(ext_all, k))
        if q < len(ext_all) and ext_all[q] < k_next:
            z = float(z1[ext_all[q]])        # the layer's first extrusion
        else:
            z = float(z1[k]) if k < n else 0.0
        t_a = float(moves["t0_s"][k]) if k < n else total
        t_b = float(moves["t0_s"][k_next]) if k_next < n else total
        out.append((z, int(line), int(line_next - 1), t_a, t_b))
    return out
