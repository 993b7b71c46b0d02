"""Thermal guard: edit processed G-code so the coil stays within its temperature and duty limits.

Two remedies, in this order:

1. Lower the duty (only where the profile's ``coil.pwm`` is true): one duty for the whole print, the
   highest that keeps the coil within its limits, but never below the duty that still gives
   ``min_align_field_mt`` (the field is taken as proportional to the duty). The coil commands' duty
   fields are rewritten in place.
2. Cool-down dwells at layer changes: before the layer in which the limit would be exceeded, the coil
   is switched off for as long as it takes to start that layer cool enough (and long enough for the
   duty over each layer plus its dwell to stay within ``max_duty_r``), then restored. Every inserted
   line ends with ``; gcodemag: thermal guard ...``.

The model is the one ``check`` uses (:mod:`.thermal` over the :mod:`.timeline`); the result is
simulated again, so the report says whether ``check`` now passes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Iterable

from ..coil import CoilMatcher, rescale_duty
from ..gcode.writer import line_ending
from ..polemap.model import PoleMap
from ..profiles import Profile
from .thermal import CoilParams, Segment, coil_params, duty_stats, integrate
from .timeline import SimResult, simulate

__all__ = ["apply_thermal_guard", "GuardReport", "GUARD_MARK"]

GUARD_MARK = "; gcodemag: thermal guard"
_MARGIN_C = 0.5        # aim this far below the limit: the re-simulation differs by planner stops
_DUTY_MARGIN_R = 0.01


@dataclass(frozen=True, slots=True)
class GuardReport:
    """What the guard did. Times in seconds, temperatures in C."""

    changed: bool
    dwells: tuple[tuple[int, float], ...]   # (line before which the dwell is inserted, dwell_s)
    time_added_s: float
    duty_scale_r: float                     # 1.0: duty untouched
    peak_before_c: float
    peak_after_c: float
    duty_worst_before_r: float
    duty_worst_after_r: float
    ok_after: bool                          # the temperature and duty limits pass after the guard
    messages: tuple[str, ...] = field(default_factory=tuple)


def apply_thermal_guard(lines: list[str] | Iterable[str], profile: Profile,
                        pole_map: PoleMap | None = None) -> tuple[list[str], GuardReport]:
    """Run the coil model on processed lines; where a limit would be exceeded, fix it.

    Returns (output lines, report). Lines are returned unchanged when the coil is within its limits.
    """
    lines = list(lines)
    res = simulate(lines, profile, pole_map, with_stop_baseline=False)
    p = coil_params(profile)
    lim = profile["limits"]
    limit_c = float(lim["max_coil_temp_c"])
    max_duty = float(lim["max_duty_r"])
    window = float(lim["duty_window_s"])
    s0 = res.summary
    peak0, duty0 = s0["coil_peak_c"], s0["duty_worst_r"]
    msgs: list[str] = []
    if peak0 <= limit_c and duty0 <= max_duty:
        return lines, GuardReport(False, (), 0.0, 1.0, peak0, peak0, duty0, duty0, True,
                                  ("coil within its limits: nothing to do",))
    segs = res.thermal_segments
    target_c = limit_c - _MARGIN_C
    target_duty = max_duty - _DUTY_MARGIN_R
    scale = 1.0
    coil = profile["coil"]
    if coil["pwm"]:
        d_min = float(coil["min_align_field_mt"]) / float(coil["field_mt"])
        if d_min < 1.0:
            scale = _best_scale(p, segs, d_min, target_c, target_duty, window)
            if scale < 1.0:
                msgs.append(f"duty lowered to {scale:.3f} of the written duty (field "
                            f"{scale * float(coil['field_mt']):.1f} mT >= "
                            f"{float(coil['min_align_field_mt']):g} mT)")
            segs = [Segment(s.t0_s, s.t1_s, s.duty_r * scale, s.fan_on) for s in segs]
    # The plan works on the original timeline; the re-simulation (with the dwells' planner stops and
    # windows that straddle layers) can land a little over, so tighten the aim and retry.
    for attempt in range(5):
        plan_msgs: list[str] = []
        dwells = _plan_dwells(p, segs, res, target_c - attempt * _MARGIN_C,
                              target_duty - attempt * _DUTY_MARGIN_R, plan_msgs)
        out = _edit(lines, profile, res, scale, dwells)
        after = simulate(out, profile, pole_map, with_stop_baseline=False).summary
        ok = after["coil_peak_c"] <= limit_c and after["duty_worst_r"] <= max_duty
        if ok:
            break
    msgs.extend(plan_msgs)
    if not ok:
        msgs.append(f"after the guard the coil still peaks at {after['coil_peak_c']:.1f} C, worst duty "
                    f"{after['duty_worst_r']:.3f}: a single layer is too long for cool-downs at layer "
                    "changes alone (lower the current, or enable pwm in the profile)")
    added = after["total_time_s"] - s0["total_time_s"]
    return out, GuardReport(True, tuple((ln, d) for ln, d in dwells), added, scale, peak0,
                            after["coil_peak_c"], duty0, after["duty_worst_r"], ok, tuple(msgs))


def _peak_and_duty(p: CoilParams, segs: list[Segment], window: float) -> tuple[float, float]:
    r = integrate(p, segs, math.inf, sample_dt_s=math.inf)
    t = [s.t0_s for s in segs]
    d = [s.duty_r for s in segs]
    end = segs[-1].t1_s if segs else 0.0
    import numpy as np
    _, worst, _ = duty_stats(np.asarray(t), np.asarray(d), end, window)
    return r.peak_c, worst


def _best_scale(p, segs, d_min, target_c, target_duty, window) -> float:
    """Highest duty scale in [d_min, 1] within the limits (bisection; d_min if none is)."""
    def ok(k):
        pk, dw = _peak_and_duty(p, [Segment(s.t0_s, s.t1_s, s.duty_r * k, s.fan_on) for s in segs], window)
        return pk <= target_c and dw <= target_duty
    if ok(1.0):
        return 1.0
    if not ok(d_min):
        return d_min
    lo, hi = d_min, 1.0
    for _ in range(30):
        mid = (lo + hi) / 2
        if ok(mid):
            lo = mid
        else:
            hi = mid
    return lo


def _clip(segs: list[Segment], a: float, b: float) -> list[Segment]:
    out = []
    for s in segs:
        lo, hi = max(s.t0_s, a), min(s.t1_s, b)
        if hi > lo:
            out.append(Segment(lo, hi, s.duty_r, s.fan_on))
    return out


def _plan_dwells(p: CoilParams, segs: list[Segment], res: SimResult, target_c: float,
                 target_duty: float, msgs: list[str]) -> list[tuple[int, float]]:
    """Greedy, layer by layer: the shortest dwell before each layer that keeps it within limits."""
    layers = res.layers
    if not layers or not segs:
        msgs.append("no layers found: no place to insert cool-downs")
        return []
    bounds = [lay[3] for lay in layers] + [res.total_time_s]
    temp = p.ambient_c
    # Before the first layer (start G-code).
    pre = _clip(segs, 0.0, bounds[0])
    if pre:
        temp = integrate(p, pre, math.inf, t0_c=temp, sample_dt_s=math.inf).end_temp_c
    dwells = []
    unfixable = 0
    for j, lay in enumerate(layers):
        part = _clip(segs, bounds[j], bounds[j + 1])
        if not part:
            continue

        def peak_from(t_start_c, part=part):
            return integrate(p, part, math.inf, t0_c=t_start_c, sample_dt_s=math.inf).peak_c

        need = 0.0
        fan = part[0].fan_on
        r_th = p.r_th_fan_k_w if (fan or not p.fan_follows_file) else p.r_th_nofan_k_w
        tau = r_th * p.heat_capacity_j_k
        if peak_from(temp) > target_c:
            if peak_from(p.ambient_c) > target_c:
                unfixable += 1
                t_ok = p.ambient_c + 0.05 * max(temp - p.ambient_c, 0.0)
            else:
                lo, hi = p.ambient_c, temp
                for _ in range(40):
                    mid = (lo + hi) / 2
                    if peak_from(mid) <= target_c:
                        lo = mid
                    else:
                        hi = mid
                t_ok = lo
            if temp - p.ambient_c > 1e-9 and t_ok - p.ambient_c > 1e-9:
                need = tau * math.log((temp - p.ambient_c) / (t_ok - p.ambient_c))
        # Duty: the layer plus its dwell within the duty limit.
        on_s = sum((s.t1_s - s.t0_s) * s.duty_r for s in part)
        length = bounds[j + 1] - bounds[j]
        need = max(need, on_s / target_duty - length)
        if need > 1e-3:
            need = math.ceil(need * 10) / 10  # whole tenths in the G-code
            dwells.append((lay[1], need))
            temp = p.ambient_c + (temp - p.ambient_c) * math.exp(-need / tau)
        temp = integrate(p, part, math.inf, t0_c=temp, sample_dt_s=math.inf).end_temp_c
    if unfixable:
        msgs.append(f"{unfixable} layer(s) overheat even when started cold: cool-downs at layer "
                    "changes cannot keep them within the limit")
    return dwells


def _coil_states(lines: list[str], profile: Profile) -> list[tuple[int, str, float]]:
    """(line, polarity, duty) of every coil command, in file order."""
    m = CoilMatcher(profile)
    out = []
    for i, raw in enumerate(lines):
        semi = raw.find(";")
        text = raw if semi < 0 else raw[:semi]
        if text.strip() and m.is_candidate(text):
            ev = m.feed(text)
            if ev is not None:
                out.append((i + 1, ev.polarity, ev.duty_r))
    return out


def _edit(lines: list[str], profile: Profile, res: SimResult, scale: float,
          dwells: list[tuple[int, float]]) -> list[str]:
    nl = line_ending(lines[0]) if lines else "\n"
    nl = nl or "\n"
    states = _coil_states(lines, profile)
    out = list(lines)
    if scale < 1.0:
        out = rescale_duty(out, profile, scale)
    if not dwells:
        return out
    import bisect
    ev_lines = [s[0] for s in states]
    inserts: dict[int, list[str]] = {}
    for line_no, dwell_s in dwells:
        k = bisect.bisect_left(ev_lines, line_no) - 1
        pol, duty = ("off", 0.0) if k < 0 else (states[k][1], states[k][2])
        block = [f"M400 {GUARD_MARK} cool-down{nl}"]
        if pol != "off":
            block += [f"{c} {GUARD_MARK}: coil off{nl}" for c in profile.coil_commands("off")]
        block.append(f"G4 S{dwell_s:.1f} {GUARD_MARK}: cool-down {dwell_s:.1f} s{nl}")
        if pol != "off":
            block += [f"{c} {GUARD_MARK}: restore {pol}{nl}"
                      for c in profile.coil_commands(pol, min(duty * scale, 1.0))]
        inserts[line_no - 1] = block
    result = []
    for i, raw in enumerate(out):
        if i in inserts:
            if result and not line_ending(result[-1]):
                result[-1] += nl
            result.extend(inserts[i])
        result.append(raw)
    return result
