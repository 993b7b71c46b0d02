"""Coil duty and a lumped thermal model of the coil.

One node: heat capacity ``C`` (J/K), one thermal resistance to ambient ``R_th`` (K/W, fan on or off),
power ``P = d * I^2 * R20 * (1 + alpha (T - 20))`` while the coil is on at duty ``d``. With ``d`` and
``R_th`` constant between events the equation is linear in T,

    C dT/dt = d I^2 R20 (1 - 20 alpha) + d I^2 R20 alpha T - (T - T_amb) / R_th,

so each interval is integrated exactly: ``T(t) = T_inf + (T0 - T_inf) exp(b t)`` with
``b = (d I^2 R20 alpha - 1/R_th) / C``. Temperatures are monotonic within an interval, so the peak is
at an interval end, and the time above a limit has a closed form too.
"""

from __future__ import annotations

import math
from array import array
from dataclasses import dataclass

import numpy as np

from ..profiles import Profile

__all__ = ["CoilParams", "coil_params", "Segment", "integrate", "integrate_arrays", "ThermalIntegrator", "ThermalResult", "duty_stats",
           "steady_state_c", "periodic_peak_c", "step_response_c"]


@dataclass(frozen=True, slots=True)
class CoilParams:
    current_a: float
    r20_ohm: float
    alpha_per_k: float
    r_th_fan_k_w: float
    r_th_nofan_k_w: float
    heat_capacity_j_k: float
    ambient_c: float
    fan_follows_file: bool


def coil_params(profile: Profile) -> CoilParams:
    c = profile["coil"]
    t = profile["thermal"]
    return CoilParams(float(c["current_a"]), float(c["resistance_20c_ohm"]), float(t["alpha_per_k"]),
                      float(t["r_th_fan_k_w"]), float(t["r_th_nofan_k_w"]),
                      float(t["heat_capacity_j_k"]), float(t["ambient_c"]), t["fan"] == "file")


def _coeffs(p: CoilParams, duty_r: float, r_th: float) -> tuple[float, float]:
    """(a, b) of dT/dt = a + b T."""
    k = duty_r * p.current_a ** 2 * p.r20_ohm
    a = (k * (1.0 - 20.0 * p.alpha_per_k) + p.ambient_c / r_th) / p.heat_capacity_j_k
    b = (k * p.alpha_per_k - 1.0 / r_th) / p.heat_capacity_j_k
    return a, b


def step_response_c(p: CoilParams, duty_r: float, r_th: float, t0_c: float, t_s) -> np.ndarray:
    """Temperature ``t_s`` seconds after the start of a constant (duty, R_th) interval from ``t0_c``."""
    a, b = _coeffs(p, duty_r, r_th)
    t_s = np.asarray(t_s, dtype=float)
    if abs(b) < 1e-15:
        return t0_c + a * t_s
    t_inf = -a / b
    return t_inf + (t0_c - t_inf) * np.exp(b * t_s)


def steady_state_c(p: CoilParams, duty_r: float, r_th: float) -> float:
    """Steady temperature at a constant duty (inf if the coil runs away: R rises faster than R_th)."""
    a, b = _coeffs(p, duty_r, r_th)
    if b >= 0:
        return math.inf
    return -a / b


def periodic_peak_c(p: CoilParams, on_duty_r: float, on_r: float, period_s: float, r_th: float) -> float:
    """Peak of the periodic steady state of a square wave: on at ``on_duty_r`` for ``on_r`` of each
    ``period_s``, then off (inf if the coil runs away).

    Over a period the temperature rises towards T1 = steady_state_c(on) for t1 = on_r * period_s
    and falls towards T2 = ambient for t2 = the rest; in the periodic state the peak (the end of
    the on part) P and trough Q satisfy P = T1 + (Q - T1) E1, Q = T2 + (P - T2) E2 with
    Ei = exp(bi ti), so P = (T1 (1 - E1) + E1 T2 (1 - E2)) / (1 - E1 E2).
    """
    if on_r <= 0 or on_duty_r <= 0:
        return steady_state_c(p, 0.0, r_th)
    if on_r >= 1 or period_s <= 0:
        return steady_state_c(p, on_duty_r, r_th)
    a1, b1 = _coeffs(p, on_duty_r, r_th)
    if b1 >= 0:
        return math.inf
    a2, b2 = _coeffs(p, 0.0, r_th)
    t1_c, t2_c = -a1 / b1, -a2 / b2
    e1, e2 = math.exp(b1 * on_r * period_s), math.exp(b2 * (1.0 - on_r) * period_s)
    return (t1_c * (1.0 - e1) + e1 * t2_c * (1.0 - e2)) / (1.0 - e1 * e2)


