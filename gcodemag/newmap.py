"""Make a pole map for a part (``gcodemag map new``): fit a :class:`~gcodemag.polemap.design.Design`
to a sliced file's object, or to an extent given in millimetres, and write it as commented TOML.

Fitted to a file, the map covers the object's extrusion (skirt, brim, purge and towers left out, as
``gcodemag info`` shows it): its bead centre-lines grown by ``grow_mm`` in X and Y (half a bead, so
the outer perimeters lie inside the shape with room to spare), from the bed (z = 0) to the top
layer. In the part frame the map's own coordinates start at 0, 0, 0; ``process`` centres the extent
on the printed part. Stripe faces along z are snapped between layer tops.
"""

from __future__ import annotations

import os
from itertools import islice
from typing import Sequence

import numpy as np

from . import __version__
from .errors import InputError, MapError
from .polemap.design import Design, map_text

__all__ = ["new_map", "DEFAULT_GROW_MM"]

#: Half the S180's 0.4 mm bead: how far the shape reaches past the outer perimeters' centre-lines.
DEFAULT_GROW_MM = 0.2


def new_map(file: str | None = None, *, extent_mm: Sequence[float] | None = None,
            stripes: tuple[str, str] | None = None, halves: tuple[str, str, str] | None = None,
            stripe_axis: str | None = None, polarity: str | None = None, shape: str = "box",
            frame: str = "part", inner_radius_mm: float | None = None,
            grow_mm: float = DEFAULT_GROW_MM, output: str | None = None, force: bool = False,
            profile=None, command: str | None = None) -> str:
    """Write a pole map and return its text.

    Parameters
    ----------
    file : path, optional
        A slicer G-code file to fit the map to (its object's extrusion and layers).
    extent_mm : 3 or 6 numbers, optional
        Instead of a file: the part's size (x, y, z; the map then spans 0..size) or its two corners
        (xmin, ymin, zmin, xmax, ymax, zmax).
    stripes : (axis, pattern)
        Equal stripes along "x", "y" or "z", pattern of N, S and - (off), e.g. ("z", "SNNS").
    halves : (axis, pattern below, pattern above)
        Two halves split by the plane through the middle of ``axis``, each with its own stripes
        (along ``stripe_axis``, default the same axis): the capsule's ("z", "SNNS", "NSSN").
    polarity : "N", "S" or "off"
        One polarity for the whole shape.
    shape : "box", "cylinder" (upright, inscribed in the XY box) or "shell" (a cylinder whose bore,
        ``inner_radius_mm``, stays off; fitted to a file, the bore is measured from its extrusion).
    frame : "part" (the default: the map moves with the part) or "bed" (machine coordinates).
    output : path, optional
        Where to write the map (atomically); an existing file is kept unless ``force``.
    """
    design = Design(shape=shape, stripes=stripes, halves=halves, stripe_axis=stripe_axis,
                    polarity=polarity, frame=frame, inner_radius_mm=inner_radius_mm)
    design.validate(bore_to_measure=file is not None)
    if (file is None) == (extent_mm is None):
        raise InputError("give a G-code file to fit the map to, or an extent (not both)")
    if not grow_mm >= 0:
        raise MapError(f"grow must be >= 0 mm, got {grow_mm}")
    comments = [f"Pole map made by {command or 'gcodemag map new'} (gcodemag {__version__}).",
                "Edit it freely: the README's \"Pole map reference\" lists every key. See it on the part with",
                "  gcodemag preview FILE --pole-map THIS_MAP"]
    layer_tops: list[float] = []
    if file is not None:
        lo, hi, layer_tops, inner, fitted = _fit(file, frame, grow_mm, profile,
                                                 want_bore=(shape == "shell" and inner_radius_mm is None))
        comments += fitted
        if shape == "shell" and inner_radius_mm is None:
            # Nothing is printed inside the measured bore, so a region there would match nothing:
            # the shell is the cylinder; the bore is said, for a user who wants to switch off more.
            if inner is None or inner <= 0:
                raise InputError("shape shell: the part has no bore to measure; give --inner-radius",
                                 file=file)
            comments.append(f"A shell: nothing is printed within {inner:.3f} mm of the axis (the innermost "
                            f"bead centre-line, less {grow_mm:g} mm);")
            comments.append("to leave material within a radius unmagnetised, run again with --inner-radius MM.")
            shape = "cylinder"
    else:
        lo, hi = _extent(extent_mm, frame)
        comments.append("Fitted to the extent given. Put z stripe faces between layer tops: a bead is "
                        "classified at its layer's top.")
    if frame == "part":
        comments.append("frame = \"part\": the model's own coordinates; process puts the extent's XY centre on "
                        "the XY centre of the printed object.")
    design = Design(shape=shape, stripes=stripes, halves=halves, stripe_axis=stripe_axis,
                    polarity=polarity, frame=frame, inner_radius_mm=inner_radius_mm,
                    comments=tuple(comments) + ("",))
    text = map_text(design, lo, hi, layer_tops_mm=layer_tops)
    from .polemap import parse_pole_map
    parse_pole_map(text, source=output or "<new map>")  # what is written is a valid map
    if output is not None:
        if output != "-" and os.path.isfile(output) and not force:
            raise InputError("exists: a map you may have edited is kept; give another name or --force",
                             file=output)
        from .files.outputs import Outputs, input_files
        with Outputs(input_files(file)) as outs:
            outs.add(output, "pole map").write([text])
    return text


