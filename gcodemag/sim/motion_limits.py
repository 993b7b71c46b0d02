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

