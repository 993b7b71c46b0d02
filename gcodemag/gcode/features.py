"""Facts about slicer output shared by every reader of G-code (process, check, preview, stream).

Kept here, below both the processor and the simulator, so that neither has to import the other.
"""

from __future__ import annotations

import re
from typing import TYPE_CHECKING, Iterable, Sequence

if TYPE_CHECKING:
    import numpy as np

__all__ = ["PAUSE_CODES", "NON_OBJECT_FEATURES", "NO_EXTRUSION_WHY", "FEATURE_PREFIXES", "LAYER_PREFIXES",
           "LAYER_Z_PREFIXES", "layer_number", "layer_z_mm", "is_object_feature", "object_feature_mask"]

#: Commands that stop the print for the user: the coil goes off before them (M0/M1 user wait, M25
#: SD pause, M125 park, M226 pin wait, M600 filament change, M601 Prusa pause, Klipper's PAUSE).
PAUSE_CODES = frozenset({"M0", "M1", "M25", "M125", "M226", "M600", "M601", "PAUSE"})

#: Why a file can hold no extrusion move, said wherever that stops a command.
NO_EXTRUSION_WHY = ("no move advances E: the file has no E axis (a laser, CNC or plotter file, or a "
                    "slicer set to no extruder), or only travels; slice the part for an extruder")

#: Slicer feature names (lower-case substrings) that are not the object: left out of frame="part".
#: PrusaSlicer marks its start G-code (the purge line) as ;TYPE:Custom.
NON_OBJECT_FEATURES = ("skirt", "brim", "wipe", "prime", "purge", "custom")

# The comment table: every reader (the move reader, the streamer) takes a line starting with one of
# these, exactly as written, for what it says.

#: Feature comments, followed by the feature's name: PrusaSlicer/Orca ``;TYPE:External perimeter``,
#: Cura ``;TYPE:WALL-OUTER``, Bambu/Orca ``; FEATURE: Outer wall``.
FEATURE_PREFIXES = (";TYPE:", "; FEATURE:", ";FEATURE:")

#: Layer comments: PrusaSlicer/Orca ``;LAYER_CHANGE``, Cura/ideaMaker ``;LAYER:<n>``, Bambu
#: ``; CHANGE_LAYER``, and ``;LAYER <n>``. (Cura's ``;LAYER_COUNT:`` and ``;Layer height:`` are not.)
LAYER_PREFIXES = (";LAYER_CHANGE", ";LAYER:", "; CHANGE_LAYER", ";LAYER ")

#: Layer height comments, followed by the height in mm: PrusaSlicer/Orca/ideaMaker ``;Z:0.3``,
#: Bambu ``; Z_HEIGHT: 0.2``.
LAYER_Z_PREFIXES = (";Z:", "; Z_HEIGHT:", ";Z_HEIGHT:")

_NUMBERED_LAYER = re.compile(r";LAYER[: ]\s*(-?\d+)\s*$")
_NUMBER = re.compile(r"\s*(-?\d+(?:\.\d*)?)")


def layer_number(comment: str) -> int | None:
    """The layer a ``;LAYER:<n>`` / ``;LAYER <n>`` comment numbers (Cura counts raft layers below 0),
    None for an unnumbered layer comment (or any other line).

    >>> layer_number(";LAYER:-2"), layer_number(";LAYER_CHANGE")
    (-2, None)
    """
    m = _NUMBERED_LAYER.match(comment)
    return int(m.group(1)) if m else None


def layer_z_mm(comment: str) -> float | None:
    """The height in a layer height comment (:data:`LAYER_Z_PREFIXES`), else None.

    >>> layer_z_mm(";Z:0.3"), layer_z_mm("; Z_HEIGHT: 0.2"), layer_z_mm(";TYPE:Skirt")
    (0.3, 0.2, None)
    """
    for prefix in LAYER_Z_PREFIXES:
        if comment.startswith(prefix):
            m = _NUMBER.match(comment, len(prefix))
            return float(m.group(1)) if m else None
    return None


def is_object_feature(name: str) -> bool:
    """True when a ``;TYPE:`` feature name is part of the printed object (not skirt, brim, ...)."""
    low = name.lower()
    return not any(s in low for s in NON_OBJECT_FEATURES)


def object_feature_mask(features: Sequence[str], feature_ids: Iterable[int] | np.ndarray) -> np.ndarray:
    """For move records' ``feature`` column (-1: before any feature comment): True where the move
    belongs to an object feature. Moves before the first comment are *not* object moves here."""
    import numpy as np  # here, so that the comment table loads without numpy (the streamer reads it)
    ids = np.asarray(feature_ids)
    table = np.array([is_object_feature(f) for f in features] + [False], dtype=bool)
    return table[np.where(ids >= 0, ids, len(features))]