@dataclass(frozen=True, slots=True)
class Segment:
    """A stretch of constant coil duty and fan state."""

    t0_s: float
    t1_s: float
    duty_r: float
    fan_on: bool


@dataclass
class ThermalResult:
    t_s: np.ndarray        # sample times (every breakpoint, plus samples in long intervals)
    temp_c: np.ndarray
    on: np.ndarray         # bool, coil on at that time (after the breakpoint)
    peak_c: float
    peak_t_s: float
    above_s: float         # time above the limit
    first_above_t_s: float | None
    end_temp_c: float


def integrate(p: CoilParams, segments: list[Segment], limit_c: float, *, t0_c: float | None = None,
              sample_dt_s: float | None = None) -> ThermalResult:
    """Integrate the coil temperature over consecutive segments (exactly, per segment)."""
    return integrate_arrays(p, [s.t0_s for s in segments], [s.t1_s for s in segments],
                            [s.duty_r for s in segments], [s.fan_on for s in segments], limit_c,
                            t0_c=t0_c, sample_dt_s=sample_dt_s)


def integrate_arrays(p: CoilParams, seg_t0_s, seg_t1_s, seg_duty_r, seg_fan_on, limit_c: float, *,
                     t0_c: float | None = None, sample_dt_s: float | None = None) -> ThermalResult:
    """:func:`integrate` on segment columns (no Segment objects)."""
    a_t0 = np.asarray(seg_t0_s, dtype=np.float64)
    a_t1 = np.asarray(seg_t1_s, dtype=np.float64)
    a_duty = np.asarray(seg_duty_r, dtype=np.float64)
    a_fan = np.asarray(seg_fan_on, dtype=bool)
    n_seg = len(a_t0)
    total = float(a_t1[-1] - a_t0[0]) if n_seg else 0.0
    integ = ThermalIntegrator(p, limit_c, total, t0_c=t0_c, sample_dt_s=sample_dt_s)
    for a in range(0, n_seg, 65536):
        # Python floats a block at a time: no list of the whole print's segments.
        integ.add_many(a_t0[a:a + 65536].tolist(), a_t1[a:a + 65536].tolist(),
                       a_duty[a:a + 65536].tolist(), a_fan[a:a + 65536].tolist())
    return integ.result()


