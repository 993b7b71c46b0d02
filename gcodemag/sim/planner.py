"""Motion timing the way Marlin's planner does it: trapezoids, jerk or junction deviation, look-ahead.

Units: ``_mm`` distance, ``_mm_s`` speed, ``_mm_s2`` acceleration, ``_s`` time, ``_r`` a ratio.

The planner works in two stages, both vectorised with numpy:

1. :func:`block_statics` (per chunk of moves): length, nominal speed (feedrate clamped by the per-axis
   limits and the minimum feedrates), acceleration by move type clamped per axis, the speed the block
   may start at from rest ("safe" speed, classic jerk) and the junction limit with the previous block
   (Marlin's classic jerk, junction deviation or Klipper's square corner velocity).
2. :class:`StreamPlanner` (chunk by chunk; :func:`plan` for one array): Marlin's reverse and forward passes, bounded by the planner
   buffer (a block must be able to stop by the end of the last block in the buffer) and cut at the
   points where the firmware drains the buffer (M400, G4, stop-synchronised coil commands, G28).
   Both passes are min-plus recurrences on squared speeds,
   ``w[i] = min(c[i], w[i+1] + 2 a[i] L[i])``, which a prefix sum turns into a cumulative minimum.
   Then each block's trapezoid gives its duration.

What is left out: stepper quantisation, S-curve, input shaping, linear advance, the acceleration and
jerk of the E axis on combined moves beyond the per-axis limits Marlin applies.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from ..gcode.moves import Kind
from ..profiles import Profile
from ..gcode.arcs import arc_geometry

__all__ = ["Limits", "limits_from_profile", "apply_limit_command", "block_statics", "plan",
           "trapezoid_times", "distance_at", "STATIC_DTYPE", "LIMIT_CODES"]

_AX = "XYZE"
#: Commands that change the planner limits (Marlin, RepRapFirmware, Klipper).
LIMIT_CODES = frozenset({"M201", "M203", "M204", "M205", "M566", "SET_VELOCITY_LIMIT"})
_TINY = 1e-9
MIN_PLANNER_SPEED_MM_S = 0.05  # Marlin's MINIMUM_PLANNER_SPEED
# Marlin floors every block's step rate at MINIMAL_STEP_RATE (120 steps/s, module/planner.h): at
# 10,000 steps/mm, more than any axis has, that is 0.012 mm/s. Below this floor no printer moves,
# and a feed such as F0.000...1 cannot make a time infinite (a sum of 1e307 s moves overflows).
MIN_BLOCK_FEED_MM_S = 0.01


@dataclass(frozen=True, slots=True)
class Limits:
    """Planner limits in force (profile values, then M201/M203/M204/M205/M566 as found)."""

    max_feed_mm_s: tuple[float, float, float, float]
    max_accel_mm_s2: tuple[float, float, float, float]
    print_accel_mm_s2: float
    retract_accel_mm_s2: float
    travel_accel_mm_s2: float
    jerk_mm_s: tuple[float, float, float, float] | None
    junction_deviation_mm: float | None
    square_corner_velocity_mm_s: float | None
    min_feed_mm_s: float
    min_travel_feed_mm_s: float
    min_segment_time_s: float
    planner_blocks: int
    retract_length_mm: float
    retract_speed_mm_s: float
    home_time_s: float

    @property
    def mode(self) -> str:
        """"scv" (Klipper) > "jd" (junction deviation) > "jerk", as the profile says."""
        if self.square_corner_velocity_mm_s is not None:
            return "scv"
        if self.junction_deviation_mm is not None:
            return "jd"
        return "jerk"


def _axes(d, default: float = math.inf) -> tuple[float, float, float, float]:
    return tuple(float(d.get(a, d.get(a.upper(), default))) for a in "xyze")  # type: ignore[return-value]


def limits_from_profile(profile: Profile) -> Limits:
    p = profile["planner"]
    jerk = p.get("jerk_mm_s")
    return Limits(
        max_feed_mm_s=_axes(p["max_feedrate_mm_s"]),
        max_accel_mm_s2=_axes(p["max_accel_mm_s2"]),
        print_accel_mm_s2=float(p["print_accel_mm_s2"]),
        retract_accel_mm_s2=float(p["retract_accel_mm_s2"]),
        travel_accel_mm_s2=float(p["travel_accel_mm_s2"]),
        jerk_mm_s=_axes(jerk, 0.0) if jerk else None,
        junction_deviation_mm=(float(p["junction_deviation_mm"])
                               if p.get("junction_deviation_mm") is not None else None),
        square_corner_velocity_mm_s=(float(p["square_corner_velocity_mm_s"])
                                     if p.get("square_corner_velocity_mm_s") is not None else None),
        min_feed_mm_s=float(p.get("min_feedrate_mm_s", 0.0)),
        min_travel_feed_mm_s=float(p.get("min_travel_feedrate_mm_s", 0.0)),
        min_segment_time_s=float(p.get("min_segment_time_s", 0.0)),
        planner_blocks=int(p.get("planner_blocks", 16)),
        retract_length_mm=float(p.get("retract_length_mm", 0.8)),
        retract_speed_mm_s=float(p.get("retract_speed_mm_s", 35.0)),
        home_time_s=float(p.get("home_time_s", 15.0)),
    )


def _num(words: dict[str, str], letter: str) -> float | None:
    v = words.get(letter)
    if v is None or v == "":
        return None
    try:
        return float(v)
    except ValueError:
        return None


def _klipper_params(raw: str) -> dict[str, float]:
    out = {}
    semi = raw.find(";")
    for tok in (raw[:semi] if semi >= 0 else raw).split()[1:]:
        key, sep, val = tok.partition("=")
        if sep:
            try:
                out[key.upper()] = float(val)
            except ValueError:
                continue
    return out


def apply_limit_command(lim: Limits, code: str, words: dict[str, str], raw: str,
                        firmware: str) -> Limits:
    """The limits after one M201/M203/M204/M205/M566/SET_VELOCITY_LIMIT, as ``firmware`` reads it."""
    rrf = firmware == "reprapfirmware"
    if code == "M201":
        acc = list(lim.max_accel_mm_s2)
        for k, a in enumerate(_AX):
            v = _num(words, a)
            if v is not None and v > 0:
                acc[k] = v
        return replace(lim, max_accel_mm_s2=tuple(acc))
    if code == "M203":
        feed = list(lim.max_feed_mm_s)
        scale = 1 / 60.0 if rrf else 1.0  # RepRapFirmware takes mm/min, Marlin and Klipper mm/s
        for k, a in enumerate(_AX):
            v = _num(words, a)
            if v is not None and v > 0:
                feed[k] = v * scale
        return replace(lim, max_feed_mm_s=tuple(feed))
    if code == "M204":
        kw = {}
        s = _num(words, "S")
        if s is not None and s > 0:
            kw["print_accel_mm_s2"] = kw["travel_accel_mm_s2"] = s
        p = _num(words, "P")
        if p is not None and p > 0:
            kw["print_accel_mm_s2"] = p
        r = _num(words, "R")
        if r is not None and r > 0 and not rrf:
            kw["retract_accel_mm_s2"] = r
        t = _num(words, "T")
        if t is not None and t > 0:
            kw["travel_accel_mm_s2"] = t
        return replace(lim, **kw)
    if code == "M205" and not rrf:
        kw = {}
        if lim.jerk_mm_s is not None:
            jerk = list(lim.jerk_mm_s)
            for k, a in enumerate(_AX):
                v = _num(words, a)
                if v is not None and v >= 0:
                    jerk[k] = v
            kw["jerk_mm_s"] = tuple(jerk)
        s = _num(words, "S")
        if s is not None:
            kw["min_feed_mm_s"] = s
        t = _num(words, "T")
        if t is not None:
            kw["min_travel_feed_mm_s"] = t
        b = _num(words, "B")
        if b is not None:
            kw["min_segment_time_s"] = b * 1e-6
        j = _num(words, "J")
        # Marlin (gcode/config/M200-M205.cpp): `if (WITHIN(junc_dev, 0.01f, 0.3f)) ... else
        # SERIAL_ERROR_MSG("?J out of range (0.01 to 0.3)")`: the value in force stays.
        if j is not None and lim.junction_deviation_mm is not None and 0.01 <= j <= 0.3:
            kw["junction_deviation_mm"] = j
        return replace(lim, **kw)
    if code == "M566" and lim.jerk_mm_s is not None:
        jerk = list(lim.jerk_mm_s)
        for k, a in enumerate(_AX):
            v = _num(words, a)
            if v is not None and v >= 0:
                jerk[k] = v / 60.0  # RepRapFirmware: mm/min
        return replace(lim, jerk_mm_s=tuple(jerk))
    if code == "SET_VELOCITY_LIMIT":
        prm = _klipper_params(raw)
        kw = {}
        if "VELOCITY" in prm:
            f = list(lim.max_feed_mm_s)
            f[0] = f[1] = prm["VELOCITY"]
            kw["max_feed_mm_s"] = tuple(f)
        if "ACCEL" in prm:
            kw["print_accel_mm_s2"] = kw["travel_accel_mm_s2"] = prm["ACCEL"]
        if "SQUARE_CORNER_VELOCITY" in prm and lim.square_corner_velocity_mm_s is not None:
            kw["square_corner_velocity_mm_s"] = prm["SQUARE_CORNER_VELOCITY"]
        return replace(lim, **kw)
    return lim


#: What the look-ahead needs of each block (one row per move record).
STATIC_DTYPE = np.dtype([
    ("length_mm", np.float64),     # path length (|E| for E-only moves)
    ("v_nom_mm_s", np.float64),    # nominal (cruise) speed
    ("accel_mm_s2", np.float64),
    ("safe_mm_s", np.float64),     # speed the block may start at from rest / stop from
    ("junction_mm_s", np.float64),  # limit of the speed at the junction with the previous block
    ("fixed_s", np.float64),       # duration of a block with a fixed time (G28), else 0
])


@dataclass(slots=True)
class _Prev:
    """The previous block, carried between chunks for the junction computation."""

    v_axis: np.ndarray      # (4,) signed axis speeds at its exit, mm/s
    unit: np.ndarray        # (3,) exit direction (XYZ)
    v_nom: float
    safe: float
    valid: bool


def new_prev() -> _Prev:
    return _Prev(np.zeros(4), np.zeros(3), 0.0, 0.0, False)


def block_statics(moves: np.ndarray, lim_ids: np.ndarray, limits: list[Limits],
                  prev: _Prev) -> np.ndarray:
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
    for j in arcs.tolist():
        r = moves[j]
        rad, a0, sweep = arc_geometry(r["x0"], r["y0"], r["x1"], r["y1"], r["cx"], r["cy"],
                                      r["arc"] == 2, int(r["turns"]))
        dz = r["z1"] - r["z0"]
        la = math.hypot(abs(sweep) * rad, dz)
        length[j] = la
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
    if mode == "jerk":
        jerk = col("jerk_mm_s")
        safe = _safe_speed(v_ax_in, v_nom, jerk)
        junction = _jerk_junction(v_ax_in, v_ax_out, v_nom, safe, jerk, prev)
    else:
        safe = np.zeros(n)
        if mode == "jd":
            jd = col("junction_deviation_mm")
        else:
            scv = col("square_corner_velocity_mm_s")
            # Klipper: junction_deviation = scv^2 * (sqrt(2) - 1) / max_accel.
            jd = scv ** 2 * (math.sqrt(2.0) - 1.0) / acc
        junction = _jd_junction(u_in, u_out, v_nom, acc, jd, e_only, prev)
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
    return out


def _safe_speed(v_ax: np.ndarray, v_nom: np.ndarray, jerk: np.ndarray) -> np.ndarray:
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


def _jerk_junction(v_in, v_out, v_nom, safe, jerk, prev: _Prev) -> np.ndarray:
    """Marlin 1.1 / PrusaSlicer classic-jerk junction speed between each block and the one before."""
    n = len(v_nom)
    pv = np.empty((n, 4))
    pv[1:] = v_out[:-1]
    pv[0] = prev.v_axis
    p_nom = np.empty(n)
    p_nom[1:] = v_nom[:-1]
    p_nom[0] = prev.v_nom if prev.valid else 0.0
    p_safe = np.empty(n)
    p_safe[1:] = safe[:-1]
    p_safe[0] = prev.safe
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


def _jd_junction(u_in, u_out, v_nom, acc, jd, e_only, prev: _Prev) -> np.ndarray:
    """Marlin 2 junction deviation: v^2 = a * jd * sin(theta/2) / (1 - sin(theta/2))."""
    n = len(v_nom)
    pu = np.empty((n, 3))
    pu[1:] = u_out[:-1]
    pu[0] = prev.unit
    p_nom = np.empty(n)
    p_nom[1:] = v_nom[:-1]
    p_nom[0] = prev.v_nom if prev.valid else 0.0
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


def _seg_cummin(values: np.ndarray, seg: np.ndarray, reverse: bool) -> np.ndarray:
    """Cumulative minimum restarted at each segment (``seg`` non-decreasing ids).

    An offset per segment keeps the segments apart in one ``np.minimum.accumulate``; where the offsets
    would cost precision the work is done in groups of segments.
    """
    n = len(values)
    if n == 0:
        return values.copy()
    finite = values[np.isfinite(values)]
    span = (float(finite.max() - finite.min()) if len(finite) else 0.0) * 2.0 + 1.0
    group = max(1, int(1e12 / span))  # offsets up to ~1e12 keep ~1e-4 absolute precision
    out = np.empty(n)
    starts = np.searchsorted(seg, np.arange(seg[0], seg[-1] + 1, group))
    ends = list(starts[1:]) + [n]
    for a, b in zip(starts.tolist(), ends):
        v = values[a:b]
        s = (seg[a:b] - seg[a]).astype(np.float64)
        if reverse:
            off = s * span
            out[a:b] = np.minimum.accumulate((v + off)[::-1])[::-1] - off
        else:
            off = (s[-1] - s) * span
            out[a:b] = np.minimum.accumulate(v + off) - off
    return out


def plan(st: np.ndarray, drain_before: np.ndarray, blocks: int, slowdown_s: float = 0.0
         ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Look-ahead over a whole array of blocks (:class:`StreamPlanner` fed once).

    Parameters
    ----------
    st : (n,) STATIC_DTYPE
    drain_before : (n,) bool, True where the firmware empties the planner before the move
        (the block before slows to a stop, this one starts from its safe speed)
    blocks : planner buffer length (look-ahead horizon)
    slowdown_s : Marlin's MIN_SEGMENT_TIME; applied to the blocks queued while the buffer refills
        after a drain (2 .. blocks/2 - 1 blocks in the queue), where Marlin's SLOWDOWN acts

    Returns
    -------
    v_in, v_out, v_nom : (n,) float, entry, exit and (possibly slowed) nominal speeds, mm/s
    """
    sp = StreamPlanner(blocks, slowdown_s)
    a = sp.feed(st, np.asarray(drain_before, dtype=bool))
    b = sp.finish()
    return tuple(np.concatenate([x, y]) for x, y in zip(a[:3], b[:3]))  # type: ignore[return-value]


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


