"""Poles painted in the slicer: tools (extruders) -> polarity, and a one-nozzle clean-up of the slice.

A two-extruder slice of a one-nozzle part is a painted pole map: ``--poles-from-tools "T0=N,T1=S"``
gives each tool's extrusions that polarity. :func:`parse_tool_poles` reads that mapping.

The slice also holds what a second physical extruder would need and this printer must not do.
:class:`ToolChangeCleaner` is a pure line transform that runs before the Processor and removes it:

- the tool-change retraction and the prime after it, so that the one filament is where the part expects
  it (the E of the part's extrusions is unchanged; see :meth:`ToolChangeCleaner._balance`);
- wipe-tower / prime-tower moves (PrusaSlicer ``;TYPE:Wipe tower``, OrcaSlicer/Bambu
  ``; FEATURE: Prime tower``, Cura ``;TYPE:PRIME-TOWER``) up to the next feature comment, and the
  travel to the tower - with a warning naming the setting;
- temperatures addressed to a tool other than the one printing (``M104 T1 S175`` while T0 prints,
  Cura's standby ``M104 T0 S0`` while T1 prints). The real nozzle is T0 and it always follows the
  *printing* tool: a command addressed to the printing tool T1 is rewritten without the T word;
- PrusaSlicer's default filament start/end comments at a change.

``T<n>`` lines are kept: the Processor reads them to know the active tool, and drops them itself.
Every line the cleaner inserts or rewrites ends in ``; gcodemag: <why>``. Removing moves shifts the
machine's axes, so before the next line that depends on them the cleaner puts them back: ``G92 E`` in
absolute-E mode, a travel back to where the removed moves ended, and the feed rate.
"""

from __future__ import annotations

import bisect
import re
from dataclasses import asdict, dataclass, field
from typing import Iterable, Iterator

from .errors import InputError
from .gcode.lexer import lex, number_decimals
from .gcode.reader import FLAG_INCH, FLAG_REL_E, FLAG_REL_XYZ, EMode, GcodeReader, Kind
from .gcode.writer import fmt_number, line_ending
from .gcode.header import HEADER_PREFIX, MARK

__all__ = ["parse_tool_poles", "ToolChangeCleaner", "CleanReport", "RemovedBlock", "TOWER_SETTINGS"]

_ITEM = re.compile(r"\s*[Tt](\d+)\s*=\s*(\S*)\s*\Z")
_POLARITY = {"n": "N", "s": "S", "off": "off", "-": "off"}


def parse_tool_poles(text: str) -> tuple[tuple[int, str], ...]:
    """``"T0=N,T1=S[,T2=off]"`` -> ((0, "N"), (1, "S"), (2, "off")).

    Raises :class:`InputError` quoting the item for an empty mapping, an item that is not
    ``T<number>=<polarity>``, a tool with no polarity, a polarity other than N, S or off (``-`` is off),
    and a tool given twice.

    >>> parse_tool_poles("T0=N, T1=S")
    ((0, 'N'), (1, 'S'))
    """
    if text is None or not text.strip():
        raise InputError("--poles-from-tools needs a mapping such as \"T0=N,T1=S\"")
    out: dict[int, str] = {}
    for k, item in enumerate(text.split(",")):
        if not item.strip():
            raise InputError(f"--poles-from-tools {text!r}: item {k + 1} is empty; write "
                             "TOOL=POLARITY items separated by commas, such as \"T0=N,T1=S\"")
        m = _ITEM.match(item)
        if not m:
            raise InputError(f"--poles-from-tools: cannot read {item.strip()!r}; write TOOL=POLARITY "
                             "such as T0=N (tools are T0, T1, ...)")
        tool, pol = int(m.group(1)), m.group(2)
        if not pol:
            raise InputError(f"--poles-from-tools: T{tool} has no polarity; give N, S or off "
                             f"(T{tool}=N)")
        norm = _POLARITY.get(pol.lower())
        if norm is None:
            raise InputError(f"--poles-from-tools: T{tool}={pol}: polarity must be N, S or off")
        if tool in out:
            raise InputError(f"--poles-from-tools: T{tool} is given twice")
        out[tool] = norm
    return tuple(sorted(out.items()))


