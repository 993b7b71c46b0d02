"""The profile schema: every section and key a profile may hold, their types, defaults, bounds and
checks.

:data:`SCHEMA` documents the profile format (section -> key -> type, default, help) and
:data:`BOUNDS` the numeric ranges, in Klipper's configfile vocabulary (minval, maxval, above,
below). :func:`validate` checks a profile's merged TOML against them: an unknown section or key is
an error naming the nearest valid one, a missing required key or a value of the wrong type is named,
and the coil command templates are checked to render as one line the firmware keeps whole.
Finding, reading and extending profiles is :mod:`gcodemag.profiles`' job.
"""

from __future__ import annotations

import difflib
import math
import string
import unicodedata
from typing import Any

from .coil import render_line
from .errors import ProfileError

__all__ = ["SCHEMA", "BOUNDS", "SYNC_MODES", "FIRMWARES", "DIRECTION_CHANGES", "validate"]

SYNC_MODES = ("stop", "inline", "immediate")
FIRMWARES = ("marlin", "klipper", "reprapfirmware")
#: What the firmware does at a direct N <-> S change: "direct" switches, "off_first" switches the
#: output off, waits direction_change_dwell_s, then on the other way (Marlin built with
#: SPINDLE_STOP_ON_DIR_CHANGE, feature/spindle_laser.cpp SpindleLaser::set_reverse).
DIRECTION_CHANGES = ("direct", "off_first")

