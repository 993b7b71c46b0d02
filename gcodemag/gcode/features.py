"""Facts about slicer output shared by every reader of G-code (process, check, preview, stream).

Kept here, below both the processor and the simulator, so that neither has to import the other.
"""

from __future__ import annotations

from typing import Iterable, Sequence

import numpy as np

__all__ = ["PAUSE_CODES", "NON_OBJECT_FEATURES", "NO_EXTRUSION_WHY", "is_object_feature",
           "object_feature_mask"]

#: Commands that stop the print for the user: the coil goes off before them (M0/M1 user wait, M25
#: SD pause, M125 park, M226 pin wait, M600 filament change, M601 Prusa pause, Klipper's PAUSE).
PAUSE_CODES = frozenset({"M0", "M1", "M25", "M125", "M226", "M600", "M601", "PAUSE"})

#: Why a file can hold no extrusion move, said wherever that stops a command.
NO_EXTRUSION_WHY = ("no move advances E: the file has no E axis (a laser, CNC or plotter file, or a "
                    "slicer set to no extruder), or only travels; slice the part for an extruder")

#: Slicer feature names (lower-case substrings) that are not the object: left out of frame="part".
#: PrusaSlicer marks its start G-code (the purge line) as ;TYPE:Custom.
NON_OBJECT_FEATURES = ("skirt", "brim", "wipe", "prime", "purge", "custom")


def is_object_feature(name: str) -> bool:
    """True when a ``;TYPE:`` feature name is part of the printed object (not skirt, brim, ...)."""
    low = name.lower()
    return not any(s in low for s in NON_OBJECT_FEATURES)


def object_feature_mask(features: Sequence[str], feature_ids: Iterable[int] | np.ndarray) -> np.ndarray:
    """For move records' ``feature`` column (-1: before any feature comment): True where the move
    belongs to an object feature. Moves before the first comment are *not* object moves here."""
    ids = np.asarray(feature_ids)
    table = np.array([is_object_feature(f) for f in features] + [False], dtype=bool)
    return table[np.where(ids >= 0, ids, len(features))]