def _extent(extent_mm, frame: str):
    v = [float(x) for x in extent_mm]
    if len(v) == 3:
        if frame == "bed":
            raise InputError("a bed-frame map needs the extent's two corners (six numbers)")
        return [0.0, 0.0, 0.0], v
    if len(v) == 6:
        return v[:3], v[3:]
    raise InputError(f"an extent is 3 numbers (a size) or 6 (two corners), got {len(v)}")


def _fit(file: str, frame: str, grow_mm: float, profile, *, want_bore: bool):
    from .info import scan
    from .files.inputs import open_gcode_lines
    from .profiles import resolve_profile
    prof = resolve_profile(profile)
    with open_gcode_lines(file) as lines:
        fi = scan(lines, file=file, firmware=prof.firmware)
    if fi.part_min_mm is None:
        from .gcode.features import NO_EXTRUSION_WHY
        raise InputError(f"nothing to fit a map to: {NO_EXTRUSION_WHY}", file=file)
    plo, phi = np.array(fi.part_min_mm), np.array(fi.part_max_mm)
    lo = np.array([plo[0] - grow_mm, plo[1] - grow_mm, 0.0])
    hi = np.array([phi[0] + grow_mm, phi[1] + grow_mm, phi[2]])
    name = os.path.basename(file)
    fitted = [f"Fitted to the object in {name}: bead centre-lines X {plo[0]:.3f}..{phi[0]:.3f} "
              f"Y {plo[1]:.3f}..{phi[1]:.3f} Z up to {phi[2]:.3f} mm,",
              f"grown by {grow_mm:g} mm in X and Y; from the bed (z = 0) to the top layer."]
    tops = list(fi.layer_z_mm)
    if tops:
        fitted.append(f"Stripe faces along z sit between layer tops ({len(tops)} layers, "
                      f"{tops[0]:g}..{tops[-1]:g} mm): each layer goes to the stripe holding most of it.")
    inner = None
    if want_bore:
        centre = (plo[:2] + phi[:2]) / 2.0
        with open_gcode_lines(file) as lines:
            r = _innermost_mm(lines, centre, file, prof.firmware)
        inner = None if r is None else r - grow_mm
    for w in fi.warnings:
        fitted.append(f"warning: {w}")
    if frame == "part":
        return (lo - [lo[0], lo[1], 0.0]).tolist(), (hi - [lo[0], lo[1], 0.0]).tolist(), tops, inner, fitted
    return lo.tolist(), hi.tolist(), tops, inner, fitted


def _innermost_mm(lines, centre_xy, file: str, firmware: str) -> float | None:
    """Least distance from the vertical axis through ``centre_xy`` to the object's extrusion
    (straight segments exactly; arcs by their end points)."""
    from .gcode.features import object_feature_mask
    from .gcode.moves import Kind
    from .gcode.reader import GcodeReader
    reader = GcodeReader(file=file, firmware=firmware)
    best = np.inf
    it = iter(lines)
    while True:
        chunk = list(islice(it, 16384))
        m = reader.read_chunk(chunk).moves
        m = m[m["kind"] == Kind.EXTRUDE]
        if reader.features and len(m):
            m = m[object_feature_mask(reader.features, m["feature"])]
        if len(m):
            a = np.column_stack([m["x0"], m["y0"]]) - centre_xy
            d = np.column_stack([m["x1"], m["y1"]]) - a - centre_xy
            dd = np.einsum("ij,ij->i", d, d)
            t = np.clip(-np.einsum("ij,ij->i", a, d) / np.where(dd > 0, dd, 1.0), 0.0, 1.0)
            best = min(best, float(np.hypot(*(a + t[:, None] * d).T).min()))
        if len(chunk) < 16384:
            break
    return None if not np.isfinite(best) else best