# section -> key -> (type, default, help). A default of ... means required (after `extends`).
_NUM = (int, float)
SCHEMA: dict[str, dict[str, tuple[Any, Any, str]]] = {
    "profile": {
        "name": (str, ..., "profile name"),
        "description": (str, "", "one line for `gcodemag profiles`"),
        "firmware": (str, "marlin", "marlin | klipper | reprapfirmware (G90/G91 E-mode rules)"),
        "extends": (str, None, "name or path of a profile this one overrides"),
    },
    "coil": {
        "sync": (str, ..., "stop | inline | immediate: when the firmware executes the command"),
        "n": (list, ..., "commands that set N (field along +Z, north pole up)"),
        "s": (list, ..., "commands that set S"),
        "off": (list, ..., "commands that switch the coil off"),
        "turns": (int, 100, "coil turns"),
        "current_a": (_NUM, 3.0, "coil current, A"),
        "field_mt": (_NUM, 19.0, "field at the nozzle at full current, mT"),
        "min_align_field_mt": (_NUM, 10.0, "weakest field that still aligns the powder, mT"),
        "pwm": (bool, False, "the driver takes a duty (PWM) value in the commands' {duty} field"),
        "resistance_20c_ohm": (_NUM, 0.5, "coil resistance at 20 C, ohm"),
        "switch_time_s": (_NUM, 0.005, "driver switching time (relay or H-bridge), s"),
        "transition_mm": (_NUM, 0.2, "material after a switch whose orientation is undefined, mm"),
        "min_interval_s": (_NUM, 0.0, "firmware's minimum time between output changes, s"),
        "pin_requests": (str, "replace", "replace | cumulative: a request made while one waits for "
                         "min_interval_s replaces it (Klipper since 2024-08), or queues after it"),
        "direction_change": (str, "direct", "direct | off_first: an N <-> S change with no off between "
                                            "(off_first: Marlin SPINDLE_STOP_ON_DIR_CHANGE)"),
        "direction_change_dwell_s": (_NUM, 0.0, "off_first: time the output stays off at such a change "
                                                "(the build's spindle power-down + power-up delays), s"),
    },
    "variables": {},  # free-form: values substituted into {name} fields of the coil commands
    "planner": {
        "max_feedrate_mm_s": (dict, ..., "{x, y, z, e} max feedrates, mm/s"),
        "max_accel_mm_s2": (dict, ..., "{x, y, z, e} max accelerations, mm/s^2"),
        "print_accel_mm_s2": (_NUM, ..., "acceleration of printing moves (M204 P)"),
        "retract_accel_mm_s2": (_NUM, ..., "acceleration of E-only moves (M204 R)"),
        "travel_accel_mm_s2": (_NUM, ..., "acceleration of travel moves (M204 T)"),
        "jerk_mm_s": (dict, None, "{x, y, z, e} classic jerk, mm/s (when no junction deviation)"),
        "junction_deviation_mm": (_NUM, None, "junction deviation, mm (replaces jerk)"),
        "square_corner_velocity_mm_s": (_NUM, None, "Klipper square corner velocity, mm/s"),
        "planner_blocks": (int, 16, "planner buffer length (BLOCK_BUFFER_SIZE)"),
        "min_segment_time_s": (_NUM, 0.02, "minimum segment time when the buffer runs low, s"),
        "min_feedrate_mm_s": (_NUM, 0.0, "minimum printing feedrate, mm/s"),
        "min_travel_feedrate_mm_s": (_NUM, 0.0, "minimum travel feedrate, mm/s"),
        "retract_length_mm": (_NUM, 0.8, "firmware retraction length for G10/G11, mm"),
        "retract_speed_mm_s": (_NUM, 35.0, "firmware retraction speed, mm/s"),
        "home_time_s": (_NUM, 15.0, "time assumed for a G28, s"),
        "minimum_cruise_ratio_r": (_NUM, 0.5, "Klipper minimum_cruise_ratio (firmware = klipper)"),
        "accel_to_decel": (bool, False, "Klipper before 2025-08: SET_VELOCITY_LIMIT ACCEL_TO_DECEL "
                           "sets minimum_cruise_ratio"),
    },
    "thermal": {
        "r_th_fan_k_w": (_NUM, ..., "coil-to-ambient thermal resistance with the fan on, K/W"),
        "r_th_nofan_k_w": (_NUM, ..., "coil-to-ambient thermal resistance with the fan off, K/W"),
        "heat_capacity_j_k": (_NUM, ..., "heat capacity of coil and former, J/K"),
        "ambient_c": (_NUM, 25.0, "ambient temperature, C"),
        "alpha_per_k": (_NUM, 0.00393, "copper's temperature coefficient of resistance, 1/K"),
        "fan": (str, "always", "always | file: coil fan always on, or follows the file's M106/M107"),
    },
    "limits": {
        "max_coil_temp_c": (_NUM, ..., "hottest the coil may get, C"),
        "max_duty_r": (_NUM, 1.0, "largest on-time fraction over the duty window"),
        "duty_window_s": (_NUM, 60.0, "rolling window for the duty limit, s"),
        "min_toggle_interval_s": (_NUM, 0.0, "shortest allowed time between coil switches, s"),
        "max_toggles": (int, 100000, "most switches in one print (relay wear)"),
        "min_fidelity_r": (_NUM, 0.999, "least fraction of material (by E) with the right polarity"),
    },
    "stream": {
        "cancel": (list, ["M104 S0", "M140 S0", "M107", "M84"], "sent after the coil-off commands on cancel"),
        "command_buffer": (int, 4, "firmware command buffer (Marlin BUFSIZE)"),
        "max_line_bytes": (int, 96, "firmware's longest command line (Marlin MAX_CMD_SIZE)"),
        "dialect": (str, "marlin", "marlin | klipper host protocol"),
    },
    # The ink, for `gcodemag field` (moment, field, mass); nothing else reads it.
    "material": {
        "powder_per_binder_by_weight": (_NUM, 1.8, "magnetic powder : binder by weight"),
        "powder_density_g_cm3": (_NUM, 7.5, "powder (NdFeB) density, g/cm3"),
        "binder_density_g_cm3": (_NUM, 1.1, "binder (silicone) density, g/cm3"),
        "particle_remanence_t": (_NUM, 1.0, "remanence Br of the powder's material, T"),
        "alignment_r": (_NUM, 0.6, "alignment efficiency: net fraction of the particles' remanence"),
        "magnetisation_ka_m": (_NUM, None, "M0 of the ink, kA/m (given: replaces the four above)"),
        "filament_diameter_mm": (_NUM, None, "E axis as filament of this diameter, mm [the file's]"),
        "bead_width_mm": (_NUM, 0.45, "bead width where a file has no E (volume = length x width x "
                                      "layer height), mm"),
        "bead_height_mm": (_NUM, None, "bead height where a file has no E, mm [the layer height]"),
    },
}

