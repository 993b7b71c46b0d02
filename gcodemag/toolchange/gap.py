"""The lines between two of the part's extrusions, and the decisions the clean-up takes on them:
temperatures addressed to a tool (:func:`decide_temperature`) and the filament moves around a tool
change (:func:`balance`). A decision sets a line's ``action`` and ``reason``; the cleaner writes it."""

from __future__ import annotations

import re
from dataclasses import dataclass

from ..gcode.header import MARK
from ..gcode.moves import Kind

__all__ = ["GapLine", "KEEP", "DROP", "SHORTEN", "REWRITE", "decide_temperature", "balance"]

# Lower-case feature names of a tower, and the slicer whose setting switches it off.
TOWER_FEATURES = {"wipe tower": "prusaslicer", "prime tower": "orca", "prime-tower": "cura",
                   "prime_tower": "cura"}
TOWER_START = ("; CP TOOLCHANGE START", ";WIPE_TOWER_START", "; WIPE_TOWER_START")
TOWER_END = ("; CP TOOLCHANGE END", ";WIPE_TOWER_END", "; WIPE_TOWER_END", "; CP EMPTY GRID END")
# Comments written at a tool change: PrusaSlicer's default filament start/end G-code. (CuraEngine
# writes the extruder start/end G-code as it is, with no marker of its own.)
CHANGE_COMMENTS = frozenset({"; Filament-specific end gcode", ";END gcode for filament",
                              "; Filament gcode"})
TEMP_CODES = frozenset({"M104", "M109", "M568", "G10"})
MOTION_HEAD = re.compile(r"\s*(?:[Nn]\d+\s*)?[Gg]0*([0-3])(?![0-9])")
E_WORD = re.compile(r"([Ee])\s*([-+]?(?:\d+\.?\d*|\.\d+))")
EPS_MM = 1e-6

KEEP, DROP, SHORTEN, REWRITE = 0, 1, 2, 3


@dataclass(slots=True)
class GapLine:
    """An input line between two of the part's extrusions, and what the cleaner does with it."""

    raw: str
    no: int
    row: object = None         # MOVE_DTYPE record of a motion line, or None
    code: str | None = None    # reader event code of a non-motion command
    words: dict | None = None
    tower: int = 0             # id of the tower run the line is in, 0 outside a tower
    tool: int = -1             # tool in force at this line (after a T line: its new tool)
    change: bool = False       # a T line that changes to another tool
    action: int = KEEP
    reason: str = ""
    keep_e_mm: float = 0.0     # SHORTEN: the E delta kept
    rel_e: bool = False        # relative E in force at this line
    rel_xyz: bool = False      # G91 in force at this line
    pos: tuple | None = None   # G92 lines: the original machine position there
    text: str = ""             # REWRITE: the new line


def decide_temperature(ln: GapLine, first_tool: int | None, nl: str, end: bool = False) -> None:
    """T-addressed temperatures: only the printing tool's reach the one nozzle (T0).

    After the last extrusion (``end``) a heater switched off (S0) is the nozzle switched off,
    whichever tool it names: that is kept, so the print never ends with the nozzle hot.
    """
    w = ln.words or {}
    code = ln.code
    if code in ("M104", "M109"):
        key = "T"
    elif code == "M568" or (code == "G10" and "L" not in w and ("S" in w or "R" in w)
                            and not any(a in w for a in "XYZ")):
        key = "P"
    else:
        return
    if key not in w:
        return
    try:
        tool = int(float(w[key]))
    except ValueError:
        return
    active = ln.tool if ln.tool >= 0 else (first_tool if first_tool is not None else 0)
    if end and "S" in w and _is_zero(w["S"]) and not (set(w) - {key, "S"}):
        active = tool
    if tool != active:
        ln.action = DROP
        if tool == 0:
            off = "S" in w and _is_zero(w["S"])
            ln.reason = (f"temperature of T0 while T{active} prints (one nozzle: T0 is the printing "
                         f"nozzle{'; this would switch it off' if off else ''})")
        else:
            ln.reason = (f"temperature for T{tool}, a tool this one-nozzle printer does not have "
                         f"(T{active} prints here)")
        return
    if tool == 0:
        return
    words = dict(w)
    if key == "T":
        del words["T"]
    else:
        words["P"] = "0"
    body = " ".join([code] + [f"{k}{v}" for k, v in words.items()])
    ln.action = REWRITE
    ln.reason = f"temperature of the printing tool T{tool} sent to the one nozzle (T0)"
    ln.text = f"{body} {MARK}: was {code_part(ln.raw)!r}{nl}"


