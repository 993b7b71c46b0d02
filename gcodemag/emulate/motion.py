"""How long the virtual printer's moves take: each move at its feed rate, from rest to rest.

Why not the simulator's planner (:mod:`gcodemag.sim.planner`): that planner times a file the way
Marlin does, with the profile's accelerations and jerk or junction deviation, and with look-ahead over
the whole planner buffer, in numpy passes over a chunk of moves. The virtual printer cannot wait for a
chunk: it must take each line as it arrives and answer it in real time (``ok``, ``P``/``B`` free counts,
a full planner that blocks), before the host has sent the next one, so a move's duration can only
depend on the moves before it. Its settings (:class:`~gcodemag.emulate.config.EmulatorConfig`) have no
accelerations either. What its timing has to get right is the rate at which its planner queue drains,
which is what a host's flow control sees; the planner's trapezoids would change print times, not that.
So the virtual printer keeps this one constant-feed model, :meth:`MotionState.move_time_s`.

Positions are logical millimetres (G92 sets them, no offsets kept: only differences matter here), feed
rates mm/min as in G-code. G20 inches are not followed; G2/G3 in R form are timed as straight lines.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from gcodemag.gcode.arcs import arc_geometry
from gcodemag.gcode.modes import EMode

__all__ = ["MotionState", "DEFAULT_FEED_MM_MIN"]

#: Feed rate before any F word (Marlin/src/module/motion.cpp: feedrate_mm_s = MMM_TO_MMS(1500)).
DEFAULT_FEED_MM_MIN = 1500.0


class MotionState:
    """Position, feed rate and G90/G91/M82/M83 modes (``firmware``'s rule, see :class:`EMode`)."""

    def __init__(self, firmware: str) -> None:
        self.modes = EMode(firmware)
        self.pos_mm = {"X": 0.0, "Y": 0.0, "Z": 0.0, "E": 0.0}
        self.feed_mm_min = DEFAULT_FEED_MM_MIN

    def reset_modes(self) -> None:
        """Absolute on every axis again (a reboot; the position and feed rate are kept)."""
        self.modes = EMode(self.modes.firmware)

    def home(self) -> None:
        for axis in "XYZ":
            self.pos_mm[axis] = 0.0

    def set_position(self, numbers: Mapping[str, float]) -> None:
        """G92 on the axes given."""
        for axis in "XYZE":
            if axis in numbers:
                self.pos_mm[axis] = numbers[axis]

    def move_time_s(self, code: str, numbers: Mapping[str, float]) -> float:
        """Move to the G0-G3 target in ``numbers`` and return how long that takes at the feed rate.

        The length is the XYZ path (an I/J arc's sweep, helical in Z) or, for a move of E alone, the
        filament length.
        """
        pos = self.pos_mm
        if "F" in numbers and numbers["F"] > 0:
            self.feed_mm_min = numbers["F"]  # Marlin ignores F <= 0 (gcode.cpp, get_destination_from_command)
        start = dict(pos)
        rel = self.modes.rel_xyz
        for axis in "XYZ":
            if axis in numbers:
                pos[axis] = start[axis] + numbers[axis] if rel else numbers[axis]
        if "E" in numbers:
            pos["E"] = start["E"] + numbers["E"] if self.modes.rel_e else numbers["E"]
        dx, dy, dz = (pos[a] - start[a] for a in "XYZ")
        if code in ("G2", "G3") and ("I" in numbers or "J" in numbers):
            radius, _, sweep = arc_geometry(0.0, 0.0, dx, dy, numbers.get("I", 0.0), numbers.get("J", 0.0),
                                            code == "G2")
            length = math.hypot(radius * abs(sweep), dz)
        else:
            length = math.sqrt(dx * dx + dy * dy + dz * dz)
        if length == 0.0:
            length = abs(pos["E"] - start["E"])
        return length / (self.feed_mm_min / 60.0)
