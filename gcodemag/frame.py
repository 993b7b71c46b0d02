"""Where a ``frame = "part"`` pole map goes on the bed: the one offset every command uses.

``process`` computes it (:func:`part_offset`), rounds it (:func:`gcodemag.gcode.header.round_offset`)
and writes it into its header line; ``check``, ``preview`` and ``stream`` take it from there
(:func:`place_map`), and compute it with this same function only for a file without that header, or
one processed for another map.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from itertools import chain, islice
from pathlib import Path
from typing import Iterable

import numpy as np

from .errors import InputError
from .gcode.features import NO_EXTRUSION_WHY, object_feature_mask
from .gcode.header import HEADER_SCAN_LINES, Header, find_header, round_offset
from .gcode.moves import Kind
from .gcode.reader import GcodeReader
from .polemap.model import PoleMap

__all__ = ["part_offset", "arc_bounds", "move_bounds", "Placement", "place_map", "map_name", "describe_placement",
           "FROM_HEADER", "COMPUTED"]

FROM_HEADER = "header"
COMPUTED = "computed"
_SOURCE_TEXT = {FROM_HEADER: "from the file's header",
                COMPUTED: "computed from the part's extrusions"}
_CHUNK_LINES = 16384


def map_name(pmap: PoleMap) -> str:
    """The map's name as the header records it (its file name)."""
    return Path(str(pmap.source)).name