# section -> numeric key -> bounds, in Klipper's config vocabulary (klippy/configfile.py:
# ``minval``/``maxval`` inclusive, ``above``/``below`` exclusive). Every numeric key of SCHEMA has an
# entry (a test holds it to that); a table of axes ({x, y, z, e}) is bounded axis by axis. The upper
# bounds are far beyond any printer; they keep the simulator's arithmetic finite.
BOUNDS: dict[str, dict[str, dict[str, float]]] = {
    "coil": {
        "turns": {"minval": 1, "maxval": 1_000_000},
        "current_a": {"above": 0, "maxval": 1000},
        "field_mt": {"minval": 0, "maxval": 10_000},
        "min_align_field_mt": {"minval": 0, "maxval": 10_000},
        "resistance_20c_ohm": {"above": 0, "maxval": 1e6},
        "switch_time_s": {"minval": 0, "maxval": 60},
        "transition_mm": {"minval": 0, "maxval": 1000},
        "min_interval_s": {"minval": 0, "maxval": 3600},
        "direction_change_dwell_s": {"minval": 0, "maxval": 3600},
    },
    "planner": {
        # Klipper (toolhead.py): max_velocity and max_accel above=0.
        "max_feedrate_mm_s": {"above": 0, "maxval": 1e5},
        "max_accel_mm_s2": {"above": 0, "maxval": 1e7},
        "print_accel_mm_s2": {"above": 0, "maxval": 1e7},
        "retract_accel_mm_s2": {"above": 0, "maxval": 1e7},
        "travel_accel_mm_s2": {"above": 0, "maxval": 1e7},
        "jerk_mm_s": {"above": 0, "maxval": 1e4},
        # Marlin (gcode/config/M200-M205.cpp, M205 J): "?J out of range (0.01 to 0.3)".
        "junction_deviation_mm": {"minval": 0.01, "maxval": 0.3},
        # Klipper (toolhead.py): square_corner_velocity minval=0.
        "square_corner_velocity_mm_s": {"minval": 0, "maxval": 1e4},
        "planner_blocks": {"minval": 1, "maxval": 1024},
        "min_segment_time_s": {"minval": 0, "maxval": 10},
        "min_feedrate_mm_s": {"minval": 0, "maxval": 1e5},
        "min_travel_feedrate_mm_s": {"minval": 0, "maxval": 1e5},
        "retract_length_mm": {"minval": 0, "maxval": 1000},
        "retract_speed_mm_s": {"above": 0, "maxval": 1e5},
        "home_time_s": {"minval": 0, "maxval": 86_400},
        # Klipper (toolhead.py): minimum_cruise_ratio minval=0., below=1.
        "minimum_cruise_ratio_r": {"minval": 0, "below": 1},
    },
    "thermal": {
        "r_th_fan_k_w": {"above": 0, "maxval": 1e6},
        "r_th_nofan_k_w": {"above": 0, "maxval": 1e6},
        "heat_capacity_j_k": {"above": 0, "maxval": 1e9},
        "ambient_c": {"minval": -273.15, "maxval": 1000},
        "alpha_per_k": {"minval": 0, "maxval": 1},
    },
    "limits": {
        "max_coil_temp_c": {"above": -273.15, "maxval": 10_000},
        "max_duty_r": {"minval": 0, "maxval": 1},
        "duty_window_s": {"above": 0, "maxval": 1e7},
        "min_toggle_interval_s": {"minval": 0, "maxval": 3600},
        "max_toggles": {"minval": 0, "maxval": 10 ** 12},
        "min_fidelity_r": {"minval": 0, "maxval": 1},
    },
    "stream": {
        "command_buffer": {"minval": 1, "maxval": 1024},
        "max_line_bytes": {"minval": 8, "maxval": 1_000_000},
    },
    "material": {
        "powder_per_binder_by_weight": {"minval": 0, "maxval": 1e6},
        "powder_density_g_cm3": {"above": 0, "maxval": 100},
        "binder_density_g_cm3": {"above": 0, "maxval": 100},
        "particle_remanence_t": {"minval": 0, "maxval": 10},
        "alignment_r": {"minval": 0, "maxval": 1},
        "magnetisation_ka_m": {"minval": 0, "maxval": 10_000},
        "filament_diameter_mm": {"above": 0, "maxval": 1000},
        "bead_width_mm": {"above": 0, "maxval": 1000},
        "bead_height_mm": {"above": 0, "maxval": 1000},
    },
}


