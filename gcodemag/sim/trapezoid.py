"""One block's trapezoid: its duration, and where in it the head is at a given time.

Units: ``_mm`` distance, ``_mm_s`` speed, ``_mm_s2`` acceleration, ``_s`` time.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["trapezoid_times", "distance_at"]

_TINY = 1e-9


def trapezoid_times(L, a, v_in, v_out, v_nom) -> np.ndarray:
    """Duration of each block: accelerate, cruise, decelerate (a triangle if it cannot cruise)."""
    L = np.asarray(L, dtype=np.float64)
    a = np.asarray(a, dtype=np.float64)
    v_in = np.asarray(v_in, dtype=np.float64)
    v_out = np.asarray(v_out, dtype=np.float64)
    v_nom = np.asarray(v_nom, dtype=np.float64)
    s_acc = (v_nom ** 2 - v_in ** 2) / (2 * a)
    s_dec = (v_nom ** 2 - v_out ** 2) / (2 * a)
    cruise = L - s_acc - s_dec
    trap = cruise >= 0
    with np.errstate(divide="ignore", invalid="ignore"):
        t_trap = (v_nom - v_in) / a + (v_nom - v_out) / a + np.where(trap, cruise, 0.0) / np.maximum(
            v_nom, _TINY)
        v_peak = np.sqrt(np.maximum((2 * a * L + v_in ** 2 + v_out ** 2) / 2.0, 0.0))
        v_peak = np.maximum(v_peak, np.maximum(v_in, v_out))
        t_tri = (v_peak - v_in) / a + (v_peak - v_out) / a
    t = np.where(trap, t_trap, t_tri)
    return np.where(L > 0, t, 0.0)


def distance_at(tau_s: float, L: float, a: float, v_in: float, v_out: float, v_nom: float) -> float:
    """Distance travelled ``tau_s`` seconds into a block (inverse of the trapezoid)."""
    if L <= 0:
        return 0.0
    s_acc = (v_nom ** 2 - v_in ** 2) / (2 * a)
    s_dec = (v_nom ** 2 - v_out ** 2) / (2 * a)
    if s_acc + s_dec <= L:
        v_top = v_nom
    else:
        v_top = math.sqrt(max((2 * a * L + v_in ** 2 + v_out ** 2) / 2.0, 0.0))
        s_acc = (v_top ** 2 - v_in ** 2) / (2 * a)
        s_dec = (v_top ** 2 - v_out ** 2) / (2 * a)
    t_acc = (v_top - v_in) / a
    t_cr = (L - s_acc - s_dec) / v_top if v_top > 0 else 0.0
    if tau_s <= 0:
        return 0.0
    if tau_s < t_acc:
        return v_in * tau_s + 0.5 * a * tau_s ** 2
    if tau_s < t_acc + t_cr:
        return s_acc + v_top * (tau_s - t_acc)
    td = tau_s - t_acc - t_cr
    t_dec = (v_top - v_out) / a
    if td >= t_dec:
        return L
    return min(L, s_acc + v_top * t_cr + v_top * td - 0.5 * a * td ** 2)

