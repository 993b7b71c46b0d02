"""The end of a check: the summary of a finished :class:`.core.Core`, its duty and coil-temperature
figures, and the layer and line-range times, from the state the core kept for the whole file."""

from __future__ import annotations

import math

import numpy as np

from .motion_limits import Limits
from .rows import POL_NAME
from .sync import Switches
from .thermal import Segment, ThermalIntegrator, coil_params, periodic_peak_c, steady_state_c

__all__ = ["summarise"]

_NAMES = POL_NAME


def summarise(core, total: float) -> dict:
    """The summary and the whole-file results of a finished :class:`.core.Core` (``total``: the
    print's time, s)."""
    profile = core.profile
    events, timer, switcher, placer = core.events, core.timer, core.switcher, core.placer
    have_map = core.pmap is not None
    stops_added = 0.0
    if timer.baseline_planner is not None and events.any_coil_drain:
        stops_added = total - (timer.baseline_time_s + events.dwell_total_s)
        if abs(stops_added) < 1e-9:
            stops_added = 0.0
    acc = placer.totals
    total_e = acc.extruded_e_mm
    area = math.pi * events.filament_diameter_mm ** 2 / 4.0
    place = {
        "extruded_mm": acc.extruded_mm,
        "extruded_e_mm": total_e,
        "fidelity_r": (1.0 - acc.misplaced_e_mm / total_e if total_e > 0 else 1.0) if have_map else None,
        "misplaced_mm": acc.misplaced_mm,
        "misplaced_e_mm": acc.misplaced_e_mm,
        "misplaced_mm3": acc.misplaced_e_mm * area,
        "target_e_mm": ({name: acc.target_e_mm[c] for c, name in enumerate(_NAMES)} if have_map else {}),
        "realised_e_mm": {name: acc.realised_e_mm[c] for c, name in enumerate(_NAMES)},
        "worst_moves": list(placer.worst.rows),
        "undefined_mm": placer.undefined.undefined_mm if switcher.switch_t_s.n and events.n_moves else 0.0,
        "domains": placer.domains.domain_list() if have_map else [],
        "missing_domains": {"count": placer.domains.n_missing, "listed": list(placer.domains.missing)},
    }
    bm = placer.boundaries
    if not have_map or not events.n_extrusions:
        place["boundaries"] = {"count": 0, "landed": 0, "missing": 0, "max_mm": 0.0, "mean_mm": 0.0,
                               "worst": []}
        place["short_domains"] = {"count": 0, "resolution_mm": None, "worst": []}
    else:
        worst = [{k: v for k, v in w.items() if not k.startswith("_")} for w in bm.worst.rows
                 if not w["_landed"] or w["_d"] > 1e-6]
        place["boundaries"] = {"count": bm.count, "landed": bm.landed,
                               "missing": bm.n_missing, "max_mm": bm.max_mm,
                               "mean_mm": bm.sum_mm / bm.landed if bm.landed else 0.0,
                               "worst": worst}
        if bm.resolution_mm.n:
            place["short_domains"] = {"count": bm.short_count,
                                      "resolution_mm": bm.resolution_mm.median(),
                                      "worst": list(bm.short_worst.rows)}
        else:
            place["short_domains"] = {"count": 0, "resolution_mm": None, "worst": []}
    therm, duty, segs = _thermal(core, total)
    toggle_gaps = {"limit_s": switcher.gap_limit_s, "count": switcher.gap_count,
                   "shortest_s": switcher.gap_min_s, "worst": list(switcher.gap_worst.rows)}
    limits_last = events.limits_seen[-1]
    summary = {
        "file": core.file,
        "profile": profile.name,
        "sync": profile.sync,
        "firmware": profile.firmware,
        "lines": events.n_lines,
        "moves": events.n_moves,
        "extrusion_moves": events.n_extrusions,
        "total_time_s": total,
        "dwell_s": events.dwell_total_s,
        "home_s": timer.home_time_s,
        "planner": {"mode": limits_last.mode, "blocks": timer.planner_blocks,
                    "limit_commands": events.n_limit_commands,
                    "final_limits": _limits_dict(limits_last),
                    **({"over_profile": events.excess.rows()} if events.excess.rows() else {})},
        "coil_commands": events.n_requests,
        "toggles": switcher.n_toggles,
        "stops": events.n_requests if profile.sync == "stop" else 0,
        "stops_time_added_s": stops_added,
        "pauses": events.pauses,
        "min_interval_s": switcher.min_interval_s,
        "delayed_switches": switcher.n_delayed,
        "dropped_switches": switcher.n_dropped,
        "too_close": [{"line_a": a, "line_b": b, "dt_s": dt} for a, b, dt in switcher.too_close[:20]],
        "too_close_count": switcher.too_close_count,
        "toggle_gaps": toggle_gaps,
        "frame_offset_mm": None,
        "warnings": [],
        **place,
        **duty,
        **therm["summary"],
    }
    if events.code_queue is not None:
        summary["code_queue"] = events.code_queue.summary()
    # The applied switches as arrays, made last (the only per-switch arrays of the result).
    n_sw = switcher.switch_t_s.n
    sw = Switches(switcher.switch_t_s.view, switcher.switch_pol.view, switcher.switch_duty_r.block(0, n_sw),
                  switcher.switch_line.view, requested=events.n_requests)   # line: int32
    sw.delayed, sw.dropped, sw.too_close = switcher.delayed, switcher.dropped, switcher.too_close
    coil_arrays = {"t_s": therm["t_s"], "temp_c": therm["temp_c"], "on": therm["on"],
                   "sw_t_s": sw.t_s, "sw_pol": sw.pol, "sw_duty_r": sw.duty_r}
    return {"summary": summary, "total": total, "switches": sw, "coil": coil_arrays,
            "layers": _layer_list(events, timer, total), "segments": segs,
            "line_times": ({timer.line_range: _line_range_list(events, timer, total)}
                           if timer.line_range else {})}


