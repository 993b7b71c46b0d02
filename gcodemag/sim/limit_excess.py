"""The file's motion limits that exceed the profile's: a file sliced for another printer.

Slicers write their machine limits into the file (M201/M203/M204/M205, M566 for RepRapFirmware,
SET_VELOCITY_LIMIT for Klipper). What the firmware does with them decides the estimate:

- Marlin (gcode/config/M200-M205.cpp): M201/M203/M204/M205 set the values as given. Only a build with
  LIMITED_MAX_ACCEL_EDITING / LIMITED_MAX_FR_EDITING / LIMITED_JERK_EDITING (Configuration_adv.h, off
  by default) clamps them to MAX_ACCEL_EDIT_VALUES etc. (planner.cpp set_max_acceleration,
  set_max_feedrate, set_max_jerk), so the estimate uses the file's values.
- Klipper (klippy/toolhead.py cmd_SET_VELOCITY_LIMIT, cmd_M204): applied as given, never clamped to
  printer.cfg; M201/M203/M205 are not Klipper commands and change nothing.
- RepRapFirmware: M201/M203/M204/M566 applied; M205 is not its jerk command.

Which values were applied is :mod:`.motion_limits`' business; here each asked value is compared with
the profile's, and the value in force after the command is what the estimate used.
"""

from __future__ import annotations

from .motion_limits import Limits, klipper_params, number

__all__ = ["LimitExcess"]

_AXES = "XYZE"


def _asked(code: str, words: dict[str, str], raw: str, firmware: str) -> list[tuple[str, str, int | None, float]]:
    """(name, Limits attribute, axis or None, value) of every limit the command asks for."""
    out = []
    rrf = firmware == "reprapfirmware"
    if code in ("M201", "M203", "M205", "M566"):
        attr = {"M201": "max_accel_mm_s2", "M203": "max_feed_mm_s", "M205": "jerk_mm_s",
                "M566": "jerk_mm_s"}[code]
        scale = 1 / 60.0 if (code == "M566" or (code == "M203" and rrf)) else 1.0
        for k, a in enumerate(_AXES):
            v = number(words, a)
            if v is not None and v > 0:
                out.append((f"{attr}.{a.lower()}", attr, k, v * scale))
        if code == "M205":
            j = number(words, "J")
            if j is not None:
                out.append(("junction_deviation_mm", "junction_deviation_mm", None, j))
    elif code == "M204":
        for letter, attrs in (("S", ("print_accel_mm_s2", "travel_accel_mm_s2")), ("P", ("print_accel_mm_s2",)),
                              ("T", ("travel_accel_mm_s2",)), ("R", ("retract_accel_mm_s2",))):
            v = number(words, letter)
            if v is not None and v > 0:
                out.extend((f"{attr} (M204 {letter})", attr, None, v) for attr in attrs)
    elif code == "SET_VELOCITY_LIMIT":
        prm = klipper_params(raw)
        if "VELOCITY" in prm:
            out += [("max_feed_mm_s.x (VELOCITY)", "max_feed_mm_s", 0, prm["VELOCITY"]),
                    ("max_feed_mm_s.y (VELOCITY)", "max_feed_mm_s", 1, prm["VELOCITY"])]
        if "ACCEL" in prm:
            out += [("print_accel_mm_s2 (ACCEL)", "print_accel_mm_s2", None, prm["ACCEL"])]
        if "SQUARE_CORNER_VELOCITY" in prm:
            out.append(("square_corner_velocity_mm_s", "square_corner_velocity_mm_s", None,
                        prm["SQUARE_CORNER_VELOCITY"]))
    return out


def _value(lim: Limits, attr: str, axis: int | None) -> float | None:
    v = getattr(lim, attr)
    if v is None:
        return None
    return float(v[axis]) if axis is not None else float(v)


class LimitExcess:
    """Feed every limit command with the limits in force after it (:meth:`note`); :meth:`rows` lists
    each limit the file asked above the profile: first line, the most it asked, the profile's value
    and the value the estimate used there."""

    def __init__(self, profile_limits: Limits, firmware: str):
        self.base = profile_limits
        self.firmware = firmware
        self._rows: dict[str, dict] = {}

    def note(self, line: int, code: str, words: dict[str, str], raw: str, used: Limits) -> None:
        for name, attr, axis, v in _asked(code, words, raw, self.firmware):
            prof = _value(self.base, attr, axis)
            if prof is None or not v > prof * (1 + 1e-9):
                continue
            row = self._rows.get(name)
            if row is None:
                self._rows[name] = {"limit": name, "line": line, "file": v, "profile": prof,
                                    "used": _value(used, attr, axis)}
            elif v > row["file"]:
                row["file"], row["used"] = v, _value(used, attr, axis)

    def rows(self) -> list[dict]:
        return list(self._rows.values())


def excess_warning(rows: list[dict]) -> str:
    """One warning line for the report."""
    def g(v):
        return "n/a" if v is None else f"{v:g}"
    parts = [f"{r['limit']} {g(r['file'])} (line {r['line']}; profile {g(r['profile'])}, estimate used "
             f"{g(r['used'])})" for r in rows]
    return ("the file's motion limits exceed the profile's (sliced for another printer?): "
            + "; ".join(parts))
