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

import math
from dataclasses import dataclass, field
from typing import Iterable

import numpy as np

from ..errors import ParseError
from .features import FEATURE_PREFIXES as _FEATURE_PREFIXES
from .features import LAYER_PREFIXES as _LAYER_PREFIXES
from .lexer import _col_of, lex

__all__ = ["Kind", "MOVE_DTYPE", "Chunk", "GcodeReader", "EMode", "FIRMWARES", "marks_features", "BOM",
           "FLAG_REL_XYZ", "FLAG_REL_E", "FLAG_INCH"]


class Kind:
    """Move kinds (int8 codes in ``MOVE_DTYPE['kind']``)."""

    TRAVEL = 0        #: displacement, no E
    EXTRUDE = 1       #: displacement and E increasing
    RETRACT = 2       #: E decreasing, no displacement
    UNRETRACT = 3     #: E increasing, no displacement
    WIPE = 4          #: displacement with E decreasing (PrusaSlicer's wipe)
    FW_RETRACT = 5    #: G10
    FW_UNRETRACT = 6  #: G11
    HOME = 7          #: G28
    NAMES = ("travel", "extrude", "retract", "unretract", "wipe", "fw_retract", "fw_unretract", "home")


FLAG_REL_XYZ = 1
FLAG_REL_E = 2
FLAG_INCH = 4

#: One record per motion line. Positions are machine mm; ``e0`` is the logical E before the move (mm).
MOVE_DTYPE = np.dtype([
    ("line", np.int64),        # 1-based line number in the file
    ("idx", np.int32),         # index of the line within its chunk
    ("kind", np.int8),
    ("arc", np.int8),          # 0 line, 2 clockwise, 3 counter-clockwise
    ("flags", np.uint8),       # FLAG_* modes in force for this line
    ("feature", np.int16),     # index into GcodeReader.features (slicer ;TYPE: comment), -1 unknown
    ("x0", np.float64), ("y0", np.float64), ("z0", np.float64),
    ("x1", np.float64), ("y1", np.float64), ("z1", np.float64),
    ("e_mm", np.float64), ("e0", np.float64),
    ("feed_mm_s", np.float64),
    ("cx", np.float64), ("cy", np.float64),  # arc centre, machine mm
    ("turns", np.int16),       # extra full turns of an arc (G2/G3 P word minus one)
    ("tool", np.int8),         # active tool (T0, T1, ...), -1 before any T command
])

#: Bounds on machine positions (X, Y, Z, an arc's centre; 1 km) and on E (1,000 km of filament).
MAX_POSITION_MM = 1e6
MAX_E_MM = 1e9
#: The highest tool number the ``tool`` column holds (int8).
MAX_TOOL = 127
#: Marlin's bound on a G2/G3 P word (gcode/motion/G2_G3.cpp, ARC_P_CIRCLES).
MAX_ARC_P = 100
_MOTION = {"G0": 0, "G1": 1, "G2": 2, "G3": 3}
BOM = "\ufeff"  # UTF-8 byte-order mark, as Python decodes it
_PLAIN_HEADS = ("G1 ", "G0 ")
_E_MODE = ("M82", "M83")
_MODE_CODES = frozenset(("G90", "G91", "M82", "M83"))
#: Codes whose effect on the reader goes beyond their event (not cached by text, see _event_line).
_STATEFUL = _MODE_CODES | frozenset(("G20", "G21", "G92", "G28", "G10", "G11"))
_EVENTS_SEEN_MAX = 4096
# Plain motion lines hold only G0/G1 and X Y Z E F words with plain numbers; anything else (a letter
# without a number, exponents, nan, checksums, lower case) sends the run to the careful path.
_PLAIN_BYTES = b"GXYZEF0123456789. -\r\n"
_NUMBER_BYTES = b"0123456789.- \r"
_COLUMN_OF = np.full(256, 5, dtype=np.int64)  # table column of each axis word letter
for _k, _c in enumerate(b"XYZEF"):
    _COLUMN_OF[_c] = _k