def _duty_now(switcher, a: int, b: int) -> np.ndarray:
    """Duty in effect after switches a..b (0 when the switch turns the coil off)."""
    return np.where(switcher.switch_pol.view[a:b] > 0, switcher.switch_duty_r.block(a, b), 0.0)

def _largest_on_duty(switcher) -> float:
    n = switcher.switch_t_s.n
    largest = 0.0
    for a in range(0, n, 65536):
        d = _duty_now(switcher, a, min(a + 65536, n))
        if len(d):
            largest = max(largest, float(d.max()))
    return largest


def _duty_stats(switcher, total: float, window_s: float) -> tuple[float, float, float]:
    """:func:`.thermal.duty_stats` block by block over the stored switches."""
    n = switcher.switch_t_s.n
    if total <= 0 or n == 0:
        return 0.0, 0.0, 0.0
    B = 65536
    tt = np.empty(n + 2)
    tt[0] = 0.0
    tt[1:n + 1] = np.clip(switcher.switch_t_s.view, 0.0, total)
    tt[-1] = total
    F = np.empty(n + 2)
    F[0] = 0.0
    carry = 0.0
    for a in range(0, n + 1, B):
        b = min(a + B, n + 1)
        # d[i] for i in [a, b): 0 before the first switch, then the duty after switch i - 1
        d = np.empty(b - a)
        lo = max(a, 1)
        if a == 0:
            d[0] = 0.0
        d[lo - a:] = _duty_now(switcher, lo - 1, b - 1)
        x = d * (tt[a + 1:b + 1] - tt[a:b])
        F[a + 1:b + 1] = np.cumsum(np.concatenate([[carry], x]))[1:]
        carry = float(F[b])
    overall = float(F[-1] / total)
    w = min(window_s, total)
    m = n + 2

    def vals_of(a, b):
        st = np.concatenate([tt[a:b], tt[a:b] - w])
        st = np.clip(st, 0.0, total - w)
        return (np.interp(st + w, tt, F) - np.interp(st, tt, F)) / w, st

    best = -np.inf
    for a in range(0, m, B):
        v, _ = vals_of(a, min(a + B, m))
        best = max(best, float(v.max()))
    # Among windows equal to the worst up to rounding, the earliest.
    start = np.inf
    for a in range(0, m, B):
        v, st = vals_of(a, min(a + B, m))
        near = v >= best - 1e-9
        if near.any():
            start = min(start, float(st[near].min()))
    return overall, best, start