def arc_bounds(m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """XY bounds of arc move records (``MOVE_DTYPE`` rows with ``arc`` != 0) over the whole sweep.

    The extremes of a circle are at the angles 0, 90, 180 and 270 degrees; those the sweep passes
    through count, besides the end points (a full turn passes through all four).

    Returns (lo (n, 2), hi (n, 2)) in mm.
    """
    x0, y0, x1, y1 = m["x0"], m["y0"], m["x1"], m["y1"]
    cx, cy = m["cx"], m["cy"]
    lo = np.column_stack([np.minimum(x0, x1), np.minimum(y0, y1)])
    hi = np.column_stack([np.maximum(x0, x1), np.maximum(y0, y1)])
    r = np.hypot(x0 - cx, y0 - cy)
    a0 = np.arctan2(y0 - cy, x0 - cx)
    a1 = np.arctan2(y1 - cy, x1 - cx)
    ccw = m["arc"] == 3
    # Swept angle as Marlin and Klipper read it (gcode.arcs.arc_geometry): end == start is a full
    # circle; P adds whole turns.
    sweep = np.where(ccw, np.mod(a1 - a0, 2 * math.pi), np.mod(a0 - a1, 2 * math.pi))
    full = (sweep <= 1e-12) | (m["turns"] > 0)
    start = np.where(ccw, a0, a1)  # walk counter-clockwise from here over |sweep|
    for k, (axis, sign) in enumerate(((0, 1.0), (1, 1.0), (0, -1.0), (1, -1.0))):
        angle = k * math.pi / 2
        passed = full | (np.mod(angle - start, 2 * math.pi) <= sweep)
        centre = cx if axis == 0 else cy
        extreme = centre + sign * r
        if sign > 0:
            hi[:, axis] = np.where(passed, np.maximum(hi[:, axis], extreme), hi[:, axis])
        else:
            lo[:, axis] = np.where(passed, np.minimum(lo[:, axis], extreme), lo[:, axis])
    return lo, hi


def move_bounds(m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(lo (2,), hi (2,)) over straight moves' end points and arcs' true extent."""
    arc = m["arc"] != 0
    xs = np.concatenate([m["x0"][~arc], m["x1"][~arc]])
    ys = np.concatenate([m["y0"][~arc], m["y1"][~arc]])
    lo = np.array([xs.min(), ys.min()]) if len(xs) else np.full(2, np.inf)
    hi = np.array([xs.max(), ys.max()]) if len(xs) else np.full(2, -np.inf)
    if arc.any():
        alo, ahi = arc_bounds(m[arc])
        lo = np.minimum(lo, alo.min(axis=0))
        hi = np.maximum(hi, ahi.max(axis=0))
    return lo, hi


def part_offset(lines: Iterable[str], pole_map: PoleMap, *, file: str = "<input>",
                firmware: str = "marlin") -> tuple[np.ndarray, list[str]]:
    """Bed offset that puts the map's ``extent`` XY centre on the XY centre of the object's extrusions.

    The part's extent is that of its extrusion moves, arcs over their whole sweep (so splitting an
    arc into sub-arcs does not move it). Skirt, brim, wipe/prime tower and purge lines are left out
    where the slicer marks them with feature comments. Returns (offset (3,) mm, warnings).
    """
    reader = GcodeReader(file=file, firmware=firmware)
    # Two boxes: moves with a feature that is the object, and moves before any feature comment.
    # Which one is the part is known only at the end: the second where the file marks no features
    # at all, otherwise the first (what comes before the first comment is start G-code).
    box = {True: [np.full(2, np.inf), np.full(2, -np.inf)],
           False: [np.full(2, np.inf), np.full(2, -np.inf)]}

    def grow(key, m):
        if len(m):
            lo, hi = move_bounds(m)
            box[key] = [np.minimum(box[key][0], lo), np.maximum(box[key][1], hi)]

    it = iter(lines)
    while True:
        chunk = list(islice(it, _CHUNK_LINES))
        c = reader.read_chunk(chunk)
        m = c.moves[c.moves["kind"] == Kind.EXTRUDE]
        if len(m):
            grow(True, m[object_feature_mask(reader.features, m["feature"])])
            grow(False, m[m["feature"] < 0])
        if len(chunk) < _CHUNK_LINES:
            break
    marked = bool(reader.features)
    lo, hi = box[marked]
    warnings = []
    if not np.all(np.isfinite(lo)):
        raise InputError(f"frame = \"part\": nothing to place the map on: {NO_EXTRUSION_WHY}",
                         file=file)
    if not marked:
        warnings.append(f"{file}: no feature comments (;TYPE:); skirt and brim could not be left out "
                        "of the part's centre (frame = \"part\")")
    ext_lo, ext_hi = pole_map.extent
    centre = (lo + hi) / 2.0
    map_centre = (np.asarray(ext_lo)[:2] + np.asarray(ext_hi)[:2]) / 2.0
    return np.array([centre[0] - map_centre[0], centre[1] - map_centre[1], 0.0]), warnings


@dataclass(frozen=True, slots=True)
class Placement:
    """The offset a part-frame map was placed at, and where it came from (``FROM_HEADER`` or
    ``COMPUTED``)."""

    offset_mm: tuple[float, float, float]
    source: str
    warnings: tuple[str, ...] = ()

    def text(self) -> str:
        x, y, z = self.offset_mm
        return f"offset X{x:+.6f} Y{y:+.6f} Z{z:+.6f} mm ({_SOURCE_TEXT[self.source]})"

    def to_dict(self) -> dict:
        return {"offset_mm": list(self.offset_mm), "source": self.source}

    def apply(self, pmap: PoleMap) -> PoleMap:
        """The map at this offset (a map already moved, e.g. by ``process``, is moved the rest)."""
        return pmap.translated(np.subtract(self.offset_mm, pmap.offset_mm))


def place_map(lines: Iterable[str], pmap: PoleMap, *, file: str = "<input>",
              firmware: str = "marlin") -> Placement:
    """Where a ``frame = "part"`` map goes for a file: the offset in the file's header when the file
    was processed for this map (same map file name), else :func:`part_offset`, rounded as ``process``
    rounds it. Reads only the first lines when the header has the offset. The offset is the map's
    total one on the bed, also for a map already moved (``pmap.offset_mm``); place it with
    :meth:`Placement.apply`."""
    it = iter(lines)
    head = list(islice(it, HEADER_SCAN_LINES))
    header = find_header(head)
    warnings: list[str] = []
    if header is not None and header.offset_mm is not None:
        if header.map_name == map_name(pmap):
            return Placement(header.offset_mm, FROM_HEADER)
        warnings.append(_other_map(header, pmap, file))
    rest, more = part_offset(chain(head, it), pmap, file=file, firmware=firmware)
    return Placement(round_offset(rest + pmap.offset_mm), COMPUTED, tuple(warnings + more))


def _other_map(header: Header, pmap: PoleMap, file: str) -> str:
    return (f"{file}:{header.line}: the file was processed for map {header.map_name!r}, not "
            f"{map_name(pmap)!r}: its header's offset is not used; {map_name(pmap)!r} is placed on "
            "the part's extrusions instead")


def describe_placement(path: str, pole_map=None, profile=None) -> str | None:
    """One line saying where a part-frame map goes for ``path`` (for ``stream``): with
    ``pole_map`` (processed on the fly) the offset ``process`` computes; without, the offset in the
    file's header. None for a bed-frame map or a file whose header has no offset."""
    from .files.inputs import open_gcode_lines
    if pole_map is None:
        with open_gcode_lines(path) as lines:
            header = find_header(lines)
        if header is None or header.offset_mm is None:
            return None
        return (f"frame part: map {header.map_name} "
                f"{Placement(header.offset_mm, FROM_HEADER).text()}")
    from .polemap import load_pole_map
    from .profiles import load_profile
    pmap = pole_map if isinstance(pole_map, PoleMap) else load_pole_map(pole_map)
    if pmap.frame != "part":
        return None
    firmware = load_profile(profile).firmware if not hasattr(profile, "firmware") else profile.firmware
    with open_gcode_lines(path) as lines:
        offset, _ = part_offset(lines, pmap, file=path, firmware=firmware)
    return f"frame part: map {map_name(pmap)} {Placement(round_offset(offset), COMPUTED).text()}"