_LETTERS_TO_SPACE = bytes.maketrans(b"GXYZEF\n\r", b"        ")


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


#: Firmwares whose E-mode rule :class:`EMode` models (a profile's ``firmware``).
FIRMWARES = ("marlin", "klipper", "reprapfirmware")


class EMode:
    """G90/G91 and M82/M83, and whether E is relative, exactly as each firmware decides it.

    - ``marlin`` (Marlin 2: ``Marlin/src/gcode/gcode.cpp`` sends G90/G91 to ``set_relative_mode``,
      ``gcode.h`` defines it and ``axis_is_relative``; ``units/M82_M83.cpp``): G90/G91 overwrite
      the whole ``axis_relative`` word, the E axis bit included, and clear the ``E_MODE_ABS`` /
      ``E_MODE_REL`` bits that M82/M83 set. E is relative if ``E_MODE_REL``, absolute if
      ``E_MODE_ABS``, else it follows the last G90/G91. So the later of G90/G91 and M82/M83
      wins: ``M82 G91`` makes E relative, ``M83 G90`` makes it absolute.
    - ``klipper`` (``klippy/extras/gcode_move.py``: ``cmd_G90``/``cmd_G91`` set ``absolute_coord``,
      ``cmd_M82``/``cmd_M83`` set ``absolute_extrude``, ``cmd_G1`` takes E as relative when
      ``not absolute_coord or not absolute_extrude``): G91 makes E relative whatever M82 said, G90
      gives back the M82/M83 state, and M83 keeps E relative under G90.
    - ``reprapfirmware`` (``src/GCodes/GCodes2.cpp``: G90/G91 set ``axesRelative`` only, M82/M83
      set ``drivesRelative``): G90/G91 never touch E.

    All three start absolute on every axis and E (Marlin's default ``AXIS_RELATIVE_MODES``).
    """

    __slots__ = ("firmware", "rel_xyz", "_e")

    def __init__(self, firmware: str = "marlin") -> None:
        if firmware not in FIRMWARES:
            raise ValueError(f"unknown firmware {firmware!r} (one of {', '.join(FIRMWARES)})")
        self.firmware = firmware
        self.rel_xyz = False
        #: marlin: None (follows G90/G91), True (E_MODE_REL) or False (E_MODE_ABS);
        #: klipper: not absolute_extrude; reprapfirmware: drivesRelative.
        self._e: bool | None = None if firmware == "marlin" else False

    def command(self, code: str) -> None:
        """Apply G90, G91, M82 or M83 (any other code is ignored)."""
        if code == "G90" or code == "G91":
            self.rel_xyz = code == "G91"
            if self.firmware == "marlin":
                self._e = None  # set_relative_mode() rewrites axis_relative: E_MODE bits cleared
        elif code == "M82" or code == "M83":
            self._e = code == "M83"

    @property
    def rel_e(self) -> bool:
        if self.firmware == "marlin":
            return self.rel_xyz if self._e is None else self._e
        if self.firmware == "klipper":
            return self.rel_xyz or bool(self._e)
        return bool(self._e)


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
        # Plain motion lines ("G1 X.. Y.. E..", no comment) are the bulk of every file: they are read
        # in runs, in bulk (_read_run). Only the other lines are visited one by one.
        n = len(lines)
        heads = _PLAIN_HEADS
        others = [i for i, raw in enumerate(lines) if not raw.startswith(heads) or ";" in raw]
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
            if raw.startswith(heads):  # a motion line with a comment: the run reads its code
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
        block = self._read_run("".join(text[start:end]), lines, run, feature_at, start_feature, first)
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

    def _read_run(self, text, lines, run, feature_at, start_feature, first):
        """Parse plain G0/G1 lines at once. Returns records, or None if a line is not plain."""
        if self.inch or not self.vectorised or not text.isascii():
            return None
        raw = text.encode("ascii")
        if raw.translate(None, _PLAIN_BYTES):
            return None
        if not raw.endswith(b"\n"):
            raw += b"\n"
        # G0 and G1 move alike here: drop the command word so only the axis words are parsed.
        raw = raw.replace(b"G1 ", b"   ").replace(b"G0 ", b"   ")
        if b"G" in raw:
            return None
        # Letters and numbers apart, in C: the letters (and line ends) as byte codes, the numbers
        # split out and parsed by numpy (correctly rounded, as float() would). One number per
        # letter, in order, proves every word is letter + number.
        codes = np.frombuffer(raw.translate(None, _NUMBER_BYTES), dtype=np.uint8)
        try:  # unreadable numbers ("1..2", "-", "1-2") raise and take the careful path
            vals = np.array(raw.translate(_LETTERS_TO_SPACE).split(), dtype=np.float64)
        except ValueError:
            return None
        if not np.isfinite(vals).all():
            return None  # 400 digits make an infinite float: the lexer refuses it, with a column
        ends = codes == 10
        words = ~ends
        tags = codes[words]
        if len(vals) != len(tags):
            return None
        n = len(codes) - len(tags)
        if n != len(run):
            return None
        line_of = np.cumsum(ends)[words]
        x, y, z, e = self.pos
        rel, rel_e = self.rel_xyz, self.rel_e
        # One table, a row per letter, a column per line (column 0: the state before the run); words
        # scattered in with one assignment, absent words NaN.
        table = np.full((6, n + 1), np.nan)
        table[:, 0] = (x, y, z, e, np.nan, 0.0)
        table[_COLUMN_OF[tags], line_of + 1] = vals
        if (table[4] <= 0).any():
            return None  # F0 or a negative F: the careful path follows the firmware's rule
        relative = (rel, rel, rel, rel_e, False)
        steps = np.arange(n + 1)
        for k in range(5):
            col = table[k]
            if relative[k]:  # summed in order from the start, exactly as move after move would
                table[k] = np.cumsum(np.nan_to_num(col))
            else:  # modal words: the last value given holds (forward fill)
                missing = np.isnan(col)
                if missing.any():
                    last = np.where(missing, 0, steps)
                    np.maximum.accumulate(last, out=last)
                    table[k] = col[last]
        nx, ny, nz, ne = table[0, 1:], table[1, 1:], table[2, 1:], table[3, 1:]
        ox, oy, oz = self.offset
        if (max(np.abs(nx + ox).max(), np.abs(ny + oy).max(), np.abs(nz + oz).max()) > MAX_POSITION_MM
                or np.abs(ne).max() > MAX_E_MM):
            return None  # out of range: the careful path names the line and the word
        px, py, pz, pe = table[0, :-1], table[1, :-1], table[2, :-1], table[3, :-1]
        fcol = table[4, 1:]
        feed = np.where(np.isnan(fcol), self.feed_mm_s, fcol / 60.0)
        de = ne - pe
        moved = (nx != px) | (ny != py) | (nz != pz)
        kind = np.where(moved, np.where(de > 0, Kind.EXTRUDE, np.where(de < 0, Kind.WIPE, Kind.TRAVEL)),
                        np.where(de > 0, Kind.UNRETRACT, np.where(de < 0, Kind.RETRACT, -1)))
        self.pos = [float(nx[-1]), float(ny[-1]), float(nz[-1]), float(ne[-1])]
        self.feed_mm_s = float(feed[-1])
        self.motion = 1 if lines[run[-1]][1] == "1" else 0
        keep = kind >= 0
        idx = run
        out = np.zeros(int(keep.sum()), dtype=MOVE_DTYPE)
        out["idx"] = idx[keep]
        out["line"] = out["idx"] + first
        out["kind"] = kind[keep]
        out["flags"] = self._flags()
        if feature_at:
            change_idx = np.array([i for i, _ in feature_at])
            change_val = np.array([start_feature] + [f for _, f in feature_at])
            out["feature"] = change_val[np.searchsorted(change_idx, out["idx"], side="right")]
        else:
            out["feature"] = start_feature
        out["x0"], out["y0"], out["z0"] = px[keep] + ox, py[keep] + oy, pz[keep] + oz
        out["x1"], out["y1"], out["z1"] = nx[keep] + ox, ny[keep] + oy, nz[keep] + oz
        out["e_mm"] = de[keep]
        out["e0"] = pe[keep]
        out["feed_mm_s"] = feed[keep]
        out["tool"] = self.tool
        return out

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

    def _check_range(self, nx, ny, nz, ne, words, raw, line_no, letters="XYZ") -> None:
        """A position no printer reaches is refused, as Klipper refuses a move out of its axes'
        range (klippy/toolhead.py move_error "Move out of range"). The bound keeps every length
        and time computed from positions finite (X1e308 to X-1e308 is an infinite move)."""
        ox, oy, oz = self.offset
        for letter, v in zip(letters + "E", (nx + ox, ny + oy, nz + oz, ne)):
            bound = MAX_E_MM if letter == "E" else MAX_POSITION_MM
            if abs(v) > bound:
                col = _col_of(raw, letter) if letter in words else 1
                raise ParseError(f"move out of range: {letter} reaches {v:.10g} mm (gcodemag takes "
                                 f"positions within +-{bound:g} mm)", file=self.file, line=line_no,
                                 col=col, source_line=raw)

    def _number(self, words: dict[str, str], letter: str) -> float:
        return float(words[letter])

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
            self._set_position(words, line_no, raw)
        elif code == "G28":
            self._home(i, line_no, words, rows)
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

    def _set_position(self, words: dict[str, str], line_no: int, raw: str = "") -> None:
        k = self._scale()
        if not words:  # bare G92: all axes to zero
            words = {"X": "0", "Y": "0", "Z": "0", "E": "0"}
        for letter in "XYZE":
            v = float(words.get(letter) or 0) * k
            bound = MAX_E_MM if letter == "E" else MAX_POSITION_MM
            if abs(v) > bound:
                raise ParseError(f"G92 {letter}{words[letter]}: out of range (gcodemag takes positions "
                                 f"within +-{bound:g} mm)", file=self.file, line=line_no,
                                 col=_col_of(raw, letter), source_line=raw)
        for axis, letter in enumerate("XYZ"):
            if letter in words:
                machine = self.pos[axis] + self.offset[axis]
                self.pos[axis] = float(words[letter] or 0) * k
                self.offset[axis] = machine - self.pos[axis]
        if "E" in words:
            self.pos[3] = float(words["E"] or 0) * k
        self._log_offset(line_no)

    def _home(self, i, line_no, words, rows) -> None:
        axes = [a for a in "XYZ" if a in words] or ["X", "Y", "Z"]
        x0, y0, z0 = self.machine_position()
        for axis, letter in enumerate("XYZ"):
            if letter in axes:
                self.pos[axis] = 0.0
                self.offset[axis] = 0.0
        self._log_offset(line_no)
        x1, y1, z1 = self.machine_position()
        rows.append((line_no, i, Kind.HOME, 0, self._flags(), self.feature,
                     x0, y0, z0, x1, y1, z1, 0.0, self.pos[3], self.feed_mm_s, 0.0, 0.0, 0, self.tool))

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
        self._check_range(nx, ny, nz, ne, words, raw, line_no)
        if motion < 2:
            self._emit(i, line_no, rows, nx, ny, nz, ne, 0, 0.0, 0.0, 0)
            return
        p_word = vals.get("P", 1.0)
        if not 0 <= p_word <= MAX_ARC_P:
            # Marlin (gcode/motion/G2_G3.cpp, ARC_P_CIRCLES) refuses P outside 0..100 with
            # STR_ERR_ARC_ARGS and moves nothing.
            raise ParseError(f"G{motion} P{words['P']}: the number of turns must be 0..{MAX_ARC_P}",
                             file=self.file, line=line_no, col=_col_of(raw, "P"), source_line=raw)
        turns = max(int(p_word) - 1, 0)
        if "R" in vals:
            cx, cy = _centre_from_radius(x, y, nx, ny, vals["R"] * k, motion == 2, raw, line_no,
                                         self.file, unit_mm=k)
        elif "I" in vals or "J" in vals:
            if vals.get("I", 0.0) == 0.0 and vals.get("J", 0.0) == 0.0:
                # A zero centre offset is no arc: Marlin (gcode/motion/G2_G3.cpp: `if (arc_offset)
                # ... else SERIAL_ERROR_MSG(STR_ERR_ARC_ARGS)`) refuses it, as Klipper
                # (extras/gcode_arcs.py) refuses an arc without a usable I/J offset.
                raise ParseError(f"G{motion} with a zero I/J centre offset is not an arc",
                                 file=self.file, line=line_no,
                                 col=_col_of(raw, "I" if "I" in words else "J"), source_line=raw)
            cx, cy = x + vals.get("I", 0.0) * k, y + vals.get("J", 0.0) * k
            self._check_range(cx, cy, 0.0, 0.0, words, raw, line_no, letters="IJ")
        else:
            raise ParseError(f"G{motion} needs I/J or R", file=self.file, line=line_no, col=1,
                             source_line=raw)
        if abs(math.hypot(nx - cx, ny - cy) - math.hypot(x - cx, y - cy)) > 0.05 * k + 1e-6 * abs(cx):
            col = max(raw.find("I"), raw.find("R"), 0) + 1
            r0, r1 = math.hypot(x - cx, y - cy), math.hypot(nx - cx, ny - cy)
            raise ParseError("arc end point is not on the arc's circle: radius "
                             f"{_length(r0, k)} at the start, {_length(r1, k)} at the end "
                             f"(they may differ by {_length(0.05 * k, k)})",
                             file=self.file, line=line_no, col=col, source_line=raw)
        self._emit(i, line_no, rows, nx, ny, nz, ne, motion, cx, cy, turns)