class StreamPlanner:
    """:func:`plan` chunk by chunk, with bounded state: the same look-ahead, exact.

    Feed the blocks' statics in file order with their ``drain_before`` flags; each :meth:`feed` returns
    the blocks whose speeds are final, :meth:`finish` the rest. A block is final once everything that
    can still change it is known: its segment (the blocks up to the next drain or zero-length block)
    is closed, or its reverse-pass value is at most what any later block could give. Later blocks ``j``
    contribute ``J[j] + P[j] >= P[j]`` (P the running sum of ``2 a L``), so the blocks whose reverse
    minimum is already below ``P`` at the first block without a final horizon cannot change; in
    practice a block is final about ``planner_blocks`` blocks later. The forward pass carries one value
    (the entry speed the previous block allows) and the slow-down its position in the segment.

    Returns from :meth:`feed` / :meth:`finish`: ``(v_in, v_out, v_nom, dur_s)`` of the newly final blocks
    (``dur_s`` the trapezoid time plus the block's fixed time).
    """

    def __init__(self, blocks: int, slowdown_s: float = 0.0):
        self.blocks = int(blocks)
        self.slowdown_s = float(slowdown_s)
        self._st = np.zeros(0, dtype=STATIC_DTYPE)
        self._drain = np.zeros(0, dtype=bool)
        self._slow = np.zeros(0)
        self._started = False       # a block was ever fed (the first one is a cut)
        self._prev_moving = True    # moving flag of the block before the pending ones
        self._carry = math.inf      # forward-pass cap on entry^2 of the first pending block
        self._pos0 = 0              # position of the first pending block in its segment

    @property
    def pending(self) -> int:
        return len(self._st)

    def feed(self, st: np.ndarray, drain_before: np.ndarray, slowdown_s=None):
        """``slowdown_s``: per-block MIN_SEGMENT_TIME (the limits in force), else the constructor's."""
        if len(st):
            sl = (np.full(len(st), self.slowdown_s) if slowdown_s is None
                  else np.broadcast_to(np.asarray(slowdown_s, dtype=np.float64), (len(st),)))
            self._st = np.concatenate([self._st, st]) if len(self._st) else st
            self._drain = (np.concatenate([self._drain, drain_before]) if len(self._drain)
                           else np.asarray(drain_before, dtype=bool))
            self._slow = np.concatenate([self._slow, sl]) if len(self._slow) else np.array(sl)
        return self._run(final=False)

    def finish(self):
        return self._run(final=True)

    def _run(self, final: bool):
        st = self._st
        n = len(st)
        if n == 0:
            return np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0)
        blocks = self.blocks
        L = st["length_mm"]
        a = st["accel_mm_s2"]
        v_nom = st["v_nom_mm_s"].copy()
        safe = st["safe_mm_s"].copy()
        moving = L > 0
        cut = self._drain.copy()
        cut[0] |= not self._prev_moving
        cut[1:] |= ~moving[:-1]
        cut |= ~moving
        if not self._started:
            cut[0] = True
        seg = np.cumsum(cut)               # 0: the segment continued from before (if cut[0] is False)
        seg_start = np.concatenate([[0], np.nonzero(cut)[0]]) if not cut[0] else np.nonzero(cut)[0]
        if cut[0]:
            seg = seg - 1
        idx = np.arange(n)
        pos = idx - seg_start[seg]
        if not cut[0]:
            pos = np.where(seg == 0, pos + self._pos0, pos)
        slow_s = self._slow
        if (slow_s > 0).any():
            slow = (pos > 1) & (pos < blocks // 2) & moving
            t_seg = np.where(moving, L / np.maximum(v_nom, _TINY), 0.0)
            need = slow & (t_seg < slow_s)
            if need.any():
                q = pos[need].astype(np.float64)
                t_new = t_seg[need] + 2.0 * (slow_s[need] - t_seg[need]) / q
                v_nom[need] = L[need] / t_new
                safe = np.minimum(safe, v_nom)
        junction = np.minimum(st["junction_mm_s"], v_nom)
        start_v = np.where(cut, safe, junction)
        J = start_v ** 2
        dd = 2.0 * a * L
        Pg = np.concatenate([[0.0], np.cumsum(dd)])
        P = Pg[:-1] - Pg[seg_start[seg]]
        n_seg = len(seg_start)
        open_start = int(seg_start[-1])
        # Last block of each segment; the last segment is open unless this is the end of the file.
        seg_last = np.append(seg_start[1:] - 1, n - 1)
        if final:
            valid_end = n
        else:
            valid_end = max(open_start, min(n - blocks + 1, n - 1))
        j_end = np.minimum(idx + blocks - 1, seg_last[seg])
        horizon = MIN_PLANNER_SPEED_MM_S ** 2 + (Pg[j_end + 1] - Pg[idx])
        J = np.minimum(J, horizon)
        last = np.zeros(n, dtype=bool)
        last[seg_last[:-1]] = True
        if final:
            last[n - 1] = True
        end_v2 = np.where(last, MIN_PLANNER_SPEED_MM_S ** 2, np.inf)
        Jp = np.where(last, np.minimum(J, end_v2 + dd), J)
        m = valid_end                      # blocks [0, m) have their final horizon
        X = Jp[:m] + P[:m]
        R = _seg_cummin(X, seg[:m], reverse=True) if m else X
        if final:
            f = n
        else:
            # Closed segments are final; in the open one, the blocks whose reverse minimum no later
            # block can lower (later blocks give at least P at the first block without a final horizon).
            f = open_start
            if m > open_start:
                bound = Pg[m] - Pg[open_start]
                over = np.nonzero(R[open_start:m] > bound)[0]
                f_rev = open_start + (int(over[0]) if len(over) else m - open_start)
                f = max(open_start, f_rev - 1)   # v_out needs the next block's entry speed
                if f_rev <= open_start:
                    f = open_start
        k = max(f, 0)
        kk = min(k + 1, m)  # one more block for the exit speed of block k - 1
        B = R[:kk] - 2.0 * P[:kk]
        if not cut[0] and kk:
            B[0] = min(B[0], self._carry)
        F = _seg_cummin(B, seg[:kk], reverse=False) if kk else B
        F = F + P[:kk]
        Fc = np.maximum(F, 0.0)
        v_in = np.sqrt(Fc[:k])
        exit2 = np.empty(k)
        if k:
            exit2[:-1] = Fc[1:k]
            exit2[-1] = Fc[k] if kk > k else 0.0
        exit2 = np.where(last[:k], np.minimum(Fc[:k] + dd[:k], end_v2[:k]), exit2)
        v_out = np.sqrt(np.maximum(exit2, 0.0))
        vn = v_nom[:k]
        v_in = np.minimum(v_in, vn)
        v_out = np.minimum(v_out, vn)
        dur = trapezoid_times(L[:k], a[:k], v_in, v_out, vn) + st["fixed_s"][:k]
        if k:
            self._started = True
            self._prev_moving = bool(moving[k - 1])
            if k < n and not cut[k]:
                self._carry = float(F[k - 1] + dd[k - 1])
                self._pos0 = int(pos[k])
            else:
                self._carry = math.inf
                self._pos0 = 0
            self._st = st[k:].copy()
            self._drain = self._drain[k:].copy()
            self._slow = self._slow[k:].copy()
        del n_seg
        return v_in, v_out, vn, dur