#: Where each slicer switches its wipe/prime tower off (quoted in the warning).
TOWER_SETTINGS = {
    "prusaslicer": "PrusaSlicer/SuperSlicer: Print Settings > Multiple Extruders > Wipe tower "
                   "(wipe_tower = 0)",
    "orca": "OrcaSlicer/BambuStudio: Prime tower > Enable (enable_prime_tower = 0)",
    "cura": "Cura: Dual extrusion > Enable Prime Tower (prime_tower_enable = false)",
}

# Lower-case feature names of a tower, and the slicer whose setting switches it off.
_TOWER_FEATURES = {"wipe tower": "prusaslicer", "prime tower": "orca", "prime-tower": "cura",
                   "prime_tower": "cura"}
_TOWER_START = ("; CP TOOLCHANGE START", ";WIPE_TOWER_START", "; WIPE_TOWER_START")
_TOWER_END = ("; CP TOOLCHANGE END", ";WIPE_TOWER_END", "; WIPE_TOWER_END", "; CP EMPTY GRID END")
# Comments written at a tool change: PrusaSlicer's default filament start/end G-code. (CuraEngine
# writes the extruder start/end G-code as it is, with no marker of its own.)
_CHANGE_COMMENTS = frozenset({"; Filament-specific end gcode", ";END gcode for filament",
                              "; Filament gcode"})
_TEMP_CODES = frozenset({"M104", "M109", "M568", "G10"})
_MOTION_HEAD = re.compile(r"\s*(?:[Nn]\d+\s*)?[Gg]0*([0-3])(?![0-9])")
_E_WORD = re.compile(r"([Ee])\s*([-+]?(?:\d+\.?\d*|\.\d+))")
_EPS_MM = 1e-6

KEEP, DROP, SHORTEN, REWRITE = 0, 1, 2, 3


@dataclass(slots=True)
class RemovedBlock:
    """A run of input lines the cleaner removed (or shortened/rewrote)."""

    first_line: int
    last_line: int
    reason: str
    excerpt: str
    lines: int = 0           # input lines removed or changed
    e_mm: float = 0.0        # filament the removed lines would have moved (negative: retraction)
    action: str = "removed"  # "removed", "shortened" (an E move cut to the length kept) or "rewritten"


@dataclass
class CleanReport:
    """What :class:`ToolChangeCleaner` did; ``blocks`` in file order."""

    blocks: list[RemovedBlock] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    tool_changes: int = 0
    lines_removed: int = 0
    lines_inserted: int = 0
    wipe_tower: bool = False

    def counts(self) -> dict[str, int]:
        """Blocks per reason (reason text up to its first parenthesis)."""
        out: dict[str, int] = {}
        for b in self.blocks:
            key = b.reason.split(" (")[0]
            out[key] = out.get(key, 0) + 1
        return out

    def summary(self) -> str:
        """One line for the warnings; the blocks themselves go to the JSON report."""
        counts = ", ".join(f"{n} {what}" for what, n in self.counts().items())
        return (f"one nozzle: removed {len(self.blocks)} blocks ({counts or 'none'}): "
                f"{self.lines_removed} lines removed, {self.lines_inserted} inserted, tool changes "
                f"{self.tool_changes}; the blocks and their lines are in --report under tool_cleanup")

    def to_dict(self) -> dict:
        d = asdict(self)
        d["counts"] = self.counts()
        return d


@dataclass(slots=True)
class _Line:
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