class ThermalIntegrator:
    """The exact per-segment integration, one segment at a time (bounded state; the samples are
    kept as C doubles). ``total_s`` (the span of all segments) sets the sampling of long segments."""

    def __init__(self, p: CoilParams, limit_c: float, total_s: float, *, t0_c: float | None = None,
                 sample_dt_s: float | None = None):
        self.p = p
        self.limit_c = limit_c
        self.temp = p.ambient_c if t0_c is None else t0_c
        self.ts, self.temps, self.ons = array("d"), array("d"), bytearray()
        self.peak, self.peak_t, self.above, self.first = self.temp, 0.0, 0.0, None
        self.dt_sample = sample_dt_s if sample_dt_s is not None else max(total_s / 4000.0, 1.0)
        self.coeffs: dict[tuple[float, float], tuple[float, float]] = {}
        self.last_t1: float | None = None

    def add(self, s0: float, s1: float, duty: float, fan: bool) -> None:
        self.add_many((s0,), (s1,), (duty,), (fan,))

    def add_many(self, s0s, s1s, duties, fans) -> None:
        """:meth:`add` for each (s0, s1, duty, fan) of the columns, in order (Python numbers; the
        state is held in locals across them: this runs once per coil change)."""
        p = self.p
        limit_c = self.limit_c
        temp = self.temp
        ts, temps, ons = self.ts, self.temps, self.ons
        coeffs = self.coeffs
        dt_sample = self.dt_sample
        peak, peak_t, above, first = self.peak, self.peak_t, self.above, self.first
        fan_r, nofan_r, follows = p.r_th_fan_k_w, p.r_th_nofan_k_w, p.fan_follows_file
        exp, log = math.exp, math.log
        s1 = self.last_t1
        for s0, s1, duty, fan in zip(s0s, s1s, duties, fans):
            dur = s1 - s0
            r_th = fan_r if (fan or not follows) else nofan_r
            on = duty > 0
            ts.append(s0)
            temps.append(temp)
            ons.append(on)
            if dur <= 0:
                continue
            ab = coeffs.get((duty, r_th))
            if ab is None:
                ab = coeffs[(duty, r_th)] = _coeffs(p, duty, r_th)
            a, b = ab
            if dur > 2 * dt_sample:
                inner = np.arange(dt_sample, dur, dt_sample)
                vals = step_response_c(p, duty, r_th, temp, inner)
                ts.extend((s0 + inner).tolist())
                temps.extend(vals.tolist())
                ons.extend(bytes([on]) * len(inner))
            # The same closed form as step_response_c, in scalar math (this runs per toggle).
            if abs(b) < 1e-15:
                end = temp + a * dur
            else:
                t_inf = -a / b
                end = t_inf + (temp - t_inf) * exp(b * dur)
            # Time above the limit within the segment (monotonic, so one crossing at most).
            if temp > limit_c or end > limit_c:
                if temp > limit_c and end > limit_c:
                    above += dur
                    tc = 0.0
                else:
                    t_inf = -a / b if abs(b) > 1e-15 else None
                    if t_inf is None:
                        tc = (limit_c - temp) / a
                    else:
                        tc = log((limit_c - t_inf) / (temp - t_inf)) / b
                    tc = min(max(tc, 0.0), dur)
                    if end > limit_c:
                        above += dur - tc
                    else:
                        above += tc
                        tc = 0.0
                if first is None:
                    first = s0 + tc
            if end > peak:
                peak, peak_t = end, s1
            temp = end
        self.temp = temp
        self.peak, self.peak_t, self.above, self.first = peak, peak_t, above, first
        self.last_t1 = s1

    def result(self) -> ThermalResult:
        ts, temps, ons = self.ts, self.temps, self.ons
        if self.last_t1 is not None:
            ts.append(self.last_t1)
            temps.append(self.temp)
            ons.append(False)
        # Views on the C buffers (no copies; the arrays keep them alive).
        return ThermalResult(np.frombuffer(ts, dtype=np.float64) if len(ts) else np.zeros(0),
                             np.frombuffer(temps, dtype=np.float64) if len(temps) else np.zeros(0),
                             np.frombuffer(ons, dtype=bool) if len(ons) else np.zeros(0, bool),
                             float(self.peak),
                             float(self.peak_t), float(self.above), self.first, float(self.temp))


def duty_stats(t_s: np.ndarray, duty_r: np.ndarray, t_end_s: float, window_s: float
               ) -> tuple[float, float, float]:
    """Overall on-time fraction and the worst rolling-window fraction.

    t_s : (k,) sorted times at which the duty changes to ``duty_r`` (duty 0 before ``t_s[0]``)
    Returns (overall_r, worst_window_r, worst_window_start_s).
    """
    if t_end_s <= 0 or len(t_s) == 0:
        return 0.0, 0.0, 0.0
    t = np.concatenate([[0.0], np.clip(t_s, 0.0, t_end_s), [t_end_s]])
    d = np.concatenate([[0.0], duty_r, [0.0]])
    F = np.concatenate([[0.0], np.cumsum(d[:-1] * np.diff(t))])  # on-time integral at t
    overall = float(F[-1] / t_end_s)
    w = min(window_s, t_end_s)
    starts = np.concatenate([t, t - w])
    starts = np.clip(starts, 0.0, t_end_s - w)
    vals = (np.interp(starts + w, t, F) - np.interp(starts, t, F)) / w
    # Among windows equal to the worst up to rounding, the earliest (so the answer does not hang on
    # the last bit of the switch times).
    best = float(vals.max())
    near = np.nonzero(vals >= best - 1e-9)[0]
    k = int(near[np.argmin(starts[near])])
    return overall, best, float(starts[k])
