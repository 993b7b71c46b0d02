"""Putting the machine's axes back after the tool-change clean-up removed lines.

Removed moves leave the cleaned stream's X/Y/Z position, E axis and feed rate different from the
slicer's; before the next kept line that depends on one of them, :class:`Resync` writes the line
that puts it back (a travel, ``G92 E``, ``G1 F``), marked ``; gcodemag: <why>``.
"""

from __future__ import annotations

import bisect

from ..gcode.header import MARK
from ..gcode.lexer import lex, number_decimals
from ..gcode.moves import FLAG_INCH, FLAG_REL_E, FLAG_REL_XYZ, Kind
from ..gcode.reader import GcodeReader
from ..gcode.writer import fmt_number, line_ending
from .gap import E_WORD, EPS_MM, MOTION_HEAD, GapLine, code_part
from .report import CleanReport

__all__ = ["Resync"]


class Resync:
    """The axes' difference from the original, as removed lines leave it, and the lines that undo it.

    ``reader``: the cleaner's reader (its G92/G28 offset log); :attr:`nl` is the file's line ending.
    """

    def __init__(self, reader: GcodeReader, report: CleanReport, *, file: str) -> None:
        self._reader = reader
        self.report = report
        self.file = file
        self.nl = "\n"
        self.xyz_clean: tuple[float, float, float] | None = None  # machine position, if it differs
        self.de_mm = 0.0              # E removed since the E axes last agreed
        self.feed_stale = False       # a removed line set the feed rate

    def dropped(self, ln: GapLine) -> None:
        r = ln.row
        words = None
        if r is not None:
            if r["kind"] not in (Kind.RETRACT, Kind.UNRETRACT) and self.xyz_clean is None:
                self.xyz_clean = (float(r["x0"]), float(r["y0"]), float(r["z0"]))
            self.de_mm += float(r["e_mm"])
            words = self._words(ln)
        elif ln.raw[:1] != ";" and MOTION_HEAD.match(ln.raw):
            words = self._words(ln)
        if words is not None and "F" in words:
            self.feed_stale = True

    def _words(self, ln: GapLine) -> dict:
        return lex(ln.raw, file=self.file, line_no=ln.no).words

    def sync(self, ln: GapLine, out: list[str]) -> None:
        """Before a kept line, put back what removed lines changed and this line depends on."""
        if self.xyz_clean is None and abs(self.de_mm) <= EPS_MM and not self.feed_stale:
            return
        raw = ln.raw
        r = ln.row
        if r is None:
            if ln.code == "G92":
                w = ln.words or {}
                if not w or any(a in w for a in "XYZ"):
                    self._sync_xyz(ln, None, out)
                if not w or "E" in w:
                    self.de_mm = 0.0
                return
            if raw[:1] == ";" or not MOTION_HEAD.match(raw):
                return
            w = self._words(ln)  # a motion line that moves nothing in the original
            if "E" in w and abs(self.de_mm) > EPS_MM and not ln.rel_e:
                self._insert(f"G92 E{w['E']}", "E as before the removed lines", out)
                self.de_mm = 0.0
            if "F" in w:
                self.feed_stale = False
            return
        w = self._words(ln)
        kind = int(r["kind"])
        flags = int(r["flags"])
        k = 25.4 if flags & FLAG_INCH else 1.0
        # A line that moves, or that names an axis (a retract written "G1 X1 Y0 E0.5" at the spot
        # it is already at would move, and extrude, from where the removed moves left the nozzle).
        if self.xyz_clean is not None and (
                kind not in (Kind.RETRACT, Kind.UNRETRACT, Kind.FW_RETRACT, Kind.FW_UNRETRACT)
                or any(a in w for a in "XYZ")):
            named = set()
            if kind in (Kind.TRAVEL, Kind.WIPE, Kind.HOME) and not r["arc"] and not (
                    flags & FLAG_REL_XYZ):
                named = {a for a in "XYZ" if a in w}
                if kind == Kind.HOME and not named:
                    named = {"X", "Y", "Z"}
            self._sync_xyz(ln, named, out)
        if "E" in w and abs(self.de_mm) > EPS_MM and not (flags & FLAG_REL_E):
            dec = max(number_decimals(w["E"]), 5)
            self._insert(f"G92 E{fmt_number(float(r['e0']) / k, dec)}",
                         "E as before the removed lines", out)
            self.de_mm = 0.0
        if self.feed_stale:
            if "F" not in w:
                self._insert(f"G1 F{fmt_number(float(r['feed_mm_s']) * 60.0 / k, 3)}",
                             "feed rate as before the removed lines", out)
            self.feed_stale = False

    def _sync_xyz(self, ln: GapLine, named: set | None, out: list[str]) -> None:
        clean = self.xyz_clean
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
        self.xyz_clean = None

    def _offset_at(self, line_no: int) -> tuple[float, float, float]:
        log = self._reader.offset_log
        j = bisect.bisect_right(log, line_no, key=lambda item: item[0]) - 1
        return log[max(j, 0)][1]

    def shorten(self, ln: GapLine, out: list[str]) -> None:
        r = ln.row
        flags = int(r["flags"])
        k = 25.4 if flags & FLAG_INCH else 1.0
        e = float(r["e_mm"])
        kept = ln.keep_e_mm
        if flags & FLAG_REL_E:
            code = code_part(ln.raw)
            m = E_WORD.search(code)
            dec = max(number_decimals(m.group(2)), 5)
            new = code[:m.start(2)] + fmt_number(kept / k, dec) + code[m.end(2):]
            out.append(f"{new.rstrip()} {MARK}: {ln.reason}{line_ending(ln.raw) or self.nl}")
            self.de_mm += e - kept
            self.report.lines_inserted += 1
            self.report.lines_removed += 1
            return
        # Absolute E: start the move from where it then covers only the kept length; the line itself
        # stays as the slicer wrote it and the E axis ends where the slicer expects it.
        m = E_WORD.search(code_part(ln.raw))
        dec = max(number_decimals(m.group(2)), 5)
        start = (float(r["e0"]) + e - kept) / k
        self._insert(f"G92 E{fmt_number(start, dec)}", ln.reason, out)
        self.de_mm = 0.0
        out.append(ln.raw)

    def _insert(self, code: str, why: str, out: list[str]) -> None:
        out.append(f"{code} {MARK}: {why}{self.nl}")
        self.report.lines_inserted += 1