class ToolChangeCleaner:
    """Removes from a multi-tool slice what a one-nozzle printer must not do (see the module docs).

    Parameters
    ----------
    file : str
        Name used in messages and the report.
    tools : set of int
        The tools ``--poles-from-tools`` gives a polarity (used for the warnings).
    firmware : str
        The profile's firmware (RepRapFirmware: G90/G91 do not set the E mode).

    Use :meth:`run` (one output line per string) and read :attr:`report` afterwards.

    >>> c = ToolChangeCleaner(file="demo", tools={0, 1})
    >>> "".join(c.run(["T0\\n", "M104 T1 S175\\n", "G1 X1 E1\\n"]))
    'T0\\nG1 X1 E1\\n'
    >>> c.report.blocks[0].reason
    'temperature for T1, a tool this one-nozzle printer does not have (T0 prints here)'
    """

    def __init__(self, *, file: str = "<input>", tools: Iterable[int] = (), firmware: str = "marlin"
                 ) -> None:
        self.file = file
        self.tools = set(tools)
        self.report = CleanReport()
        self._reader = GcodeReader(file=file, firmware=firmware)
        self._nl = "\n"
        self._gap: list[_Line] = []
        self._tool = -1
        self._tower = 0
        self._towers = 0
        self._tower_slicer = "prusaslicer"
        self._tower_by_marker = False
        self._tower_ranges: dict[str, list[int]] = {}  # slicer -> [first, last] line of its towers
        self._modes = EMode(firmware)  # the firmware's own G90/G91/M82/M83 rule, as the reader's
        self._last_row = None          # (moves, index) or (record, None): the last move read
        self._r_normal_mm = 0.0        # an ordinary retraction's length, learnt from the file
        self._seen_tools: set[int] = set()
        # Desynchronisation of the cleaned stream from the original, caused by removed lines:
        self._xyz_clean: tuple[float, float, float] | None = None  # machine position, if it differs
        self._de_mm = 0.0              # E removed since the E axes last agreed
        self._feed_stale = False       # a removed line set the feed rate
        self._block: RemovedBlock | None = None
        self._block_key: tuple | None = None

    # -- public ------------------------------------------------------------------------------------
    def run(self, lines: Iterable[str]) -> Iterator[str]:
        """Yield the cleaned lines, one string per line (endings kept)."""
        chunk: list[str] = []
        first = True
        for raw in lines:
            chunk.append(raw)
            if len(chunk) >= 8192:
                yield from self._feed(chunk, first)
                first = False
                chunk = []
        if chunk:
            yield from self._feed(chunk, first)
        yield from self._close_gap(None)
        self._finish_report()

    # -- reading -----------------------------------------------------------------------------------
    def _feed(self, raws: list[str], first: bool) -> Iterator[str]:
        if first and raws:
            self._nl = line_ending(raws[0]) or "\n"
            for k, raw in enumerate(raws[:12]):
                if raw.startswith(HEADER_PREFIX):
                    raise InputError("this file was already processed by gcodemag, which removed its "
                                     "tool changes: painted poles (--poles-from-tools) need the "
                                     "slicer's original", file=self.file, line=k + 1, source_line=raw)
        base = self._reader.line_no + 1
        chunk = self._reader.read_chunk(raws)
        moves = chunk.moves
        rows = dict(zip(moves["idx"].tolist(), range(len(moves))))
        kinds = moves["kind"].tolist()
        events = {i: (code, words) for i, code, words in chunk.events}
        extrude = Kind.EXTRUDE
        for i, raw in enumerate(raws):
            k = rows.get(i)
            if (k is not None and kinds[k] == extrude and not self._gap and not self._tower
                    and self._xyz_clean is None and not self._feed_stale
                    and abs(self._de_mm) <= _EPS_MM):
                # The common case, one extrusion after another: nothing to decide or put back.
                self._last_row = (moves, k)
                self._block = self._block_key = None
                yield raw
                continue
            ln = _Line(raw, base + i, row=moves[k] if k is not None else None)
            ev = events.get(i)
            if ev is not None:
                ln.code, ln.words = ev
            self._track(ln)
            if ln.row is not None and ln.row["kind"] == Kind.EXTRUDE and not ln.tower:
                yield from self._close_gap(ln)
            else:
                self._gap.append(ln)

    def _track(self, ln: _Line) -> None:
        """Tower runs, the active tool, the E mode and the original position at G92 lines."""
        raw = ln.raw
        if raw[:1] == ";":
            text = raw.strip()
            if ln.code == ";TYPE":
                name = ln.words[""].lower()
                slicer = next((s for k, s in _TOWER_FEATURES.items() if k in name), None)
                if slicer is None:
                    self._tower = 0
                elif not self._tower:
                    self._start_tower(slicer, ln.no)
            elif ln.code == ";LAYER" or text.startswith(";TIME_ELAPSED:"):
                self._tower = 0  # a tower never outlives its layer (nor eats the end G-code)
            elif text.startswith(_TOWER_START) and not self._tower:
                self._start_tower("prusaslicer" if text.startswith("; CP") else "orca", ln.no)
                self._tower_by_marker = True
            ln.tower = self._tower
            # A tower under a feature comment lasts until the next feature: PrusaSlicer prints the
            # tower's brim and sparse layers after "; CP ... END", still under ;TYPE:Wipe tower.
            if self._tower and self._tower_by_marker and text.startswith(_TOWER_END):
                self._tower = 0
        else:
            ln.tower = self._tower
        if ln.tower:
            self._tower_ranges[self._tower_slicer][1] = ln.no
        code = ln.code
        if code is not None:
            if code[0] == "T" and code[1:].isdigit():
                new = int(code[1:])
                ln.change = self._tool >= 0 and new != self._tool
                self._tool = new
                self._seen_tools.add(new)
            elif code in ("M82", "M83", "G90", "G91"):
                self._modes.command(code)
            elif code == "G92" and self._last_row is not None:
                m, k = self._last_row
                r = m if k is None else m[k]
                ln.pos = (float(r["x1"]), float(r["y1"]), float(r["z1"]))
        ln.tool = self._tool
        ln.rel_xyz = self._modes.rel_xyz
        ln.rel_e = self._modes.rel_e
        if ln.row is not None:
            self._last_row = (ln.row, None)

    def _start_tower(self, slicer: str, line_no: int) -> None:
        self._tower_by_marker = False
        self._towers += 1
        self._tower = self._towers
        self._tower_slicer = slicer
        self._tower_ranges.setdefault(slicer, [0, 0])
        if not self._tower_ranges[slicer][0]:
            self._tower_ranges[slicer][0] = line_no

    # -- deciding ----------------------------------------------------------------------------------
    def _close_gap(self, closing: _Line | None) -> Iterator[str]:
        """Decide the lines between two of the part's extrusions, then write them and ``closing``."""
        gap = self._gap
        self._gap = []
        first_tool = next((int(ln.code[1:]) for ln in gap if ln.code and ln.code[0] == "T"
                           and ln.code[1:].isdigit()), None)
        if first_tool is None and closing is not None and closing.tool >= 0:
            first_tool = closing.tool
        changes = [k for k, ln in enumerate(gap) if ln.change]
        towers = [k for k, ln in enumerate(gap) if ln.tower]
        for ln in gap:
            if ln.tower:
                self._tower_line(ln)
            elif ln.code in _TEMP_CODES:
                self._temperature(ln, first_tool, end=closing is None)
            elif changes and ln.raw[:1] == ";" and ln.raw.strip() in _CHANGE_COMMENTS:
                ln.action, ln.reason = DROP, "tool-change comment"
        for k in towers:
            if k == 0 or not gap[k - 1].tower:
                self._travel_to_tower(gap, k)
        if changes:
            self.report.tool_changes += len(changes)
        if changes or towers:
            # After the last extrusion nothing depends on where the filament is: no balancing there,
            # so the end G-code's own retraction stays as written.
            if closing is not None:
                self._balance(gap, (changes or towers)[0])
        else:
            for ln in gap:
                r = ln.row
                if r is not None and r["kind"] == Kind.RETRACT and not ln.tower:
                    self._r_normal_mm = -float(r["e_mm"])
                    break
        out: list[str] = []
        for ln in gap:
            self._write(ln, out)
        if closing is not None:
            self._write(closing, out)
        yield from out

    def _travel_to_tower(self, gap: list[_Line], start: int) -> None:
        """The slicer travels to the tower before its feature comment: those travels go too."""
        for ln in reversed(gap[:start]):
            if ln.tower:
                break
            r = ln.row
            if r is None:
                if ln.raw[:1] != ";" and _MOTION_HEAD.match(ln.raw):
                    break  # a motion line that moves nothing: leave the search to be safe
                continue
            if r["kind"] == Kind.TRAVEL:
                ln.action, ln.reason = DROP, "wipe/prime tower"
            elif r["kind"] not in (Kind.RETRACT, Kind.UNRETRACT):
                break

    def _tower_line(self, ln: _Line) -> None:
        if ln.row is not None or (ln.raw[:1] != ";" and _MOTION_HEAD.match(ln.raw)):
            ln.action, ln.reason = DROP, "wipe/prime tower"
        elif ln.code in _TEMP_CODES:
            self._temperature(ln, ln.tool if ln.tool >= 0 else 0)

    def _temperature(self, ln: _Line, first_tool: int | None, end: bool = False) -> None:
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
        ln.text = f"{body} {MARK}: was {_code_part(ln.raw)!r}{self._nl}"

    def _balance(self, gap: list[_Line], split: int) -> None:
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
            self.report.warnings.append(
                f"{self.file}:{gap[split].no}: firmware retraction (G10/G11) at a tool change is left "
                "as it is; check that the printer does not swap-retract there")
        total = sum(e for _, e in moves)
        cut = {k: 0.0 for k, _ in moves}
        cuttable = {k: e for k, e in moves if gap[k].row["kind"] != Kind.WIPE}
        pre_ret = [k for k, e in cuttable.items() if k < split and e < 0][::-1]   # latest first
        post_unret = [k for k, e in cuttable.items() if k > split and e > 0]       # earliest first
        pre_unret = [k for k, e in cuttable.items() if k < split and e > 0]
        post_ret = [k for k, e in cuttable.items() if k > split and e < 0][::-1]
        far = -sum(cuttable[k] for k in pre_ret)
        keep = min(far, self._r_normal_mm or self._first_retraction(gap, split))

        def take(order, amount):
            for k in order:
                if amount <= _EPS_MM:
                    break
                room = abs(cuttable[k]) - cut[k]
                c = min(room, amount)
                cut[k] += c
                amount -= c
            return amount

        take(pre_ret, far - keep)
        kept = total + sum(cut[k] for k in pre_ret)
        if kept > _EPS_MM:
            left = take(pre_unret, take(post_unret, kept))
        elif kept < -_EPS_MM:
            left = -take(post_ret, take(pre_ret, -kept))
        else:
            left = 0.0
        if abs(left) > 1e-4:
            self.report.warnings.append(
                f"{self.file}:{gap[split].no}: the filament moves around this tool change do not "
                f"balance ({left:+.3f} mm left after removing the tool-change retraction and prime)")
        for k, c in cut.items():
            if c <= _EPS_MM:
                continue
            ln = gap[k]
            e = float(ln.row["e_mm"])
            what = "tool-change retraction" if e < 0 else "tool-change prime"
            if k > split and e < 0:
                what = "retraction of the new tool"
            if abs(abs(e) - c) <= _EPS_MM:
                ln.action, ln.reason = DROP, f"{what} ({e:+.5g} mm)"
            else:
                kept_e = e + c if e < 0 else e - c
                ln.action, ln.keep_e_mm = SHORTEN, kept_e
                ln.reason = f"{what} ({e:+.5g} mm cut to {kept_e:+.5g} mm)"

    def _first_retraction(self, gap: list[_Line], split: int) -> float:
        for ln in gap[split:]:
            if ln.row is not None and ln.row["kind"] == Kind.RETRACT and not ln.tower:
                return -float(ln.row["e_mm"])
        return 0.0

    # -- writing -----------------------------------------------------------------------------------
    def _write(self, ln: _Line, out: list[str]) -> None:
        a = ln.action
        if a == DROP:
            self._dropped(ln)
            self._note(ln, "removed", float(ln.row["e_mm"]) if ln.row is not None else 0.0)
            self.report.lines_removed += 1
            return
        if a == REWRITE:
            self._note(ln, "rewritten", 0.0)
            self._close_block()
            out.append(ln.text)
            return
        self._sync(ln, out)
        if a == SHORTEN:
            self._shorten(ln, out)
            return
        if ln.raw[:1] != ";" and ln.raw.strip() and not ln.tower:
            self._close_block()
        out.append(ln.raw)

    def _dropped(self, ln: _Line) -> None:
        r = ln.row
        words = None
        if r is not None:
            if r["kind"] not in (Kind.RETRACT, Kind.UNRETRACT) and self._xyz_clean is None:
                self._xyz_clean = (float(r["x0"]), float(r["y0"]), float(r["z0"]))
            self._de_mm += float(r["e_mm"])
            words = self._words(ln)
        elif ln.raw[:1] != ";" and _MOTION_HEAD.match(ln.raw):
            words = self._words(ln)
        if words is not None and "F" in words:
            self._feed_stale = True

    def _words(self, ln: _Line) -> dict:
        return lex(ln.raw, file=self.file, line_no=ln.no).words

    def _sync(self, ln: _Line, out: list[str]) -> None:
        """Before a kept line, put back what removed lines changed and this line depends on."""
        if self._xyz_clean is None and abs(self._de_mm) <= _EPS_MM and not self._feed_stale:
            return
        raw = ln.raw
        r = ln.row
        if r is None:
            if ln.code == "G92":
                w = ln.words or {}
                if not w or any(a in w for a in "XYZ"):
                    self._sync_xyz(ln, None, out)
                if not w or "E" in w:
                    self._de_mm = 0.0
                return
            if raw[:1] == ";" or not _MOTION_HEAD.match(raw):
                return
            w = self._words(ln)  # a motion line that moves nothing in the original
            if "E" in w and abs(self._de_mm) > _EPS_MM and not ln.rel_e:
                self._insert(f"G92 E{w['E']}", "E as before the removed lines", out)
                self._de_mm = 0.0
            if "F" in w:
                self._feed_stale = False
            return
        w = self._words(ln)
        kind = int(r["kind"])
        flags = int(r["flags"])
        k = 25.4 if flags & FLAG_INCH else 1.0
        # A line that moves, or that names an axis (a retract written "G1 X1 Y0 E0.5" at the spot
        # it is already at would move, and extrude, from where the removed moves left the nozzle).
        if self._xyz_clean is not None and (
                kind not in (Kind.RETRACT, Kind.UNRETRACT, Kind.FW_RETRACT, Kind.FW_UNRETRACT)
                or any(a in w for a in "XYZ")):
            named = set()
            if kind in (Kind.TRAVEL, Kind.WIPE, Kind.HOME) and not r["arc"] and not (
                    flags & FLAG_REL_XYZ):
                named = {a for a in "XYZ" if a in w}
                if kind == Kind.HOME and not named:
                    named = {"X", "Y", "Z"}
            self._sync_xyz(ln, named, out)
        if "E" in w and abs(self._de_mm) > _EPS_MM and not (flags & FLAG_REL_E):
            dec = max(number_decimals(w["E"]), 5)
            self._insert(f"G92 E{fmt_number(float(r['e0']) / k, dec)}",
                         "E as before the removed lines", out)
            self._de_mm = 0.0
        if self._feed_stale:
            if "F" not in w:
                self._insert(f"G1 F{fmt_number(float(r['feed_mm_s']) * 60.0 / k, 3)}",
                             "feed rate as before the removed lines", out)
            self._feed_stale = False

    def _sync_xyz(self, ln: _Line, named: set | None, out: list[str]) -> None:
        clean = self._xyz_clean
        if clean is None:
            return
        r = ln.row
        if r is not None:
            target = (float(r["x0"]), float(r["y0"]), float(r["z0"]))
            flags = int(r["flags"])
        else:
            target = ln.pos
            flags = FLAG_REL_XYZ if ln.rel_xyz else 0
            if target is None:
                return
        k = 25.4 if flags & FLAG_INCH else 1.0
        off = self._offset_at(ln.no - 1)  # the travel goes before the line (and before a G92's offset)
        words = []
        for ax, letter in enumerate("XYZ"):
            if named and letter in named:
                continue
            if abs(target[ax] - clean[ax]) <= 1e-9:
                continue
            if flags & FLAG_REL_XYZ:
                v = (target[ax] - clean[ax]) / k
            else:
                v = (target[ax] - off[ax]) / k
            words.append(f"{letter}{fmt_number(v, 5)}")
        if words:
            self._insert("G0 " + " ".join(words), "back to where the removed moves ended", out)
        self._xyz_clean = None

    def _offset_at(self, line_no: int) -> tuple[float, float, float]:
        log = self._reader.offset_log
        j = bisect.bisect_right(log, line_no, key=lambda item: item[0]) - 1
        return log[max(j, 0)][1]

    def _shorten(self, ln: _Line, out: list[str]) -> None:
        r = ln.row
        flags = int(r["flags"])
        k = 25.4 if flags & FLAG_INCH else 1.0
        e = float(r["e_mm"])
        kept = ln.keep_e_mm
        self._note(ln, "shortened", e - kept)
        self._close_block()
        if flags & FLAG_REL_E:
            code = _code_part(ln.raw)
            m = _E_WORD.search(code)
            dec = max(number_decimals(m.group(2)), 5)
            new = code[:m.start(2)] + fmt_number(kept / k, dec) + code[m.end(2):]
            out.append(f"{new.rstrip()} {MARK}: {ln.reason}{line_ending(ln.raw) or self._nl}")
            self._de_mm += e - kept
            self.report.lines_inserted += 1
            self.report.lines_removed += 1
            return
        # Absolute E: start the move from where it then covers only the kept length; the line itself
        # stays as the slicer wrote it and the E axis ends where the slicer expects it.
        m = _E_WORD.search(_code_part(ln.raw))
        dec = max(number_decimals(m.group(2)), 5)
        start = (float(r["e0"]) + e - kept) / k
        self._insert(f"G92 E{fmt_number(start, dec)}", ln.reason, out)
        self._de_mm = 0.0
        out.append(ln.raw)

    def _insert(self, code: str, why: str, out: list[str]) -> None:
        out.append(f"{code} {MARK}: {why}{self._nl}")
        self.report.lines_inserted += 1

    # -- report ------------------------------------------------------------------------------------
    def _note(self, ln: _Line, action: str, e_mm: float) -> None:
        key = (ln.reason.split(" (")[0], action)
        b = self._block
        text = ln.raw.strip()
        if b is not None and self._block_key == key:
            b.last_line = ln.no
            b.lines += 1
            b.e_mm += e_mm
            if b.excerpt.count(" | ") < 2 and len(b.excerpt) < 70:
                b.excerpt += " | " + text
            return
        b = RemovedBlock(ln.no, ln.no, ln.reason, text, 1, e_mm, action)
        self.report.blocks.append(b)
        self._block, self._block_key = b, key

    def _close_block(self) -> None:
        self._block = self._block_key = None

    def _finish_report(self) -> None:
        for b in self.report.blocks:
            b.e_mm = round(b.e_mm, 6)
            if len(b.excerpt) > 80:
                b.excerpt = b.excerpt[:77] + "..."
        if self._tower_ranges:
            self.report.wipe_tower = True
            for slicer, (lo, hi) in self._tower_ranges.items():
                n = sum(b.lines for b in self.report.blocks if b.reason == "wipe/prime tower")
                self.report.warnings.append(
                    f"{self.file}:{lo}-{hi}: the slice has a wipe/prime tower ({n} lines removed); a "
                    f"one-nozzle print does not need it - switch it off in {TOWER_SETTINGS[slicer]}")
        unknown = sorted(self._seen_tools - self.tools)
        if unknown and self.tools:
            self.report.warnings.append(
                f"{self.file}: the file selects {', '.join(f'T{t}' for t in unknown)}, which "
                "--poles-from-tools does not name")


def _is_zero(text: str) -> bool:
    try:
        return float(text) == 0.0
    except ValueError:
        return False


def _code_part(raw: str) -> str:
    body = raw.rstrip("\r\n")
    semi = body.find(";")
    return (body if semi < 0 else body[:semi]).rstrip()
