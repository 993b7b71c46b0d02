"""The per-move row of the simulator (:data:`SIM_DTYPE`) and the polarity codes the rows use."""

from __future__ import annotations

import numpy as np

__all__ = ["SIM_DTYPE", "POL_CODE", "POL_NAME", "EMPTY_ROWS"]

POL_CODE = {"off": 0, "N": 1, "S": 2}
POL_NAME = ("off", "N", "S")

#: One row per move record (all kinds). ``target``/``realised``: 0 off, 1 N, 2 S, -1 not an extrusion
#: or no pole map. ``mismatch_mm``: length of the move laid down with the wrong polarity.
SIM_DTYPE = np.dtype([
    ("line", np.int64), ("kind", np.int8), ("feature", np.int16),
    ("x0", np.float64), ("y0", np.float64), ("z0", np.float64),
    ("x1", np.float64), ("y1", np.float64), ("z1", np.float64),
    ("e_mm", np.float64), ("length_mm", np.float64),
    ("t0_s", np.float64), ("t1_s", np.float64),
    ("v_in_mm_s", np.float32), ("v_nom_mm_s", np.float32), ("v_out_mm_s", np.float32),
    ("accel_mm_s2", np.float32),
    ("domain", np.int32), ("target", np.int8), ("realised", np.int8), ("mismatch_mm", np.float64),
])

EMPTY_ROWS = np.zeros(0, dtype=SIM_DTYPE)
