"""The one-nozzle clean-up of a multi-tool slice (painted poles, ``--poles-from-tools``).

The slice holds what a second physical extruder would need and this printer must not do.
:class:`ToolChangeCleaner` is a pure line transform that runs before the Processor and removes it:

- the tool-change retraction and the prime after it, so that the one filament is where the part expects
  it (the E of the part's extrusions is unchanged; see :func:`gcodemag.toolchange.gap.balance`);
- wipe-tower / prime-tower moves (PrusaSlicer ``;TYPE:Wipe tower``, OrcaSlicer/Bambu
  ``; FEATURE: Prime tower``, Cura ``;TYPE:PRIME-TOWER``) up to the next feature comment, and the
  travel to the tower - with a warning naming the setting (:mod:`gcodemag.toolchange.tower`);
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

from typing import Iterable, Iterator

from ..errors import InputError
from ..gcode.header import HEADER_PREFIX
from ..gcode.modes import EMode
from ..gcode.moves import Kind
from ..gcode.reader import GcodeReader
from ..gcode.writer import line_ending
from .gap import CHANGE_COMMENTS, DROP, EPS_MM, REWRITE, SHORTEN, TEMP_CODES, GapLine, balance, decide_temperature
from .report import CleanReport, RemovedBlock
from .resync import Resync
from .tower import WipeTower

__all__ = ["ToolChangeCleaner"]


class ToolChangeCleaner(WipeTower):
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
        self._gap: list[GapLine] = []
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
        self._resync = Resync(self._reader, self.report, file=file)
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
            self._nl = self._resync.nl = line_ending(raws[0]) or "\n"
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
        rs = self._resync
        for i, raw in enumerate(raws):
            k = rows.get(i)
            if (k is not None and kinds[k] == extrude and not self._gap and not self._tower
                    and rs.xyz_clean is None and not rs.feed_stale
                    and abs(rs.de_mm) <= EPS_MM):
                # The common case, one extrusion after another: nothing to decide or put back.
                self._last_row = (moves, k)
                self._block = self._block_key = None
                yield raw
                continue
            ln = GapLine(raw, base + i, row=moves[k] if k is not None else None)
            ev = events.get(i)
            if ev is not None:
                ln.code, ln.words = ev
            self._track(ln)
            if ln.row is not None and ln.row["kind"] == Kind.EXTRUDE and not ln.tower:
                yield from self._close_gap(ln)
            else:
                self._gap.append(ln)

    def _track(self, ln: GapLine) -> None:
        """Tower runs, the active tool, the E mode and the original position at G92 lines."""
        raw = ln.raw
        if raw[:1] == ";":
            self._tower_comment(ln, raw.strip())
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

    # -- deciding ----------------------------------------------------------------------------------
    def _close_gap(self, closing: GapLine | None) -> Iterator[str]:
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
            elif ln.code in TEMP_CODES:
                decide_temperature(ln, first_tool, self._nl, end=closing is None)
            elif changes and ln.raw[:1] == ";" and ln.raw.strip() in CHANGE_COMMENTS:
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
                balance(gap, (changes or towers)[0], self._r_normal_mm, file=self.file,
                        warnings=self.report.warnings)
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

    # -- writing -----------------------------------------------------------------------------------
    def _write(self, ln: GapLine, out: list[str]) -> None:
        a = ln.action
        if a == DROP:
            self._resync.dropped(ln)
            self._note(ln, "removed", float(ln.row["e_mm"]) if ln.row is not None else 0.0)
            self.report.lines_removed += 1
            return
        if a == REWRITE:
            self._note(ln, "rewritten", 0.0)
            self._close_block()
            out.append(ln.text)
            return
        self._resync.sync(ln, out)
        if a == SHORTEN:
            self._note(ln, "shortened", float(ln.row["e_mm"]) - ln.keep_e_mm)
            self._close_block()
            self._resync.shorten(ln, out)
            return
        if ln.raw[:1] != ";" and ln.raw.strip() and not ln.tower:
            self._close_block()
        out.append(ln.raw)

    # -- report ------------------------------------------------------------------------------------
    def _note(self, ln: GapLine, action: str, e_mm: float) -> None:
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
        self._tower_warnings()
        unknown = sorted(self._seen_tools - self.tools)
        if unknown and self.tools:
            self.report.warnings.append(
                f"{self.file}: the file selects {', '.join(f'T{t}' for t in unknown)}, which "
                "--poles-from-tools does not name")


