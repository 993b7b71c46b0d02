"""Firmware retraction settings read from the file: what a ``G10``/``G11`` retracts and recovers
after ``M207``/``M208`` (Marlin, RepRapFirmware) or ``SET_RETRACTION`` (Klipper).

- Marlin (``Marlin/src/feature/fwretract.cpp``, ``FWRetract::M207``/``M208``/``retract``): ``M207 S``
  length, ``F`` speed (mm/min); ``M208 S`` extra length recovered on top of the retracted one, ``F``
  recover speed (mm/min). ``G11`` recovers length + extra.
- RepRapFirmware 3 (``src/Tools/Tool.cpp``, ``Tool::SetFirmwareRetraction``): ``M207 S`` length,
  ``R`` extra recovered, ``F`` both speeds and then ``T`` the recover speed (mm/min); no M208.
- Klipper (``klippy/extras/firmware_retraction.py``): ``SET_RETRACTION RETRACT_LENGTH=
  RETRACT_SPEED= UNRETRACT_EXTRA_LENGTH= UNRETRACT_SPEED=`` (mm, mm/s).

The Z lift (``M207 Z``) is not modelled: the profile's retraction has none either.
"""

from __future__ import annotations

from dataclasses import replace

from .motion_limits import Limits, klipper_params, number

__all__ = ["RETRACTION_CODES", "apply_retraction_command"]

RETRACTION_CODES = frozenset({"M207", "M208", "SET_RETRACTION"})


def apply_retraction_command(limits: Limits, code: str, words: dict[str, str], raw: str,
                             firmware: str) -> Limits:
    """The limits after one M207/M208/SET_RETRACTION, as ``firmware`` reads it (others: unchanged)."""
    kw: dict[str, float] = {}
    if code == "SET_RETRACTION":
        if firmware != "klipper":
            return limits
        prm = klipper_params(raw)
        for key, field, lo in (("RETRACT_LENGTH", "retract_length_mm", 0.0),
                               ("RETRACT_SPEED", "retract_speed_mm_s", 1e-9),
                               ("UNRETRACT_EXTRA_LENGTH", "unretract_extra_mm", 0.0),
                               ("UNRETRACT_SPEED", "unretract_speed_mm_s", 1e-9)):
            if key in prm and prm[key] >= lo:
                kw[field] = prm[key]
        return replace(limits, **kw) if kw else limits
    if firmware == "klipper":
        return limits    # Klipper has no M207/M208
    s, f = number(words, "S"), number(words, "F")
    if code == "M207" and firmware == "reprapfirmware":
        # RRF (src/Tools/Tool.cpp, Tool::SetFirmwareRetraction): S, then R >= -S; F sets both
        # speeds, then T the recover speed; speeds at least 60 mm/min.
        length = max(s, 0.0) if s is not None else limits.retract_length_mm
        if s is not None:
            kw["retract_length_mm"] = length
        r, t = number(words, "R"), number(words, "T")
        if r is not None:
            kw["unretract_extra_mm"] = max(r, -length)
        if f is not None:
            kw["retract_speed_mm_s"] = kw["unretract_speed_mm_s"] = max(f, 60.0) / 60.0
        if t is not None:
            kw["unretract_speed_mm_s"] = max(t, 60.0) / 60.0
    elif code == "M207" and firmware == "marlin":
        if s is not None:
            kw["retract_length_mm"] = s
        if f is not None:
            kw["retract_speed_mm_s"] = f / 60.0
            if limits.unretract_speed_mm_s is None:
                # Marlin's recover speed is its own setting (M208 F): it keeps the profile's.
                kw["unretract_speed_mm_s"] = limits.retract_speed_mm_s
    elif code == "M208" and firmware == "marlin":
        if s is not None:
            kw["unretract_extra_mm"] = s
        if f is not None:
            kw["unretract_speed_mm_s"] = f / 60.0
    return replace(limits, **kw) if kw else limits
