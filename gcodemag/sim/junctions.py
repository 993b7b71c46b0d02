"""Junction speeds between consecutive blocks: Marlin's classic jerk (with its "safe" start speed) and
junction deviation (Marlin 2; Klipper's square corner velocity is the same formula with a derived
deviation).

Units: ``_mm_s`` speed; arrays hold one row per block.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from .block_statics import PrevBlock

__all__ = ["safe_speed", "jerk_junction", "jd_junction", "klipper_junction"]


def safe_speed(v_ax: np.ndarray, v_nom: np.ndarray, jerk: np.ndarray) -> np.ndarray:
    """Marlin's classic-jerk "safe speed": what a block may start at from rest."""
    safe = v_nom.copy()
    limited = np.zeros(len(v_nom), dtype=bool)
    for a in range(4):
        j = np.abs(v_ax[:, a])
        mj = jerk[:, a]
        over = j > mj
        # First limited axis: safe speed = that axis' jerk; later ones scale by the axis share.
        first = over & ~limited
        later = over & limited
        safe = np.where(first, mj, safe)
        with np.errstate(divide="ignore", invalid="ignore"):
            alt = np.where(j > 0, mj * v_nom / np.where(j > 0, j, 1.0), np.inf)
        safe = np.where(later, np.minimum(safe, alt), safe)
        limited |= over
    return safe


def jerk_junction(v_in, v_out, v_nom, safe, jerk, prev: PrevBlock) -> np.ndarray:
    """Marlin 1.1 / PrusaSlicer classic-jerk junction speed between each block and the one before."""
    n = len(v_nom)
    pv = _before(v_out, prev.v_axis)
    p_nom = _before(v_nom, prev.v_nom if prev.valid else 0.0)
    p_safe = _before(safe, prev.safe)
    larger = p_nom > v_nom
    with np.errstate(divide="ignore", invalid="ignore"):
        factor = np.where(larger, v_nom / np.where(p_nom > 0, p_nom, 1.0), 1.0)
    vmax = np.where(larger, v_nom, p_nom)
    v_factor = np.ones(n)
    limited = np.zeros(n, dtype=bool)
    for a in range(4):
        ve = pv[:, a] * factor
        vi = v_in[:, a].copy()
        ve = np.where(limited, ve * v_factor, ve)
        vi = np.where(limited, vi * v_factor, vi)
        jerk_a = np.where(ve > vi,
                          np.where((vi > 0) | (ve < 0), ve - vi, np.maximum(ve, -vi)),
                          np.where((vi < 0) | (ve > 0), vi - ve, np.maximum(-ve, vi)))
        mj = jerk[:, a]
        over = jerk_a > mj
        with np.errstate(divide="ignore", invalid="ignore"):
            v_factor = np.where(over, v_factor * mj / np.where(jerk_a > 0, jerk_a, 1.0), v_factor)
        limited |= over
    vmax = np.where(limited, vmax * v_factor, vmax)
    thr = vmax * 0.99
    vmax = np.where((p_safe > thr) & (safe > thr), safe, vmax)
    # No moving block before (file start, or a zero-speed one): start from the safe speed.
    vmax = np.where(p_nom > 0, vmax, safe)
    return vmax


def jd_junction(u_in, u_out, v_nom, acc, jd, e_only, prev: PrevBlock) -> np.ndarray:
    """Marlin 2 junction deviation: v^2 = a * jd * sin(theta/2) / (1 - sin(theta/2))."""
    pu = _before(u_out, prev.unit)
    p_nom = _before(v_nom, prev.v_nom if prev.valid else 0.0)
    cos_t = -np.einsum("ij,ij->i", pu, u_in)
    cos_t = np.clip(cos_t, -1.0, 1.0)
    sin_d2 = np.sqrt(np.maximum(0.5 * (1.0 - cos_t), 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        v2 = np.where(sin_d2 < 1.0 - 1e-9, acc * jd * sin_d2 / np.maximum(1.0 - sin_d2, 1e-12), 0.0)
    v = np.sqrt(v2)
    v = np.where(cos_t < -0.999999, np.inf, v)  # straight on: no limit but the nominal speeds
    v = np.minimum(v, np.minimum(v_nom, p_nom))
    # E-only blocks have no XYZ direction: Marlin stops the head for them.
    v = np.where(e_only | (np.linalg.norm(pu, axis=1) == 0), 0.0, v)
    return v



#: Klipper's [extruder] instantaneous_corner_velocity default (kinematics/extruder.py), mm/s.
KLIPPER_INSTANT_CORNER_MM_S = 1.0


def klipper_junction(u_in, u_out, v_nom, delta_v2, jd_v2, e_r, e_only, prev: PrevBlock) -> np.ndarray:
    """Klipper's junction speed (klippy/toolhead.py Move.calc_junction, without the forward term
    ``prev.max_start_v2 + prev.delta_v2`` that the look-ahead adds): both moves' cruise speeds, the
    extruder's instantaneous corner velocity over the change in E per mm, and where the moves are
    not in line the junction deviation and the "approximated centripetal velocity" of both moves."""
    pu = _before(u_out, prev.unit)
    p_nom = _before(v_nom, prev.v_nom if prev.valid else 0.0)
    p_dv2 = _before(delta_v2, prev.delta_v2)
    p_jd = _before(jd_v2, prev.jd_v2)
    p_er = _before(np.where(e_only, 0.0, e_r), prev.e_r)
    v2 = np.minimum(v_nom, p_nom) ** 2
    diff_r = np.abs(np.where(e_only, 0.0, e_r) - p_er)
    with np.errstate(divide="ignore", invalid="ignore"):
        v2 = np.where(diff_r > 0, np.minimum(v2, (KLIPPER_INSTANT_CORNER_MM_S / diff_r) ** 2), v2)
        cos_t = -np.einsum("ij,ij->i", pu, u_in)
        sin_d2 = np.sqrt(np.maximum(0.5 * (1.0 - cos_t), 0.0))
        cos_d2 = np.sqrt(np.maximum(0.5 * (1.0 + cos_t), 0.0))
        bend = ((1.0 - sin_d2) > 0) & (cos_d2 > 0)
        r_jd = sin_d2 / np.where(bend, 1.0 - sin_d2, 1.0)
        q_tan = 0.25 * sin_d2 / np.where(bend, cos_d2, 1.0)
        lim = np.minimum(np.minimum(r_jd * jd_v2, r_jd * p_jd), np.minimum(delta_v2, p_dv2) * q_tan)
    v2 = np.where(bend, np.minimum(v2, lim), v2)
    # E-only moves are not kinematic: no junction on either side (the head starts from rest).
    p_kin = _before(~e_only, prev.kinematic, dtype=bool)
    v2 = np.where(e_only | ~p_kin, 0.0, v2)
    return np.sqrt(np.maximum(v2, 0.0))


def _before(values, first, dtype=np.float64) -> np.ndarray:
    """Each block's predecessor's value: ``first`` (the previous chunk's last block) for the first
    block, then ``values`` shifted by one."""
    out = np.empty(np.shape(values), dtype=dtype)
    out[1:] = values[:-1]
    out[0] = first
    return out
