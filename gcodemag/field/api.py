"""``gcodemag.field``: a (processed) G-code file -> the printed part's moment, mass properties and B.

The pipeline: simulate the file (:func:`gcodemag.sim.simulate`: the coil's realised polarity per
stretch), cut the printed beads into elements (:mod:`.elements`), magnetise them by a direction model
(:mod:`.magnetisation`) with the ink's M0 (:mod:`.material`), then sum moments and mass
(:mod:`.moments`) and evaluate B (:mod:`.evaluate`) on lines, a plane and points (:mod:`.observers`).
"""

from __future__ import annotations

import os
from typing import Sequence

import numpy as np

from ..errors import InputError
from ..polemap import PoleMap
from ..profiles import Profile
from .advice import TravelCancellation, advice
from .elements import MAX_ELEMENT_MM, element_chunks
from .evaluate import SWITCH_MM, Sources, b_field
from .magnetisation import parse_frame, parse_model
from .material import MU0, material_from_profile
from .moments import GroupSums, MassSums
from .observers import Line, Plane, default_lines, default_plane, parse_line, parse_plane, parse_point
from .result import FieldResult, LineResult, PlaneResult

__all__ = ["field", "PAPER_ACTUATION_T"]

#: The paper's actuation field (§ dynamics), T.
PAPER_ACTUATION_T = 0.0308
_POL = {1: "N", -1: "S", 0: "off"}
_OUTLINE_MAX = 20_000
_SLAB_MM = 0.6