def _thermal(core, total: float):
    profile = core.profile
    p = coil_params(profile)
    limits = profile["limits"]
    limit_c = float(limits["max_coil_temp_c"])
    # Duty first: its two per-switch columns are freed before the thermal samples are made.
    switcher, timer = core.switcher, core.timer
    overall, worst, worst_t = _duty_stats(switcher, total, float(limits["duty_window_s"]))
    # Switches and fan changes in the order of sorted((t, what, val)) (switches first at equal
    # times; at equal times the largest value is the last, so it is the state that follows), cut
    # into constant (duty, fan) segments and integrated one by one: nothing per event is kept.
    integ = ThermalIntegrator(p, limit_c, total)
    segs: list[Segment] = []
    fan_t = timer.fan_t_s.view.tolist()
    fan_on = timer.fan_on.view.tolist()
    if fan_t:
        order = sorted(range(len(fan_t)), key=lambda i: (fan_t[i], fan_on[i]))
        fan_t = [fan_t[i] for i in order]
        fan_on = [fan_on[i] for i in order]
    # The segments are collected a block of switches at a time and integrated together.
    keep = core.keep
    t_prev, duty, fan, any_seg, off_on = 0.0, 0.0, False, False, False
    c0: list[float] = []
    c1: list[float] = []
    cd: list[float] = []
    cf: list[bool] = []

    def flush():
        integ.add_many(c0, c1, cd, cf)
        if keep:
            segs.extend(map(Segment, c0, c1, cd, cf))
        c0.clear(), c1.clear(), cd.clear(), cf.clear()

    def cut(tc: float) -> None:
        """End the current (duty, fan) stretch at ``tc``, if that gives it a length."""
        nonlocal t_prev, any_seg, off_on
        if tc > t_prev:
            c0.append(t_prev), c1.append(tc), cd.append(duty), cf.append(fan)
            any_seg = True
            if duty > 0 and not fan:
                off_on = True
            t_prev = tc

    jf = 0
    nf = len(fan_t)
    last_sw_t = None
    n_sw = switcher.switch_t_s.n
    for a in range(0, n_sw, 65536):
        b = min(a + 65536, n_sw)
        for t, d in zip(switcher.switch_t_s.view[a:b].tolist(), _duty_now(switcher, a, b).tolist()):
            while jf < nf and fan_t[jf] < t:
                cut(min(max(fan_t[jf], 0.0), total))    # a cut at the fan change
                fan = bool(fan_on[jf])
                jf += 1
            cut(min(max(t, 0.0), total))                # a cut at the switch
            if t == last_sw_t:
                duty = max(duty, d)   # same time: the larger is sorted last
            else:
                duty = d
            last_sw_t = t
        flush()
    while jf < nf:
        cut(min(max(fan_t[jf], 0.0), total))
        fan = bool(fan_on[jf])
        jf += 1
    if total > t_prev or not any_seg:
        c0.append(t_prev), c1.append(max(total, t_prev)), cd.append(duty), cf.append(fan)
        if duty > 0 and not fan:
            off_on = True
    flush()
    res = integ.result()
    fan_off_while_on = off_on
    r_th = p.r_th_nofan_k_w if (p.fan_follows_file and fan_off_while_on) else p.r_th_fan_k_w
    # The worst window repeated: on at the largest duty the file switches to, for as much of the
    # window as gives its mean duty, then off; the peak of that periodic state (its mean, the
    # constant-duty steady state, understates the peak the coil reaches).
    on_duty = _largest_on_duty(switcher)
    window_s = float(limits["duty_window_s"])
    if worst >= on_duty - 1e-9:    # the worst window is on throughout: its constant steady state
        ss = steady_state_c(p, worst, r_th)
    else:
        ss = periodic_peak_c(p, on_duty, worst / on_duty, min(window_s, total) if total > 0 else window_s,
                             r_th)
    summary = {
        "coil_peak_c": res.peak_c, "coil_peak_t_s": res.peak_t_s, "coil_above_limit_s": res.above_s,
        "coil_first_above_t_s": res.first_above_t_s, "coil_end_c": res.end_temp_c,
        "coil_steady_worst_c": ss, "coil_steady_r_th_k_w": r_th,
    }
    duty = {"duty_r": overall, "duty_worst_r": worst, "duty_worst_start_s": worst_t,
            "duty_window_s": float(limits["duty_window_s"])}
    return {"t_s": res.t_s, "temp_c": res.temp_c, "on": res.on, "summary": summary}, duty, segs

def _layer_list(events, timer, total: float):
    starts = timer.layers_commented if events.layer_events else timer.layers_fallback
    # Layer events after the last move (k = n) were never timed.
    if events.layer_events:
        timed = {rec[0] for rec in timer.layers_commented}
        starts = list(timer.layers_commented) + [[k, line, None, 0.0, total, -1]
                                                 for k, line in events.layer_events if k not in timed]
    out = []
    for j, rec in enumerate(starts):
        k, line, z_first, z1k, t_a = rec[:5]
        nxt = starts[j + 1] if j + 1 < len(starts) else None
        z = z_first if z_first is not None else (z1k if k < events.n_moves else 0.0)
        t_b = nxt[4] if nxt is not None and nxt[0] < events.n_moves else total
        line_next = nxt[1] if nxt is not None else events.n_lines + 1
        out.append((float(z), int(line), int(line_next - 1), float(t_a), float(t_b)))
    return out


def _line_range_list(events, timer, total: float):
    n = timer.line_range
    out = []
    if not events.n_lines:
        return out
    starts = list(range(1, events.n_lines + 1, n))
    t = timer.line_range_t0_s + [total] * (len(starts) - len(timer.line_range_t0_s))
    t_end = t[1:] + [total]
    for a, t_a, t_b in zip(starts, t, t_end):
        out.append((a, min(a + n - 1, events.n_lines), t_a, t_b))
    return out


def _limits_dict(lim: Limits) -> dict:
    return {"max_feed_mm_s": list(lim.max_feed_mm_s), "max_accel_mm_s2": list(lim.max_accel_mm_s2),
            "print_accel_mm_s2": lim.print_accel_mm_s2, "retract_accel_mm_s2": lim.retract_accel_mm_s2,
            "travel_accel_mm_s2": lim.travel_accel_mm_s2,
            "jerk_mm_s": list(lim.jerk_mm_s) if lim.jerk_mm_s else None,
            "junction_deviation_mm": lim.junction_deviation_mm,
            "square_corner_velocity_mm_s": lim.square_corner_velocity_mm_s,
            "min_feed_mm_s": lim.min_feed_mm_s, "min_travel_feed_mm_s": lim.min_travel_feed_mm_s,
            "min_segment_time_s": lim.min_segment_time_s,
            **({"minimum_cruise_ratio_r": lim.min_cruise_ratio_r} if lim.klipper else {})}
