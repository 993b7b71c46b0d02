"""The wipe/prime tower of a multi-tool slice: recognised, removed, and reported with the setting
that switches it off.

A tower starts at its feature comment (PrusaSlicer ``;TYPE:Wipe tower``, OrcaSlicer/Bambu
``; FEATURE: Prime tower``, Cura ``;TYPE:PRIME-TOWER``) or at PrusaSlicer's/OrcaSlicer's start
marker, and lasts until the next feature, the next layer, or the end marker of a tower started by
one. Its moves and the travel to it are removed; its temperatures follow the printing tool.

:class:`WipeTower` is the part of :class:`gcodemag.toolchange.cleaner.ToolChangeCleaner` that does
this; it uses the cleaner's tower state (``_tower``, ``_towers``, ``_tower_slicer``,
``_tower_by_marker``, ``_tower_ranges``), ``report``, ``file`` and line ending (``_nl``).
"""

from __future__ import annotations

from ..gcode.reader import Kind
from .gap import (DROP, MOTION_HEAD, TEMP_CODES, TOWER_END, TOWER_FEATURES, TOWER_START, GapLine,
                  decide_temperature)
from .report import TOWER_SETTINGS

__all__ = ["WipeTower"]


class WipeTower:
    """Tower runs and their removal (a base class of the tool-change cleaner)."""

    def _tower_comment(self, ln: GapLine, text: str) -> None:
        """A comment line: does a tower start or end here? Sets ``ln.tower``."""
        if ln.code == ";TYPE":
            name = ln.words[""].lower()
            slicer = next((s for k, s in TOWER_FEATURES.items() if k in name), None)
            if slicer is None:
                self._tower = 0
            elif not self._tower:
                self._start_tower(slicer, ln.no)
        elif ln.code == ";LAYER" or text.startswith(";TIME_ELAPSED:"):
            self._tower = 0  # a tower never outlives its layer (nor eats the end G-code)
        elif text.startswith(TOWER_START) and not self._tower:
            self._start_tower("prusaslicer" if text.startswith("; CP") else "orca", ln.no)
            self._tower_by_marker = True
        ln.tower = self._tower
        # A tower under a feature comment lasts until the next feature: PrusaSlicer prints the
        # tower's brim and sparse layers after "; CP ... END", still under ;TYPE:Wipe tower.
        if self._tower and self._tower_by_marker and text.startswith(TOWER_END):
            self._tower = 0

    def _start_tower(self, slicer: str, line_no: int) -> None:
        self._tower_by_marker = False
        self._towers += 1
        self._tower = self._towers
        self._tower_slicer = slicer
        self._tower_ranges.setdefault(slicer, [0, 0])
        if not self._tower_ranges[slicer][0]:
            self._tower_ranges[slicer][0] = line_no

    def _travel_to_tower(self, gap: list[GapLine], start: int) -> None:
        """The slicer travels to the tower before its feature comment: those travels go too."""
        for ln in reversed(gap[:start]):
            if ln.tower:
                break
            r = ln.row
            if r is None:
                if ln.raw[:1] != ";" and MOTION_HEAD.match(ln.raw):
                    break  # a motion line that moves nothing: leave the search to be safe
                continue
            if r["kind"] == Kind.TRAVEL:
                ln.action, ln.reason = DROP, "wipe/prime tower"
            elif r["kind"] not in (Kind.RETRACT, Kind.UNRETRACT):
                break

    def _tower_line(self, ln: GapLine) -> None:
        if ln.row is not None or (ln.raw[:1] != ";" and MOTION_HEAD.match(ln.raw)):
            ln.action, ln.reason = DROP, "wipe/prime tower"
        elif ln.code in TEMP_CODES:
            decide_temperature(ln, ln.tool if ln.tool >= 0 else 0, self._nl)

    def _tower_warnings(self) -> None:
        """One warning per slicer whose tower the slice holds, naming the setting that removes it."""
        if self._tower_ranges:
            self.report.wipe_tower = True
            for slicer, (lo, hi) in self._tower_ranges.items():
                n = sum(b.lines for b in self.report.blocks if b.reason == "wipe/prime tower")
                self.report.warnings.append(
                    f"{self.file}:{lo}-{hi}: the slice has a wipe/prime tower ({n} lines removed); a "
                    f"one-nozzle print does not need it - switch it off in {TOWER_SETTINGS[slicer]}")