def field(path: str, pole_map: str | os.PathLike | PoleMap | None = None,
          profile: str | Profile | None = None, *, model: str = "coil-axis", frame: str | None = None,
          tilt_deg: float = 0.0, m0_ka_m: float | None = None, lines: Sequence[str | Line] | None = None,
          plane: str | Plane | None = None, points: Sequence | None = None, skirt: bool = False,
          actuation_t: float = PAPER_ACTUATION_T, switch_mm: float = SWITCH_MM,
          min_net_r: float = 0.05, element_mm: float = MAX_ELEMENT_MM) -> FieldResult:
    """Predict the printed part's magnetic moment, mass properties and field.

    Parameters
    ----------
    path : str
        The G-code file, usually ``gcodemag process`` output (its coil commands are simulated with
        the profile's firmware timing; a file without coil commands is all "off").
    pole_map : path or PoleMap, optional
        Gives the per-domain moments (the domains are the map's; the polarity is still the realised one).
    profile : str or Profile, optional
        Printer profile: firmware timing and the ink (``[material]``). Default ``sandraw-s180``.
    model : str
        ``coil-axis`` (M along the printer's +-z), ``travel`` (+- the bead's direction) or
        ``axis=[x,y,z]`` (a fixed axis in the part frame).
    tilt_deg : float
        ``coil-axis`` only: the magnetisation leans this far towards the direction of travel.
    frame : str, optional
        Printer -> part axes, e.g. ``"x,-z,y"``: each part axis as a signed printer axis. Every result
        is in the part frame, origin at the centre of the part's bounding box.
    m0_ka_m : float, optional
        The ink's M0 in kA/m, replacing the one the profile's ``[material]`` implies.
    lines, plane, points : optional
        Observers in the part frame (mm from the centre): ``"X0,Y0,Z0:X1,Y1,Z1[:N]"`` lines,
        an ``"AXES[:SIDE[:N[:OFFSET]]]"`` plane (``"none"`` for none), ``(x, y, z)`` points. Default:
        lines 4-14 mm along x and along z, and the xz plane.
    skirt : bool
        Count the skirt, brim and purge lines as part of the part (default: left out, reported apart).
    actuation_t : float
        The actuation field for the magnetic stiffness m B and the natural frequencies (T).
    switch_mm : float
        Distance below which an element's field is its exact cuboid field, not its dipole's
        (``math.inf``: cuboids everywhere, slow).
    min_net_r : float
        Say so when |sum m| / sum |m| is below this.
    element_mm : float
        Longest element along a bead.
    """
    from ..api import resolve_map, resolve_profile
    from ..files.inputs import check_input, open_gcode_lines
    from ..sim import simulate
    if path == "-":
        raise InputError("field reads a file, not stdin")
    check_input(path, "G-code file")
    for value, what in ((actuation_t, "--actuation-t"), (element_mm, "--element-mm"),
                        (min_net_r, "--min-net-r")):
        if not np.isfinite(value) or value < 0 or (what == "--element-mm" and value <= 0):
            raise InputError(f"{what} must be a finite number >= 0, not {value!r}")
    if not switch_mm >= 0:   # inf: every pair by the cuboid formula (slow; the tests' reference)
        raise InputError(f"--switch-mm must be >= 0, not {switch_mm!r}")
    direction = parse_model(model, tilt_deg)
    rot = parse_frame(frame)
    obs_lines = [parse_line(s) for s in lines] if lines is not None else None
    no_plane = isinstance(plane, str) and plane.strip().lower() == "none"
    obs_plane = parse_plane(plane) if plane is not None and not no_plane else None
    obs_points = [parse_point(p) for p in points] if points else []
    prof = resolve_profile(profile)
    pmap = resolve_map(pole_map) if pole_map is not None else None
    material = material_from_profile(prof["material"], m0_ka_m=m0_ka_m)
    with open_gcode_lines(path) as src:
        res = simulate(src, prof, pmap, file=path, with_stop_baseline=False)
    notes: list[str] = list(res.summary.get("warnings") or [])

    def chunks():   # the elements, a bounded chunk at a time (made twice: bounds, then sums)
        return element_chunks(res, filament_diameter_mm=material.filament_diameter_mm,
                              bead_width_mm=material.bead_width_mm,
                              bead_height_mm=material.bead_height_mm, max_len_mm=element_mm, notes=notes)

    # pass 1: the part's bounding box (its centre is the part frame's origin)
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    laid = n_part = 0
    for els in chunks():
        laid += int((els.volume_mm3 > 0).sum())
        sel = els.centre_mm if skirt else els.centre_mm[els.part]
        if len(sel):
            lo, hi = np.minimum(lo, sel.min(axis=0)), np.maximum(hi, sel.max(axis=0))
            n_part += len(sel)
    if not laid:
        raise InputError("the file lays no material (no extrusion moves)", file=path)
    if not n_part:
        raise InputError("every extrusion of the file is skirt, brim or purge (give --skirt to "
                         "count them)", file=path)
    origin = 0.5 * (lo + hi)
    size = float(np.max((hi - lo) @ np.abs(rot.T)))
    lines_used = obs_lines if obs_lines is not None else default_lines()
    plane_used = obs_plane if plane is not None else default_plane(size)
    pts = [ln.points() for ln in lines_used]
    if plane_used is not None:
        pts.append(plane_used.points())
    if obs_points:
        pts.append(np.asarray(obs_points, dtype=float))
    allp = np.concatenate(pts) if pts else np.zeros((0, 3))
    # pass 2: moments, mass and B, summed chunk by chunk
    m0 = material.magnetisation_a_m
    b = np.zeros_like(allp)
    stats: dict = {}
    mass = MassSums(material.density_kg_m3)
    by_pol, by_dom, by_layer, left_out = GroupSums(), GroupSums(), GroupSums(), GroupSums()
    travel = TravelCancellation(res.features, m0)
    net, total, n_el, left_vol = np.zeros(3), 0.0, 0, 0.0
    outline: list[tuple[np.ndarray, np.ndarray]] = []
    stride = max(1, n_part // (20 * _OUTLINE_MAX))
    for els in chunks():
        if not skirt:
            extra = els.select(~els.part)
            left_out.add(_moments(extra, direction, rot, m0)[1], np.zeros(len(extra), dtype=np.int8))
            left_vol += float(extra.volume_mm3.sum())
            els = els.select(els.part)
        if not len(els):
            continue
        centre = (els.centre_mm - origin) @ rot.T
        rotation = rot @ els.rotation()
        signed, moment = _moments(els, direction, rot, m0)
        net += moment.sum(axis=0)
        total += float(np.linalg.norm(moment, axis=1).sum())
        n_el += len(els)
        mass.add(centre, rotation, els.dims_mm, els.volume_mm3)
        by_pol.add(moment, els.sign)
        by_dom.add(moment, els.domain if res.pole_map is not None else els.sign)
        by_layer.add(moment, np.round(els.layer_z_mm, 4))
        travel.add(els)
        if len(allp):
            b += b_field(Sources(centre, moment, rotation, els.dims_mm, signed * (MU0 * m0)), allp,
                         switch_mm=switch_mm, stats=stats)
        outline.append(_outline(centre[::stride], els.sign[::stride], plane_used))
    out_lines, k = [], 0
    for ln in lines_used:
        out_lines.append(LineResult(ln, b[k:k + ln.n]))
        k += ln.n
    out_plane = None
    if plane_used is not None:
        nn = plane_used.n * plane_used.n
        out_plane = PlaneResult(plane_used, b[k:k + nn].reshape(plane_used.n, plane_used.n, 3))
        k += nn
    point_b = b[k:]
    domain_names = _domain_names(res.pole_map)
    excluded = None
    if not skirt:
        g = left_out.result().get(0, {"net_a_m2": [0.0, 0.0, 0.0], "sum_abs_a_m2": 0.0, "elements": 0})
        excluded = {"elements": g["elements"], "volume_mm3": left_vol,
                    "net_a_m2": g["net_a_m2"], "sum_abs_a_m2": g["sum_abs_a_m2"]}
    result = FieldResult(
        file=path, profile=prof.name, model=direction.name, frame=frame or "x,y,z", material=material,
        origin_printer_mm=tuple(float(v) for v in origin), elements=n_el,
        element_mm=element_mm, switch_mm=switch_mm, sync=prof.sync, moment_a_m2=net, sum_abs_a_m2=total,
        by_polarity={_POL[s]: v for s, v in by_pol.result().items()},
        by_domain={(domain_names.get(d, f"domain {d}") if res.pole_map is not None else _POL[d]): v
                   for d, v in by_dom.result().items()},
        by_layer=by_layer.result(), mass=mass.result(), actuation_t=actuation_t, lines=out_lines,
        plane=out_plane, points=[(tuple(p), bb) for p, bb in zip(obs_points, point_b)],
        excluded=excluded, fidelity_r=res.summary.get("fidelity_r"),
        misplaced_mm=res.summary.get("misplaced_mm"), pairs=stats, notes=notes)
    result.advice = advice(result, travel.result(), min_net_r)
    c = np.concatenate([o[0] for o in outline]) if outline else np.zeros((0, 3))
    sg = np.concatenate([o[1] for o in outline]) if outline else np.zeros(0, dtype=np.int8)
    pick = np.linspace(0, len(c) - 1, min(len(c), _OUTLINE_MAX)).astype(np.int64) if len(c) else []
    result.outline = (c[pick], sg[pick])
    return result


def _moments(els, direction, rot, m0):
    """(signed unit directions, moments in A m2), both in the part frame."""
    signed = (direction.directions(els.axis_l, rot) @ rot.T) * els.sign[:, None]
    return signed, signed * (m0 * els.volume_mm3 * 1e-9)[:, None]


def _outline(centre, sign, plane):
    """The elements within a bead's width or so of the plane (all of them without a plane),
    subsampled, for the picture."""
    keep = np.ones(len(centre), dtype=bool)
    if plane is not None:
        third = ({0, 1, 2} - {"xyz".index(plane.axes[0]), "xyz".index(plane.axes[1])}).pop()
        keep = np.abs(centre[:, third] - plane.offset_mm) < _SLAB_MM
    return centre[keep], sign[keep]


def _domain_names(pmap) -> dict[int, str]:
    if pmap is None:
        return {}
    out = {-1: "outside the map"}
    for i, d in enumerate(pmap.domains):
        if d.region is None:
            out[i] = f"default ({d.polarity})"
        elif d.stripes:
            out[i] = f"{d.region} {d.stripe + 1}/{d.stripes} ({d.polarity})"
        else:
            out[i] = f"{d.region} ({d.polarity})"
    return out
