"""Modal G-code reader: text lines -> absolute move records, the way a firmware tracks state.

The reader is fed chunks of lines and keeps the modal state between them, so a file of any size is read
in constant memory. For each chunk it returns a :class:`Chunk`: the raw lines (untouched), the motion
records as numpy arrays, and the other commands (``M106``, ``SET_PIN``, ``;TYPE:`` ...) as events.

Coordinates in the records are *machine* (bed) millimetres: G92 offsets and G20 inches are applied, so a
pole map in bed coordinates can be evaluated on them directly. ``e_mm`` is the filament advanced by the
move in millimetres (positive for extrusion), whatever the E mode.

State tracked: G90/G91 and M82/M83 with each firmware's own E-mode rule (:class:`EMode`), G92 on
any axes, G20/G21, modal G0/G1/G2/G3 and F, G2/G3 in I/J and R forms (XY plane), G10/G11 firmware
retraction, G28 homing (to 0 on the homed axes), N words and ``*`` checksums. A UTF-8 byte-order
mark before the first line is read past (``process`` moves it before its header, where the printer
skipping that line loses nothing).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Iterable

import numpy as np

from ..errors import ParseError
from .arcs import arc_centre, arc_turns, check_on_circle
from .features import FEATURE_PREFIXES as _FEATURE_PREFIXES
from .features import LAYER_PREFIXES as _LAYER_PREFIXES
from .lexer import _col_of, lex
from .modes import EMode
from .moves import FLAG_INCH, FLAG_REL_E, FLAG_REL_XYZ, MAX_TOOL, MOVE_DTYPE, Kind
from .plainrun import read_plain_run
from .positions import check_range, home, set_position

__all__ = ["Chunk", "GcodeReader", "marks_features", "BOM"]

_MOTION = {"G0": 0, "G1": 1, "G2": 2, "G3": 3}
BOM = "\ufeff"  # UTF-8 byte-order mark, as Python decodes it
_PLAIN_HEADS = ("G1 ", "G0 ", "G2 ", "G3 ")
_E_MODE = ("M82", "M83")
_MODE_CODES = frozenset(("G90", "G91", "M82", "M83"))
#: Codes whose effect on the reader goes beyond their event (not cached by text, see _event_line).
_STATEFUL = _MODE_CODES | frozenset(("G20", "G21", "G92", "G28", "G10", "G11"))
_EVENTS_SEEN_MAX = 4096


def marks_features(lines: Iterable[str]) -> bool:
    """True if any line is a slicer feature comment (``;TYPE:``, ``;FEATURE:``); reads only up to
    the first one."""
    return any(raw.startswith(_FEATURE_PREFIXES) for raw in lines)


@dataclass(slots=True)
class Chunk:
    """What the reader found in one chunk of lines.

    lines : list of str, exactly as read (line endings kept)
    first_line : 1-based file line number of ``lines[0]``
    moves : (n,) MOVE_DTYPE structured array
    events : list of (idx, code, words) for every non-motion command and layer/feature comment;
        ``code`` is e.g. ``"M106"``, ``"SET_PIN"``, ``";TYPE"`` (words = {"": name}), ``";LAYER"``.
    """

    lines: list[str]
    first_line: int
    moves: np.ndarray
    events: list[tuple[int, str, dict[str, str]]] = field(default_factory=list)


class GcodeReader:
    """Reads G-code chunk by chunk, tracking the modal state between chunks.

    Parameters
    ----------
    file : str
        Name used in error messages.
    firmware : str
        ``marlin``, ``klipper`` or ``reprapfirmware``: whose G90/G91/M82/M83 rule decides whether E
        is relative (see :class:`EMode`).
    g90_sets_e : bool, optional
        Older spelling: False means ``reprapfirmware``, True ``marlin``.
    """

    #: Parse plain motion lines in bulk with numpy (tests switch it off to compare with the lexer).
    vectorised = True

    def __init__(self, *, file: str = "<input>", firmware: str | None = None,
                 g90_sets_e: bool | None = None) -> None:
        self.file = file
        if firmware is None:
            firmware = "reprapfirmware" if g90_sets_e is False else "marlin"
        self.modes = EMode(firmware)
        self.pos = [0.0, 0.0, 0.0, 0.0]      # logical X Y Z E in mm
        self.offset = [0.0, 0.0, 0.0]        # machine = logical + offset (G92 on X/Y/Z)
        self.inch = False
        self.motion = 1
        self.feed_mm_s = 0.0
        self.features: list[str] = []
        self._feature_ids: dict[str, int] = {}
        self.feature = -1
        self.tool = -1
        self.line_no = 0                      # lines read so far
        #: (line number, offset) at every change of the G92/G28 offset; the first entry is line 0.
        self.offset_log: list[tuple[int, tuple[float, float, float]]] = [(0, (0.0, 0.0, 0.0))]
        self._events_seen: dict[str, tuple[str, dict[str, str]]] = {}

    # -- public ------------------------------------------------------------------------------------
    def read_chunk(self, lines: list[str]) -> Chunk:
        """Read the next chunk of lines (in file order). Raises :class:`ParseError` on a bad line."""
        first = self.line_no + 1
        raw_lines = lines
        if first == 1 and lines and lines[0][:1] == BOM:
            # A byte-order mark (an editor's) is no part of the first line's command.
            lines = [lines[0][1:]] + lines[1:]
        segments: list[np.ndarray] = []
        rows: list[tuple] = []           # records of the careful path, in order
        events: list[tuple[int, str, dict[str, str]]] = []
        # Plain motion lines ("G1 X.. Y.. E..", "G2 X.. Y.. I.. J.. E..", no comment) are the bulk of
        # every file: they are read in runs, in bulk (read_plain_run). Only the other lines are
        # visited one by one.
        n = len(lines)
        heads = _PLAIN_HEADS
        # An R or P arc is no plain line: it is read on its own (in a run it would send the whole
        # run to the careful path).
        others = [i for i, raw in enumerate(lines) if not raw.startswith(heads) or ";" in raw
                  or (raw[1] in "23" and ("R" in raw or "P" in raw))]
        motion = np.ones(n, dtype=bool)      # the lines a run reads (commented ones added below)
        motion[others] = False
        others.append(n)
        # A run is every motion line from run_start up to the line that ends it; its text is the
        # lines' own text, a commented motion line's code without its comment, and nothing for the
        # other lines in between (comments, M codes: set to "" here).
        text = list(lines)
        run_start = -1
        feature_at: list[tuple[int, int]] = []
        run_feature = self.feature
        prev = -1
        for i in others:
            if i > prev + 1 and run_start < 0:
                run_start, run_feature = prev + 1, self.feature
            prev = i
            if i == n:
                break
            raw = lines[i]
            c = raw[:1]
            if c == ";":
                text[i] = ""
                if raw.startswith(_FEATURE_PREFIXES) or raw.startswith(_LAYER_PREFIXES):
                    self._comment(i, raw, events)
                    if run_start >= 0:
                        feature_at.append((i, self.feature))
                continue
            if not raw.strip():
                text[i] = ""
                continue
            if raw.startswith(heads) and not (raw[1] in "23" and ("R" in raw or "P" in raw)):
                # a motion line with a comment: the run reads its code
                if run_start < 0:
                    run_start, run_feature = i, self.feature
                motion[i] = True
                text[i] = raw[:raw.find(";")] + "\n"
                continue
            text[i] = ""
            if (c == "M" and not raw.startswith(_E_MODE)) or (c.isalpha() and "_" in raw.split(None, 1)[0]):
                # M codes (but M82/M83) and extended commands change no motion state: they are
                # events, and the run of moves around them goes on.
                self._event_line(i, first + i, raw, rows, events)
                continue
            if run_start >= 0:
                self._flush_run(lines, text, motion, run_start, i, feature_at, run_feature, first, rows,
                                segments)
                run_start, feature_at = -1, []
            self._line(i, first + i, raw, rows, events)
        if run_start >= 0:
            self._flush_run(lines, text, motion, run_start, n, feature_at, run_feature, first, rows,
                            segments)
        if rows:
            segments.append(np.array(rows, dtype=MOVE_DTYPE))
        self.line_no += len(lines)
        if not segments:
            moves = np.zeros(0, dtype=MOVE_DTYPE)
        else:
            moves = segments[0] if len(segments) == 1 else np.concatenate(segments)
        return Chunk(raw_lines, first, moves, events)

    def _flush_run(self, lines, text, motion, start, end, feature_at, start_feature, first, rows,
                   segments) -> None:
        """Read the run of motion lines in lines[start:end] (``motion`` marks them, ``text`` holds
        the code the run reads of each line, "" for the lines between); ``feature_at`` are the
        (index, feature) changes made by comment lines inside it, ``start_feature`` the feature in
        force at its start."""
        if rows:
            segments.append(np.array(rows, dtype=MOVE_DTYPE))
            rows.clear()
        run = start + np.flatnonzero(motion[start:end])
        block = read_plain_run(self, "".join(text[start:end]), lines, run, feature_at, start_feature, first)
        if block is None:  # not all plain after all: read them one by one (errors come from there)
            final = self.feature
            changes = list(feature_at)
            self.feature = start_feature
            for i in run.tolist():
                while changes and changes[0][0] < i:
                    self.feature = changes.pop(0)[1]
                self._line(i, first + i, lines[i], rows, [])
            self.feature = final
        elif len(block):
            segments.append(block)

    @property
    def firmware(self) -> str:
        return self.modes.firmware

    @property
    def g90_sets_e(self) -> bool:
        """Whether G90/G91 can change the E mode (Marlin, Klipper); see :class:`EMode`."""
        return self.modes.firmware != "reprapfirmware"

    @property
    def rel_xyz(self) -> bool:
        return self.modes.rel_xyz

    @property
    def rel_e(self) -> bool:
        return self.modes.rel_e

    def machine_position(self) -> tuple[float, float, float]:
        x, y, z, _ = self.pos
        ox, oy, oz = self.offset
        return x + ox, y + oy, z + oz

    # -- internals ---------------------------------------------------------------------------------
    def _flags(self) -> int:
        return (FLAG_REL_XYZ if self.rel_xyz else 0) | (FLAG_REL_E if self.rel_e else 0) | (
            FLAG_INCH if self.inch else 0)

    def _comment(self, i: int, raw: str, events: list) -> None:
        text = raw.strip()
        for prefix in _FEATURE_PREFIXES:
            if text.startswith(prefix):
                name = text[len(prefix):].strip()
                fid = self._feature_ids.get(name)
                if fid is None:
                    fid = self._feature_ids[name] = len(self.features)
                    self.features.append(name)
                self.feature = fid
                events.append((i, ";TYPE", {"": name}))
                return
        events.append((i, ";LAYER", {"": text}))

    def _emit(self, i, line_no, rows, nx, ny, nz, ne, arc, cx, cy, turns) -> None:
        x, y, z, e = self.pos
        de = ne - e
        moved = nx != x or ny != y or nz != z or (arc and turns)
        if arc and nx == x and ny == y:
            moved = True  # a full circle
        if moved:
            kind = Kind.EXTRUDE if de > 0 else (Kind.WIPE if de < 0 else Kind.TRAVEL)
        elif de > 0:
            kind = Kind.UNRETRACT
        elif de < 0:
            kind = Kind.RETRACT
        else:
            self.pos = [nx, ny, nz, ne]
            return
        ox, oy, oz = self.offset
        rows.append((line_no, i, kind, arc, self._flags(), self.feature,
                     x + ox, y + oy, z + oz, nx + ox, ny + oy, nz + oz, de, e, self.feed_mm_s,
                     cx + ox, cy + oy, turns, self.tool))
        self.pos = [nx, ny, nz, ne]

    def _event_line(self, i: int, line_no: int, raw: str, rows: list, events: list) -> None:
        """:meth:`_line` for an M code or extended command. Those that only make an event (all but
        the mode codes) depend on their text alone, so the (code, words) of each text is kept: a
        processed file repeats a few coil commands by the ten thousand. Callers get their own words."""
        known = self._events_seen.get(raw)
        if known is not None:
            events.append((i, known[0], dict(known[1])))
            return
        n = len(events)
        self._line(i, line_no, raw, rows, events)
        code = events[-1][1] if len(events) == n + 1 else None
        if code is not None and code not in _STATEFUL and not (code[0] == "T" and code[1:].isdigit()):
            if len(self._events_seen) >= _EVENTS_SEEN_MAX:
                self._events_seen.clear()
            self._events_seen[raw] = (events[-1][1], dict(events[-1][2]))

    def _line(self, i: int, line_no: int, raw: str, rows: list, events: list) -> None:
        w = lex(raw, file=self.file, line_no=line_no)
        code = w.code
        if code is None:
            if not w.words:
                return
            code = "G%d" % self.motion  # bare parameters continue the modal motion
        if code in _MOTION:
            self._motion(i, line_no, raw, _MOTION[code], w.words, rows)
            return
        words = w.words
        if code in _MODE_CODES:
            self.modes.command(code)
        elif code == "G20":
            self.inch = True
        elif code == "G21":
            self.inch = False
        elif code[0] == "T" and code[1:].isdigit():
            tool = int(code[1:])
            if tool > MAX_TOOL:
                # Marlin refuses T<n> at or above EXTRUDERS (at most 8, tool_change.cpp:
                # invalid_extruder_error); the tool column holds T0..T127.
                raise ParseError(f"tool {code} out of range (gcodemag follows tools T0..T{MAX_TOOL})",
                                 file=self.file, line=line_no, col=_col_of(raw, "T"),
                                 source_line=raw)
            self.tool = tool
        elif code == "G92":
            set_position(self.pos, self.offset, words, self._scale(), line_no, raw, self.file)
            self._log_offset(line_no)
        elif code == "G28":
            x0, y0, z0 = self.machine_position()
            home(self.pos, self.offset, words)
            self._log_offset(line_no)
            rows.append((line_no, i, Kind.HOME, 0, self._flags(), self.feature, x0, y0, z0,
                         *self.machine_position(), 0.0, self.pos[3], self.feed_mm_s, 0.0, 0.0, 0, self.tool))
        elif code in ("G10", "G11") and not words:
            x, y, z = self.machine_position()
            kind = Kind.FW_RETRACT if code == "G10" else Kind.FW_UNRETRACT
            rows.append((line_no, i, kind, 0, self._flags(), self.feature,
                         x, y, z, x, y, z, 0.0, self.pos[3], self.feed_mm_s, 0.0, 0.0, 0, self.tool))
        events.append((i, code, words))

    def _scale(self) -> float:
        return 25.4 if self.inch else 1.0

    def _log_offset(self, line_no: int) -> None:
        if tuple(self.offset) != self.offset_log[-1][1]:
            self.offset_log.append((line_no, tuple(self.offset)))

    def _motion(self, i, line_no, raw, motion, words, rows) -> None:
        self.motion = motion
        k = self._scale()
        x, y, z, e = self.pos
        rel = self.rel_xyz
        vals = {}
        for letter in "XYZEFIJRP":
            if letter in words:
                vals[letter] = float(words[letter])
        nx = (x + vals["X"] * k if rel else vals["X"] * k) if "X" in vals else x
        ny = (y + vals["Y"] * k if rel else vals["Y"] * k) if "Y" in vals else y
        nz = (z + vals["Z"] * k if rel else vals["Z"] * k) if "Z" in vals else z
        ne = (e + vals["E"] * k if self.rel_e else vals["E"] * k) if "E" in vals else e
        if "F" in vals:
            if vals["F"] > 0:
                self.feed_mm_s = vals["F"] * k / 60.0
            elif self.firmware == "klipper":
                # Klipper (klippy/extras/gcode_move.py, cmd_G1): `if gcode_speed <= 0.: raise
                # gcmd.error("Invalid speed in '%s'")`: the move is refused.
                raise ParseError(f"invalid speed F{words['F']}: Klipper refuses a feed rate <= 0",
                                 file=self.file, line=line_no, col=_col_of(raw, "F"),
                                 source_line=raw)
            # Marlin (gcode/gcode.cpp, get_destination_from_command: `if (parser.floatval('F') > 0)
            # feedrate_mm_s = ...`) ignores F <= 0: the feed rate in force stays.
        check_range(self.offset, nx, ny, nz, ne, words, raw, line_no, self.file)
        if motion < 2:
            self._emit(i, line_no, rows, nx, ny, nz, ne, 0, 0.0, 0.0, 0)
            return
        turns = arc_turns(motion, vals, words, raw, line_no, self.file)
        cx, cy = arc_centre(motion, x, y, nx, ny, vals, words, k, raw, line_no, self.file)
        if "R" not in vals:
            check_range(self.offset, cx, cy, 0.0, 0.0, words, raw, line_no, self.file, letters="IJ")
        check_on_circle(x, y, nx, ny, cx, cy, k, raw, line_no, self.file)
        self._emit(i, line_no, rows, nx, ny, nz, ne, motion, cx, cy, turns)