def balance(gap: list[GapLine], split: int, r_normal_mm: float, *, file: str,
            warnings: list[str]) -> None:
    """Make the filament moves between two part extrusions sum to zero, as on one extruder.

    The slicer parks the outgoing tool retracted far (PrusaSlicer ``retract_length_toolchange``,
    Cura ``switch_extruder_retraction_amount``) and primes a returning tool by as much. On one
    nozzle both would act on the same filament. The retraction before the change is cut down to an
    ordinary retraction (the last one seen in the file) and the primes after it are cut by what is
    left over; if the result still does not sum to zero, more retraction is cut. E-only moves only:
    wipes and extrusions are never touched.
    """
    moves = [(k, float(ln.row["e_mm"])) for k, ln in enumerate(gap)
             if ln.row is not None and ln.action == KEEP and not ln.tower
             and ln.row["kind"] in (Kind.RETRACT, Kind.UNRETRACT, Kind.WIPE)]
    if any(ln.row is not None and ln.row["kind"] in (Kind.FW_RETRACT, Kind.FW_UNRETRACT)
           for ln in gap):
        warnings.append(
            f"{file}:{gap[split].no}: firmware retraction (G10/G11) at a tool change is left "
            "as it is; check that the printer does not swap-retract there")
    total = sum(e for _, e in moves)
    cut = {k: 0.0 for k, _ in moves}
    cuttable = {k: e for k, e in moves if gap[k].row["kind"] != Kind.WIPE}
    pre_ret = [k for k, e in cuttable.items() if k < split and e < 0][::-1]   # latest first
    post_unret = [k for k, e in cuttable.items() if k > split and e > 0]       # earliest first
    pre_unret = [k for k, e in cuttable.items() if k < split and e > 0]
    post_ret = [k for k, e in cuttable.items() if k > split and e < 0][::-1]
    far = -sum(cuttable[k] for k in pre_ret)
    keep = min(far, r_normal_mm or _first_retraction(gap, split))

    def take(order, amount):
        for k in order:
            if amount <= EPS_MM:
                break
            room = abs(cuttable[k]) - cut[k]
            c = min(room, amount)
            cut[k] += c
            amount -= c
        return amount

    take(pre_ret, far - keep)
    kept = total + sum(cut[k] for k in pre_ret)
    if kept > EPS_MM:
        left = take(pre_unret, take(post_unret, kept))
    elif kept < -EPS_MM:
        left = -take(post_ret, take(pre_ret, -kept))
    else:
        left = 0.0
    if abs(left) > 1e-4:
        warnings.append(
            f"{file}:{gap[split].no}: the filament moves around this tool change do not "
            f"balance ({left:+.3f} mm left after removing the tool-change retraction and prime)")
    for k, c in cut.items():
        if c <= EPS_MM:
            continue
        ln = gap[k]
        e = float(ln.row["e_mm"])
        what = "tool-change retraction" if e < 0 else "tool-change prime"
        if k > split and e < 0:
            what = "retraction of the new tool"
        if abs(abs(e) - c) <= EPS_MM:
            ln.action, ln.reason = DROP, f"{what} ({e:+.5g} mm)"
        else:
            kept_e = e + c if e < 0 else e - c
            ln.action, ln.keep_e_mm = SHORTEN, kept_e
            ln.reason = f"{what} ({e:+.5g} mm cut to {kept_e:+.5g} mm)"

def _first_retraction(gap: list[GapLine], split: int) -> float:
    for ln in gap[split:]:
        if ln.row is not None and ln.row["kind"] == Kind.RETRACT and not ln.tower:
            return -float(ln.row["e_mm"])
    return 0.0


def _is_zero(text: str) -> bool:
    try:
        return float(text) == 0.0
    except ValueError:
        return False


def code_part(raw: str) -> str:
    body = raw.rstrip("\r\n")
    semi = body.find(";")
    return (body if semi < 0 else body[:semi]).rstrip()