def _check_bounds(value, bounds: dict, what: str, source: str) -> None:
    """Klipper's configfile checks, with its wording, naming the section and key in ``what``."""
    for word, fails, text in (("minval", lambda v, b: v < b, "must have minimum of"),
                              ("maxval", lambda v, b: v > b, "must have maximum of"),
                              ("above", lambda v, b: v <= b, "must be above"),
                              ("below", lambda v, b: v >= b, "must be below")):
        if word in bounds and fails(value, bounds[word]):
            raise ProfileError(f"{what} = {value!r}: {text} {bounds[word]:g}", file=source)


def validate(raw: dict, source: str) -> dict:
    """``raw`` (a profile's TOML, ``extends`` merged) with every default filled in, or
    :class:`ProfileError` naming what is wrong in ``source``."""
    out: dict[str, dict] = {}
    for section in raw:
        if section not in SCHEMA:
            near = difflib.get_close_matches(section, SCHEMA, n=1)
            hint = f" (did you mean [{near[0]}]?)" if near else ""
            raise ProfileError(f"unknown section [{section}]{hint}", file=source)
        if not isinstance(raw[section], dict):
            raise ProfileError(f"[{section}] must be a table", file=source)
    for section, keys in SCHEMA.items():
        given = raw.get(section, {})
        if section == "variables":
            out[section] = dict(given)
            continue
        values: dict[str, Any] = {}
        for k, v in given.items():
            if k not in keys:
                near = difflib.get_close_matches(k, keys, n=1)
                hint = f" (did you mean '{near[0]}'?)" if near else ""
                raise ProfileError(f"option '{k}' is not valid in section [{section}]{hint}",
                                   file=source)
        for k, (typ, default, _) in keys.items():
            if k in given:
                v = given[k]
                ok = isinstance(v, typ) and not (typ in (_NUM, int) and isinstance(v, bool))
                if not ok:
                    raise ProfileError(f"[{section}] {k} = {v!r}: expected {_type_name(typ)}",
                                       file=source)
                if isinstance(v, float) and not math.isfinite(v):
                    raise ProfileError(f"[{section}] {k} must be finite", file=source)
                if k in BOUNDS.get(section, {}) and typ is not dict:
                    _check_bounds(v, BOUNDS[section][k], f"[{section}] {k}", source)
                values[k] = v
            elif default is ...:
                raise ProfileError(f"[{section}] is missing required option '{k}'", file=source)
            else:
                values[k] = default
        out[section] = values
    _check_semantics(out, source)
    return out


def _type_name(typ) -> str:
    if typ is _NUM:
        return "a number"
    return {str: "a string", int: "an integer", bool: "true or false", list: "a list of strings",
            dict: "a table"}.get(typ, str(typ))


