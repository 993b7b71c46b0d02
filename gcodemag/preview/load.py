"""Load a G-code file into the :class:`~gcodemag.preview.data.Toolpath` the pictures draw."""

from __future__ import annotations

import os

from ..errors import InputError
from ..polemap import PoleMap
from ..profiles import Profile
from .data import Toolpath

__all__ = ["load_toolpath"]


def load_toolpath(path: str, pole_map: str | os.PathLike | PoleMap | None = None,
                  profile: str | Profile | None = None) -> Toolpath:
    """Read a G-code file into a :class:`Toolpath`, with the simulator's realised polarity if present.

    A frame="part" map is placed at the offset in the file's header (a file processed for that map),
    else on the part the way ``gcodemag process`` places it (:func:`gcodemag.frame.place_map`).
    """
    from ..api import resolve_map, resolve_profile
    from ..io import open_gcode_lines
    if path == "-":
        raise InputError("preview reads a file, not stdin (it may read the file twice)")
    prof = resolve_profile(profile)
    pmap = resolve_map(pole_map) if pole_map is not None else None
    notes: list[str] = []
    from .simlink import toolpath_from_sim
    tp = toolpath_from_sim(path, prof, pmap)
    if tp is None:
        placement = None
        if pmap is not None and pmap.frame == "part":
            from ..frame import place_map
            with open_gcode_lines(path) as lines:
                placement = place_map(lines, pmap, file=path, firmware=prof.firmware)
            pmap = placement.apply(pmap)
            notes.extend(placement.warnings)
        from .data import collect
        with open_gcode_lines(path) as lines:
            tp = collect(lines, prof, pmap, file=path)
        tp.placement = placement
    tp.notes[:0] = notes
    return tp
