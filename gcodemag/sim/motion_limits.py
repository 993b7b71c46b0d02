"""The planner limits in force: the profile's, then the file's M201/M203/M204/M205/M566 and Klipper's
SET_VELOCITY_LIMIT as the profile's firmware reads them.

Units: ``_mm`` distance, ``_mm_s`` speed, ``_mm_s2`` acceleration, ``_s`` time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from ..profiles import Profile

__all__ = ["Limits", "limits_from_profile", "apply_limit_command", "LIMIT_CODES"]

_AX = "XYZE"
#: Commands that change the planner limits (Marlin, RepRapFirmware, Klipper).
LIMIT_CODES = frozenset({"M201", "M203", "M204", "M205", "M566", "SET_VELOCITY_LIMIT"})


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
    # G11 recovers retract_length_mm + unretract_extra_mm at unretract_speed_mm_s (None: the
    # retract speed); set by the file's M207/M208/SET_RETRACTION (.fwretract)
    unretract_extra_mm: float = 0.0
    unretract_speed_mm_s: float | None = None
    # Klipper only (None / False elsewhere): toolhead.py minimum_cruise_ratio, and whether
    # SET_VELOCITY_LIMIT ACCEL_TO_DECEL still sets it (Klipper before commit 3ef760c18, 2025-08-04).
    min_cruise_ratio_r: float | None = None
    accel_to_decel: bool = False

    @property
    def klipper(self) -> bool:
        return self.min_cruise_ratio_r is not None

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
    if profile.firmware == "klipper":
        return _klipper_limits(p)
    return _marlin_limits(p)


def _klipper_limits(p) -> Limits:
    """Klipper (klippy/toolhead.py, kinematics/extruder.py) has one max_accel for every XYZ move
    (print_accel_mm_s2 here; M204 and SET_VELOCITY_LIMIT ACCEL change it), one max_velocity along
    the path (max_feedrate_mm_s x/y), per-axis limits for Z only (max_z_velocity, max_z_accel) and
    for the extruder's E-only moves (max_extrude_only_velocity/accel: max_feedrate_mm_s.e,
    max_accel_mm_s2.e)."""
    lim = _marlin_limits(p)
    accel = lim.print_accel_mm_s2
    scv = lim.square_corner_velocity_mm_s
    return replace(lim, travel_accel_mm_s2=accel, retract_accel_mm_s2=lim.max_accel_mm_s2[3],
                   square_corner_velocity_mm_s=5.0 if scv is None else scv,  # toolhead.py default
                   min_cruise_ratio_r=float(p.get("minimum_cruise_ratio_r", 0.5)),
                   accel_to_decel=bool(p.get("accel_to_decel", False)))


def _marlin_limits(p) -> Limits:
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


def number(words: dict[str, str], letter: str) -> float | None:
    v = words.get(letter)
    if v is None or v == "":
        return None
    try:
        return float(v)
    except ValueError:
        return None


def klipper_params(raw: str) -> dict[str, float]:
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
    if firmware == "klipper":
        return _klipper_command(lim, code, words, raw)
    rrf = firmware == "reprapfirmware"
    if code == "M201":
        acc = list(lim.max_accel_mm_s2)
        for k, a in enumerate(_AX):
            v = number(words, a)
            if v is not None and v > 0:
                acc[k] = v
        return replace(lim, max_accel_mm_s2=tuple(acc))
    if code == "M203":
        feed = list(lim.max_feed_mm_s)
        scale = 1 / 60.0 if rrf else 1.0  # RepRapFirmware takes mm/min, Marlin and Klipper mm/s
        for k, a in enumerate(_AX):
            v = number(words, a)
            if v is not None and v > 0:
                feed[k] = v * scale
        return replace(lim, max_feed_mm_s=tuple(feed))
    if code == "M204":
        kw = {}
        s = number(words, "S")
        if s is not None and s > 0:
            kw["print_accel_mm_s2"] = kw["travel_accel_mm_s2"] = s
        p = number(words, "P")
        if p is not None and p > 0:
            kw["print_accel_mm_s2"] = p
        r = number(words, "R")
        if r is not None and r > 0 and not rrf:
            kw["retract_accel_mm_s2"] = r
        t = number(words, "T")
        if t is not None and t > 0:
            kw["travel_accel_mm_s2"] = t
        return replace(lim, **kw)
    if code == "M205" and not rrf:
        kw = {}
        if lim.jerk_mm_s is not None:
            jerk = list(lim.jerk_mm_s)
            for k, a in enumerate(_AX):
                v = number(words, a)
                if v is not None and v >= 0:
                    jerk[k] = v
            kw["jerk_mm_s"] = tuple(jerk)
        s = number(words, "S")
        if s is not None:
            kw["min_feed_mm_s"] = s
        t = number(words, "T")
        if t is not None:
            kw["min_travel_feed_mm_s"] = t
        b = number(words, "B")
        if b is not None:
            kw["min_segment_time_s"] = b * 1e-6
        j = number(words, "J")
        # Marlin (gcode/config/M200-M205.cpp): `if (WITHIN(junc_dev, 0.01f, 0.3f)) ... else
        # SERIAL_ERROR_MSG("?J out of range (0.01 to 0.3)")`: the value in force stays.
        if j is not None and lim.junction_deviation_mm is not None and 0.01 <= j <= 0.3:
            kw["junction_deviation_mm"] = j
        return replace(lim, **kw)
    if code == "M566" and lim.jerk_mm_s is not None:
        jerk = list(lim.jerk_mm_s)
        for k, a in enumerate(_AX):
            v = number(words, a)
            if v is not None and v >= 0:
                jerk[k] = v / 60.0  # RepRapFirmware: mm/min
        return replace(lim, jerk_mm_s=tuple(jerk))
    if code == "SET_VELOCITY_LIMIT" and not lim.klipper:
        prm = klipper_params(raw)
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



def _klipper_command(lim: Limits, code: str, words: dict[str, str], raw: str) -> Limits:
    """Klipper's reading (klippy/toolhead.py, commit 84104bbb, 2026-08): M204 and SET_VELOCITY_LIMIT
    set the one max_accel; M201/M203/M205/M566 are not Klipper commands ("Unknown command") and change
    nothing. A parameter out of range makes Klipper reject the whole command (gcmd.get_float raises
    before set_max_velocities)."""
    if code == "M204":
        # cmd_M204: S alone; else min(P, T), and both are needed ("Invalid M204 command").
        s = number(words, "S")
        if s is not None:
            accel = s
        else:
            p, t = number(words, "P"), number(words, "T")
            if p is None or t is None or p <= 0 or t <= 0:
                return lim
            accel = min(p, t)
        if not accel > 0:
            return lim
        return replace(lim, print_accel_mm_s2=accel, travel_accel_mm_s2=accel)
    if code != "SET_VELOCITY_LIMIT":
        return lim
    prm = klipper_params(raw)
    v, a = prm.get("VELOCITY"), prm.get("ACCEL")
    scv, mcr = prm.get("SQUARE_CORNER_VELOCITY"), prm.get("MINIMUM_CRUISE_RATIO")
    if ((v is not None and not v > 0) or (a is not None and not a > 0)
            or (scv is not None and not scv >= 0) or (mcr is not None and not 0 <= mcr < 1)):
        return lim
    atd = prm.get("ACCEL_TO_DECEL")
    if mcr is None and atd is not None and lim.accel_to_decel and atd > 0:
        # Klipper before 3ef760c18: minimum_cruise_ratio = 1 - min(1, ACCEL_TO_DECEL / max_accel).
        mcr = 1.0 - min(1.0, atd / (a if a is not None else lim.print_accel_mm_s2))
    kw: dict = {}
    if v is not None:
        f = list(lim.max_feed_mm_s)
        f[0] = f[1] = v
        kw["max_feed_mm_s"] = tuple(f)
    if a is not None:
        kw["print_accel_mm_s2"] = kw["travel_accel_mm_s2"] = a
    if scv is not None:
        kw["square_corner_velocity_mm_s"] = scv
    if mcr is not None:
        kw["min_cruise_ratio_r"] = mcr
    return replace(lim, **kw) if kw else lim