def _check_semantics(d: dict, source: str) -> None:
    def err(msg):
        return ProfileError(msg, file=source)
    if d["profile"]["firmware"] not in FIRMWARES:
        raise err(f"[profile] firmware must be one of {', '.join(FIRMWARES)}")
    if d["coil"]["sync"] not in SYNC_MODES:
        raise err(f"[coil] sync must be one of {', '.join(SYNC_MODES)}, got {d['coil']['sync']!r}")
    if d["coil"]["direction_change"] not in DIRECTION_CHANGES:
        raise err(f"[coil] direction_change must be one of {', '.join(DIRECTION_CHANGES)}, "
                  f"got {d['coil']['direction_change']!r}")
    for k in ("n", "s", "off"):
        cmds = d["coil"][k]
        if not cmds or not all(isinstance(c, str) and c.strip() for c in cmds):
            raise err(f"[coil] {k} must be a non-empty list of G-code lines")
    if not d["stream"]["cancel"] or not all(isinstance(c, str) for c in d["stream"]["cancel"]):
        raise err("[stream] cancel must be a list of G-code lines")
    if d["stream"]["dialect"] not in ("marlin", "klipper"):
        raise err("[stream] dialect must be marlin or klipper")
    for k in ("max_feedrate_mm_s", "max_accel_mm_s2"):
        _axes_table(d["planner"], k, err, source)
    if d["planner"]["jerk_mm_s"] is not None:
        _axes_table(d["planner"], "jerk_mm_s", err, source)
    if (d["planner"]["jerk_mm_s"] is None and d["planner"]["junction_deviation_mm"] is None
            and d["planner"]["square_corner_velocity_mm_s"] is None):
        raise err("[planner] needs jerk_mm_s, junction_deviation_mm or square_corner_velocity_mm_s")
    if d["coil"]["pin_requests"] not in ("replace", "cumulative"):
        raise err("[coil] pin_requests must be \"replace\" or \"cumulative\"")
    if d["thermal"]["fan"] not in ("always", "file"):
        raise err("[thermal] fan must be \"always\" or \"file\"")
    # The longest values the fields take (duty 0-255, duty_r 0-1 with 3 decimals).
    variables = dict(d["variables"], duty=255, duty_r=0.333)
    limit = d["stream"]["max_line_bytes"] - 1  # what the firmware keeps of a line (MAX_CMD_SIZE - 1)
    for k in ("n", "s", "off"):
        for cmd in d["coil"][k]:
            _check_template(cmd, k, source)
            line = render_line(cmd, variables, source)
            bad = _control_char(line)
            if bad is not None:
                raise err(f"[coil] {k}: command {cmd!r} becomes {line!r}, which holds {bad}: a "
                          "command must be one line of text ([variables] values too)")
            if len(line.encode("utf-8")) > limit:
                raise err(f"[coil] {k}: command {cmd!r} is {len(line.encode('utf-8'))} bytes long; "
                          f"the firmware keeps {limit} ([stream] max_line_bytes "
                          f"{d['stream']['max_line_bytes']})")


def _control_char(text: str) -> str | None:
    """A description of the first control, format or line/paragraph separator character, or None."""
    for k, c in enumerate(text):
        if unicodedata.category(c)[0] == "C" or unicodedata.category(c) in ("Zl", "Zp"):
            return f"the control character {c!r} at position {k + 1}"
    return None


def _check_template(cmd: str, key: str, source: str) -> None:
    """One line, and fields that are plain ``{name}``: no format spec (``{duty:>100000000}`` would
    write a 100 MB line), conversion, index or attribute."""
    bad = _control_char(cmd)
    if bad is not None:
        raise ProfileError(f"[coil] {key}: command {cmd!r} holds {bad}; a command is one line "
                           "(give several lines as several list items)", file=source)
    try:
        fields = list(string.Formatter().parse(cmd))
    except ValueError as exc:
        raise ProfileError(f"[coil] {key}: command {cmd!r}: {exc}", file=source) from None
    for _, name, spec, conversion in fields:
        if name is None:
            continue
        if not name.isidentifier() or spec or conversion is not None:
            whole = "{" + name + ("!" + conversion if conversion else "") + (":" + spec if spec else "") + "}"
            raise ProfileError(f"[coil] {key}: command {cmd!r}: field {whole!r} must be a plain "
                               "{name} ({duty}, {duty_r} or a [variables] name), without a format, "
                               "index or conversion", file=source)


def _axes_table(planner: dict, key: str, err, source: str) -> None:
    table = planner[key]
    for axis in table:
        if axis not in ("x", "y", "z", "e"):
            raise err(f"[planner] {key}: unknown axis '{axis}' (use x, y, z, e)")
    for axis in "xyze":
        v = table.get(axis)
        if not isinstance(v, _NUM) or isinstance(v, bool) or not math.isfinite(v) or v <= 0:
            raise err(f"[planner] {key}.{axis} must be a positive number")
        _check_bounds(v, BOUNDS["planner"][key], f"[planner] {key}.{axis}", source)
