"""Per-block planner quantities: path length, nominal speed, acceleration and the junction limits.

For each chunk of moves: the feedrate clamped by the per-axis limits and the minimum feedrates, the
acceleration by move type clamped per axis, the speed the block may start at from rest ("safe" speed,
classic jerk) and the junction limit with the previous block (Marlin's classic jerk, junction
deviation or Klipper's square corner velocity, :mod:`.junctions`).

Units: ``_mm`` distance, ``_mm_s`` speed, ``_mm_s2`` acceleration, ``_s`` time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..gcode.arcs import arc_geometry
from ..gcode.moves import Kind
from .junctions import jd_junction, jerk_junction, klipper_junction, safe_speed
from .motion_limits import Limits

__all__ = ["STATIC_DTYPE", "PrevBlock", "new_prev", "block_statics"]

_TINY = 1e-9
# Marlin floors every block's step rate at MINIMAL_STEP_RATE (120 steps/s, module/planner.h): at
# 10,000 steps/mm, more than any axis has, that is 0.012 mm/s. Below this floor no printer moves,
# and a feed such as F0.000...1 cannot make a time infinite (a sum of 1e307 s moves overflows).
MIN_BLOCK_FEED_MM_S = 0.01


#: What the look-ahead needs of each block (one row per move record).
STATIC_DTYPE = np.dtype([
    ("length_mm", np.float64),     # path length (|E| for E-only moves)
    ("v_nom_mm_s", np.float64),    # nominal (cruise) speed
    ("accel_mm_s2", np.float64),
    ("safe_mm_s", np.float64),     # speed the block may start at from rest / stop from
    ("junction_mm_s", np.float64),  # limit of the speed at the junction with the previous block
    ("fixed_s", np.float64),       # duration of a block with a fixed time (G28), else 0
    ("mcr_accel_mm_s2", np.float64),  # Klipper: the minimum_cruise_ratio pseudo-acceleration
    ("min_time_s", np.float64),    # Klipper: length / nominal speed (its look-ahead flush clock)
])


@dataclass(slots=True)
class PrevBlock:
    """The previous block, carried between chunks for the junction computation."""

    v_axis: np.ndarray      # (4,) signed axis speeds at its exit, mm/s
    unit: np.ndarray        # (3,) exit direction (XYZ)
    v_nom: float
    safe: float
    valid: bool
    delta_v2: float = 0.0   # Klipper: 2 a L of the block (its centripetal limit)
    jd_v2: float = 0.0      # Klipper: junction_deviation * accel of the block
    e_r: float = 0.0        # Klipper: E per mm of path (the extruder's corner limit)
    kinematic: bool = False  # Klipper: an XYZ move (not E-only)


def new_prev() -> PrevBlock:
    return PrevBlock(np.zeros(4), np.zeros(3), 0.0, 0.0, False)


def block_statics(moves: np.ndarray, lim_ids: np.ndarray, limits: list[Limits],
                  prev: PrevBlock) -> np.ndarray:
    """Per-move planner quantities for one chunk of MOVE_DTYPE rows.

    Parameters
    ----------
    moves : (n,) MOVE_DTYPE
    lim_ids : (n,) int, index into ``limits`` of the limits in force for each move
    limits : list of Limits
    prev : the block before ``moves[0]`` (updated in place to the last block of the chunk)
    """
    n = len(moves)
    out = np.zeros(n, dtype=STATIC_DTYPE)
    if n == 0:
        return out
    kind = moves["kind"]
    d = np.empty((n, 4))
    d[:, 0] = moves["x1"] - moves["x0"]
    d[:, 1] = moves["y1"] - moves["y0"]
    d[:, 2] = moves["z1"] - moves["z0"]
    d[:, 3] = moves["e_mm"]
    feed = moves["feed_mm_s"].copy()
    # Per-move limits from the few distinct Limits objects in the chunk.
    L = limits
    k0 = int(lim_ids[0])
    uniform = bool((lim_ids == k0).all())

    def col(attr: str) -> np.ndarray:
        # One Limits for the whole chunk (the usual case): a broadcast view, no per-move copy.
        if uniform:
            v = np.asarray(getattr(L[k0], attr), dtype=np.float64)
            return np.broadcast_to(v, (n,) + v.shape)
        return np.array([getattr(L[k], attr) for k in range(len(L))], dtype=np.float64)[lim_ids]

    max_feed = col("max_feed_mm_s")
    max_acc = col("max_accel_mm_s2")
    acc_p = col("print_accel_mm_s2")
    acc_r = col("retract_accel_mm_s2")
    acc_t = col("travel_accel_mm_s2")
    min_f = col("min_feed_mm_s")
    min_tf = col("min_travel_feed_mm_s")
    # Firmware retraction: an E-only move of the configured length and speed.
    fw = (kind == Kind.FW_RETRACT) | (kind == Kind.FW_UNRETRACT)
    if fw.any():
        rl = col("retract_length_mm")
        rs = col("retract_speed_mm_s")
        d[fw, 3] = np.where(kind[fw] == Kind.FW_RETRACT, -rl[fw], rl[fw])
        feed[fw] = rs[fw]
        un = np.nonzero(kind == Kind.FW_UNRETRACT)[0]
        if len(un):
            d[un, 3] += col("unretract_extra_mm")[un]
            feed[un] = np.array([x.retract_speed_mm_s if x.unretract_speed_mm_s is None
                                 else x.unretract_speed_mm_s for x in L])[lim_ids[un]]
    xyz = np.sqrt(d[:, 0] ** 2 + d[:, 1] ** 2 + d[:, 2] ** 2)
    # Arcs: the path length is the arc's, its direction at each end the tangent there.
    arcs = np.nonzero(moves["arc"] != 0)[0]
    u_in = np.zeros((n, 3))
    u_out = np.zeros((n, 3))
    length = np.where(xyz > _TINY, xyz, np.abs(d[:, 3]))
    with np.errstate(invalid="ignore", divide="ignore"):
        u = d[:, :3] / np.where(xyz > _TINY, xyz, 1.0)[:, None]
    u_in[:] = u
    u_out[:] = u
    arc_geo = []
    for j in arcs.tolist():
        r = moves[j]
        rad, a0, sweep = arc_geometry(r["x0"], r["y0"], r["x1"], r["y1"], r["cx"], r["cy"],
                                      r["arc"] == 2, int(r["turns"]))
        dz = r["z1"] - r["z0"]
        la = math.hypot(abs(sweep) * rad, dz)
        length[j] = la
        arc_geo.append((j, rad, abs(sweep), dz, la))
        sgn = 1.0 if sweep > 0 else -1.0
        for uu, ang in ((u_in, a0), (u_out, a0 + sweep)):
            tx, ty = -math.sin(ang) * sgn * abs(sweep) * rad, math.cos(ang) * sgn * abs(sweep) * rad
            uu[j] = (tx / la, ty / la, dz / la)
        # Per-axis limits below use the chord components; for an arc use the full extents instead.
        d[j, 0] = d[j, 1] = la
    e_only = xyz <= _TINY
    has_e = d[:, 3] != 0
    feed = np.maximum(feed, np.where(has_e, min_f, min_tf))
    feed = np.where(feed > 0, feed, 1.0)  # no F ever given: Marlin would use its default
    feed = np.maximum(feed, MIN_BLOCK_FEED_MM_S)
    inv = 1.0 / np.where(length > 0, length, 1.0)
    frac = np.abs(d) * inv[:, None]   # axis share of the path speed
    klipper = L[0].klipper
    if klipper:
        v_nom, acc = _klipper_speed_accel(feed, frac, d, e_only, max_feed, max_acc, acc_p)
        mcr = col("min_cruise_ratio_r")
        out["mcr_accel_mm_s2"] = np.minimum(acc_p * (1.0 - mcr), acc)
        if arc_geo:
            scv = col("square_corner_velocity_mm_s")
            for j, rad, sweep, dz, la in arc_geo:
                v_nom[j] = _klipper_arc_speed(rad, sweep, dz, la, float(v_nom[j]), float(acc[j]),
                                              float(out["mcr_accel_mm_s2"][j]),
                                              float(scv[j]) ** 2 * (math.sqrt(2.0) - 1.0)
                                              / float(acc_p[j]) * float(acc[j]))
    else:
        with np.errstate(divide="ignore", invalid="ignore"):
            cap_f = np.where(frac > 0, max_feed / frac, np.inf).min(axis=1)
        v_nom = np.minimum(feed, cap_f)
        acc = np.where(e_only, acc_r, np.where(has_e, acc_p, acc_t))
        with np.errstate(divide="ignore", invalid="ignore"):
            cap_a = np.where(frac > 0, max_acc / frac, np.inf).min(axis=1)
        acc = np.minimum(acc, cap_a)
    acc = np.where(acc > 0, acc, 1.0)
    # G28 takes the profile's home_time_s; with home_time_s = 0 it is timed as a plain move to the
    # origin at the current feedrate, which is what PrusaSlicer's estimator does.
    home_t = col("home_time_s")
    home = (kind == Kind.HOME) & (home_t > 0)
    zero = (length <= _TINY) | home
    out["length_mm"] = np.where(zero, 0.0, length)
    out["v_nom_mm_s"] = v_nom
    out["accel_mm_s2"] = acc
    if home.any():
        out["fixed_s"][home] = home_t[home]
    # Signed axis speeds at entry and exit (E keeps its sign: retract vs extrude).
    v_ax_in = np.empty((n, 4))
    v_ax_out = np.empty((n, 4))
    v_ax_in[:, :3] = u_in * v_nom[:, None]
    v_ax_out[:, :3] = u_out * v_nom[:, None]
    v_ax_in[:, 3] = v_ax_out[:, 3] = d[:, 3] * inv * v_nom
    v_ax_in[e_only, :3] = v_ax_out[e_only, :3] = 0.0
    mode = L[0].mode
    if klipper:
        safe = np.zeros(n)
        e_r = d[:, 3] * inv
        out["min_time_s"] = np.where(zero, 0.0, length / v_nom)
        # toolhead.py _calc_junction_deviation: scv^2 (sqrt 2 - 1) / max_accel, times each move's accel
        jd_v2 = col("square_corner_velocity_mm_s") ** 2 * (math.sqrt(2.0) - 1.0) / acc_p * acc
        junction = klipper_junction(u_in, u_out, v_nom, 2.0 * acc * length, jd_v2, e_r, e_only, prev)
    elif mode == "jerk":
        jerk = col("jerk_mm_s")
        safe = safe_speed(v_ax_in, v_nom, jerk)
        junction = jerk_junction(v_ax_in, v_ax_out, v_nom, safe, jerk, prev)
    else:
        safe = np.zeros(n)
        if mode == "jd":
            jd = col("junction_deviation_mm")
        else:
            scv = col("square_corner_velocity_mm_s")
            # Klipper: junction_deviation = scv^2 * (sqrt(2) - 1) / max_accel.
            jd = scv ** 2 * (math.sqrt(2.0) - 1.0) / acc
        junction = jd_junction(u_in, u_out, v_nom, acc, jd, e_only, prev)
    junction[zero] = 0.0
    safe[zero] = 0.0
    out["safe_mm_s"] = np.minimum(safe, v_nom)
    out["junction_mm_s"] = np.minimum(junction, v_nom)
    # Carry the last real block to the next chunk.
    real = np.nonzero(~zero)[0]
    if len(real):
        k = real[-1]
        prev.v_axis = v_ax_out[k].copy()
        prev.unit = u_out[k].copy()
        prev.v_nom = float(v_nom[k])
        prev.safe = float(out["safe_mm_s"][k])
        prev.valid = True
        if klipper:
            prev.delta_v2 = float(2.0 * acc[k] * length[k])
            prev.jd_v2 = float(jd_v2[k])
            prev.e_r = 0.0 if e_only[k] else float(e_r[k])
            prev.kinematic = not bool(e_only[k])
    return out


def _klipper_speed_accel(feed, frac, d, e_only, max_feed, max_acc, accel):
    """Klipper's speed and acceleration of each move: toolhead.py Move() (max_velocity along the
    path, one max_accel), kinematics/cartesian.py check_move (Z: max_z_velocity and max_z_accel
    scaled by the Z share), kinematics/extruder.py check_move (E-only moves and retractions:
    max_extrude_only_velocity and max_extrude_only_accel over the E share)."""
    max_feed = np.asarray(max_feed, dtype=np.float64)
    max_acc = np.asarray(max_acc, dtype=np.float64)
    v = np.where(e_only, feed, np.minimum(feed, np.minimum(max_feed[..., 0], max_feed[..., 1])))
    a = np.where(e_only, np.inf, np.broadcast_to(accel, v.shape))
    with np.errstate(divide="ignore", invalid="ignore"):
        z = (frac[:, 2] > 0) & ~e_only
        v = np.where(z, np.minimum(v, max_feed[..., 2] / frac[:, 2]), v)
        a = np.where(z, np.minimum(a, max_acc[..., 2] / frac[:, 2]), a)
        ext = (e_only | (d[:, 3] < 0)) & (frac[:, 3] > 0)
        v = np.where(ext, np.minimum(v, max_feed[..., 3] / frac[:, 3]), v)
        a = np.where(ext, np.minimum(a, max_acc[..., 3] / frac[:, 3]), a)
    # an E-only move of zero length keeps Klipper's 99999999.9
    return v, np.where(np.isfinite(a), a, 99999999.9)



#: Klipper's [gcode_arcs] resolution default (klippy/extras/gcode_arcs.py), mm per segment.
KLIPPER_ARC_SEGMENT_MM = 1.0


def _klipper_arc_speed(rad, sweep, dz, la, v_nom, accel, mcr_accel, jd_v2) -> float:
    """The mean speed of an arc the way Klipper runs it: gcode_arcs.py planArc cuts it into
    floor(length / 1 mm) chords, each junction between them limited like any other (toolhead.py
    calc_junction: junction deviation and centripetal terms for the deflection sweep / segments),
    each chord speeding up in between to the peak the accelerations allow. The arc stays one block
    here; its nominal speed is the chords' length over their time."""
    segments = max(1.0, math.floor(la / KLIPPER_ARC_SEGMENT_MM))
    if segments < 2 or rad <= 0:
        return v_nom
    delta = sweep / segments
    chord = math.hypot(2.0 * rad * math.sin(delta / 2.0), dz / segments)
    sin_d2, cos_d2 = math.cos(delta / 2.0), math.sin(delta / 2.0)   # of the angle between chords
    if not (1.0 - sin_d2 > 0.0 and cos_d2 > 0.0):
        return v_nom
    r_jd = sin_d2 / (1.0 - sin_d2)
    v_j2 = min(v_nom ** 2, r_jd * jd_v2, 2.0 * chord * accel * 0.25 * sin_d2 / cos_d2)
    v_c2 = min(v_nom ** 2, v_j2 + chord * mcr_accel, v_j2 + chord * accel)
    vj, vc = math.sqrt(v_j2), math.sqrt(v_c2)
    ramp = (v_c2 - v_j2) / (2.0 * accel)
    t = 2.0 * ramp / ((vj + vc) * 0.5) + (chord - 2.0 * ramp) / vc
    return min(v_nom, la / (segments * t))