def _length(v_mm: float, unit_mm: float) -> str:
    """A length for a message in the file's own units: ``0.5 in = 12.7 mm`` after G20, else ``12.7 mm``."""
    return f"{v_mm / unit_mm:.6g} in = {v_mm:.6g} mm" if unit_mm != 1.0 else f"{v_mm:.6g} mm"


def _centre_from_radius(x0, y0, x1, y1, r, clockwise, raw, line_no, file, *,
                        unit_mm: float = 1.0) -> tuple[float, float]:
    """Centre of an R-form arc (Marlin: negative R takes the long way round); lengths in mm,
    ``unit_mm`` the file's unit (25.4 after G20) for the messages."""
    dx, dy = x1 - x0, y1 - y0
    chord = math.hypot(dx, dy)
    if chord == 0.0:
        raise ParseError("an R-form arc cannot be a full circle", file=file, line=line_no,
                         col=raw.upper().find("R") + 1, source_line=raw)
    h2 = r * r - chord * chord / 4.0
    if h2 < -1e-9 * max(1.0, r * r):
        raise ParseError(f"arc radius {_length(abs(r), unit_mm)} is smaller than half the chord "
                         f"({_length(chord / 2, unit_mm)})",
                         file=file, line=line_no, col=raw.upper().find("R") + 1, source_line=raw)
    h = math.sqrt(max(h2, 0.0))
    mx, my = (x0 + x1) / 2.0, (y0 + y1) / 2.0
    ux, uy = -dy / chord, dx / chord  # left normal of the chord
    # The centre lies left of the chord for a short counter-clockwise arc, right for a short clockwise.
    sign = -1.0 if clockwise else 1.0
    if r < 0:
        sign = -sign
    return mx + sign * h * ux, my + sign * h * uy
