"""Where a ``frame = "part"`` pole map goes on the bed: the one offset every command uses.

``process`` computes it, rounds it (:func:`gcodemag.gcode.header.round_offset`) and writes it into its
header line; ``check``, ``preview`` and ``stream`` read it back from there, and compute it with this
same function only for a file without that header.
"""

from __future__ import annotations

from typing import Iterable

import numpy as np

from .errors import InputError
from .gcode.features import NON_OBJECT_FEATURES
from .gcode.reader import GcodeReader, Kind
from .polemap.model import PoleMap

__all__ = ["part_offset"]


def part_offset(lines: Iterable[str], pole_map: PoleMap, *, file: str = "<input>",
                firmware: str = "marlin") -> tuple[np.ndarray, list[str]]:
    """Bed offset that puts the map's ``extent`` XY centre on the XY centre of the object's extrusions.

    Skirt, brim, wipe/prime tower and purge lines are left out where the slicer marks them with
    feature comments. Returns (offset (3,), warnings).
    """
    reader = GcodeReader(file=file, firmware=firmware)
    # Two boxes: moves with a feature that is the object, and moves before any feature comment.
    # Which one is the part is known only at the end: the second where the file marks no features
    # at all, otherwise the first (what comes before the first comment is start G-code).
    box = {True: [np.full(2, np.inf), np.full(2, -np.inf)],
           False: [np.full(2, np.inf), np.full(2, -np.inf)]}
    chunk: list[str] = []

    def grow(key, m):
        if not len(m):
            return
        xs = np.concatenate([m["x0"], m["x1"]])
        ys = np.concatenate([m["y0"], m["y1"]])
        lo, hi = box[key]
        box[key] = [np.minimum(lo, [xs.min(), ys.min()]), np.maximum(hi, [xs.max(), ys.max()])]

    def take(ch):
        c = reader.read_chunk(ch)
        m = c.moves[c.moves["kind"] == Kind.EXTRUDE]
        if not len(m):
            return
        bad = [k for k, name in enumerate(reader.features)
               if any(s in name.lower() for s in NON_OBJECT_FEATURES)]
        grow(True, m[~np.isin(m["feature"], bad) & (m["feature"] >= 0)])
        grow(False, m[m["feature"] < 0])

    for raw in lines:
        chunk.append(raw)
        if len(chunk) >= 16384:
            take(chunk)
            chunk = []
    take(chunk)
    marked = bool(reader.features)
    lo, hi = box[marked]
    warnings = []
    if not np.all(np.isfinite(lo)):
        raise InputError("frame = \"part\": the file has no extrusion moves to place the map on",
                         file=file)
    if not marked:
        warnings.append(f"{file}: no feature comments (;TYPE:); skirt and brim could not be left out "
                        "of the part's centre (frame = \"part\")")
    ext_lo, ext_hi = pole_map.extent
    centre = (lo + hi) / 2.0
    map_centre = (ext_lo[:2] + ext_hi[:2]) / 2.0
    return np.array([centre[0] - map_centre[0], centre[1] - map_centre[1], 0.0]), warnings
