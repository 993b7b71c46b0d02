"""The move records the reader makes: their kinds, mode flags, numpy dtype and the bounds on positions."""

from __future__ import annotations

import numpy as np

__all__ = ["Kind", "MOVE_DTYPE", "FLAG_REL_XYZ", "FLAG_REL_E", "FLAG_INCH", "MAX_POSITION_MM", "MAX_E_MM",
           "MAX_TOOL"]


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
