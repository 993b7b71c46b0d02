"""Write a preview picture: a processed G-code file -> PNG, SVG, GLB or a self-contained HTML report."""

from __future__ import annotations

import os
import re
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import InputError
from ..gcode.features import NO_EXTRUSION_WHY
from ..polemap import PoleMap
from ..profiles import Profile
from .data import Toolpath
from ..files.outputs import write_through_temporary
from .load import load_toolpath

__all__ = ["preview", "PreviewResult", "parse_layers", "FORMATS"]

FORMATS = ("png", "svg", "html", "glb")


@dataclass
class PreviewResult:
    """What :func:`preview` wrote.

    panels : for PNG/SVG, where each panel's data landed in the image (see :class:`render.Panel`)
    """

    output: str
    format: str
    view: str                      # "layer-map", "side-view", "glb" or "html"
    #: the layer numbers drawn (1-based, bottom up, as the slicers' layer sliders count)
    layers: list[int] = field(default_factory=list)
    panels: list = field(default_factory=list)
    bytes: int = 0
    notes: list[str] = field(default_factory=list)
    toolpath: Toolpath | None = None


def _format_of(output: str) -> str:
    ext = Path(output).suffix.lower().lstrip(".")
    if ext not in FORMATS:
        raise InputError(f"output must end in .png, .svg, .html or .glb, not {Path(output).name!r}",
                         file=output)
    return ext


_RANGE = re.compile(r"^(-?\d+)?:(-?\d+)?(?::(\d+))?$")

#: Layers are numbered from 1, bottom up, as in the layer sliders of PrusaSlicer and Cura; -1 is the
#: top layer. Every message, title, option and the report's JSON use this numbering.
FIRST_LAYER = 1
MAX_GRID = 64
AUTO_EVEN = 9


def _number(v: int, n_layers: int, what: str) -> int:
    """A layer number (1..n, or -1..-n from the top) -> the layer number 1..n."""
    if v == 0 or not -n_layers <= v <= n_layers:
        raise InputError(f"{what}: layer {v} does not exist (the file has layers 1..{n_layers}, "
                         "numbered from 1 as in the slicer's layer slider; -1 is the top)")
    return v if v > 0 else n_layers + 1 + v


def parse_layers(spec: str | list[int] | None, n_layers: int, *,
                 domain_changes: list[int] | tuple[int, ...] = ()) -> list[int]:
    """Layer numbers (1-based, bottom up) for a grid, in the order given.

    ``spec``: "1,5,10"; "1:95:12" (from 1 to 95 inclusive, every 12th; either end may be left out,
    negative numbers count from the top: "-5:" is the top five); "all"; or "auto": up to 9 evenly
    spaced layers and every layer in ``domain_changes`` (layer numbers where the map's domains
    change, :func:`gcodemag.preview.mapgeom.domain_change_layers`).
    """
    if spec is None:
        return []
    if isinstance(spec, (list, tuple)):
        items = [_number(int(v), n_layers, "--layers") for v in spec]
    else:
        text = str(spec).strip().lower()
        if text == "all":
            items = list(range(1, n_layers + 1))
        elif text == "auto":
            k = min(AUTO_EVEN, n_layers)
            even = {1 + round(i * (n_layers - 1) / max(k - 1, 1)) for i in range(k)}
            items = sorted(even | set(domain_changes))
        else:
            items = []
            for part in text.split(","):
                part = part.strip()
                m = _RANGE.match(part)
                if m:
                    a, b, step = (int(g) if g else None for g in m.groups())
                    a = 1 if a is None else _number(a, n_layers, "--layers")
                    b = n_layers if b is None else _number(b, n_layers, "--layers")
                    if step == 0:
                        raise InputError(f"--layers {spec!r}: the step of {part!r} must be 1 or more")
                    items.extend(range(a, b + 1, step or 1))
                elif re.fullmatch(r"-?\d+", part):
                    items.append(_number(int(part), n_layers, "--layers"))
                else:
                    raise InputError(f"--layers {spec!r}: give layer numbers (from 1) and ranges like "
                                     "1,5,9 or 1:20:5, or 'all' or 'auto'")
    if not items:
        raise InputError(f"--layers {spec!r} selects no layer")
    if len(items) > MAX_GRID:
        raise InputError(f"--layers selects {len(items)} layers; a grid takes at most {MAX_GRID} (use "
                         "the HTML report's slider for all of them)")
    return items


def _domain_changes(tp: Toolpath, notes: list[str]) -> list[int]:
    """Layer numbers where the map's domains change (for ``--layers auto``), thinned to fit a grid."""
    if tp.pole_map is None:
        return []
    from .mapgeom import domain_change_layers
    lo, hi = tp.bounds_mm()
    changes = domain_change_layers(tp.pole_map, tp.layers_z_mm, (lo[0], lo[1], hi[0], hi[1]))
    room = MAX_GRID - AUTO_EVEN
    if len(changes) > room:
        notes.append(f"--layers auto: the map's domains change at {len(changes)} layers; {room} of "
                     "them, evenly spread, are shown")
        changes = [changes[round(i * (len(changes) - 1) / (room - 1))] for i in range(room)]
    elif changes:
        notes.append("--layers auto: the map's domains change at layer"
                     f"{'s' if len(changes) > 1 else ''} {', '.join(map(str, changes))}")
    return changes


def preview(path: str, output: str, pole_map: str | os.PathLike | PoleMap | None = None,
            profile: str | Profile | None = None, *, layer: int | None = None, z_mm: float | None = None,
            layers: str | list[int] | None = None, side_axis: str | None = None,
            section: str | None = None, palette: str | None = None, travel: bool = False,
            toolpath: Toolpath | None = None) -> PreviewResult:
    """Draw a (processed) G-code file's magnetisation.

    Parameters
    ----------
    path : str
        The G-code file, usually ``gcodemag process`` output.
    output : str
        ``.png`` / ``.svg``: the layer map (``--side-axis`` given: the side view instead);
        ``.glb``: 3D toolpath; ``.html``: the self-contained report.
    pole_map : path or PoleMap, optional
        Draws the map's domains and highlights beads whose polarity is not the map's.
    profile : str or Profile, optional
        Printer profile (its coil commands are recognised in the file). Default: the one the file's
        header names (a file ``process`` wrote), else ``sandraw-s180``, as ``check`` chooses.
    layer, z_mm : optional
        One layer by number (1-based, bottom up, as in the slicer's layer slider; -1 the top) or by
        Z (nearest layer top). Default: the middle layer.
    layers : str or list of int, optional
        A grid of layers instead (numbers from 1): "1,5,10", "1:10:2" (inclusive), "all" or
        "auto" (up to 9 evenly spaced, and every layer where the map's domains change).
    side_axis : "x" or "y", optional
        The side view's horizontal axis (its section is through the part's centre, moved off a
        domain boundary of the map if the centre lies on one; the notes say so).
    section : str, optional
        Where the side view cuts: "y=100" (bed mm; the picture runs along X), "x=12.5" (along Y),
        "part:y=2.5" (in a frame = "part" map's coordinates). PNG/SVG: implies the side view.
    palette : "default" or "colorblind"
    travel : bool
        Draw travel moves as thin dashed lines (layer maps; in the report, the check box starts on).
    toolpath : Toolpath, optional
        Already loaded (:func:`load_toolpath`); ``path``, ``pole_map`` and ``profile`` are then only names.

    Returns
    -------
    PreviewResult
    """
    from .style import palette as check_palette
    fmt = _format_of(output)
    check_palette(palette)
    if layer is not None and z_mm is not None:
        raise InputError("give --layer or --z, not both")
    if layers is not None and (layer is not None or z_mm is not None):
        raise InputError("give --layers (a grid) or one --layer/--z, not both")
    if side_axis is not None and side_axis not in ("x", "y"):
        raise InputError(f"--side-axis must be x or y, not {side_axis!r}")
    if section is not None and fmt == "glb":
        raise InputError("--section places the side view (.png, .svg, .html); a .glb has none")
    out_dir = Path(output).parent
    if str(out_dir) and not out_dir.exists():
        raise InputError("the output's folder does not exist", file=output)
    tp = toolpath if toolpath is not None else load_toolpath(path, pole_map, profile)
    n = len(tp.layers_z_mm)
    if n == 0:
        raise InputError(f"nothing to draw: {NO_EXTRUSION_WHY}", file=path)
    at_mm = None
    if section is not None:
        from .section import parse_section
        axis, at_mm = parse_section(section, tp)
        if side_axis is not None and side_axis != axis:
            raise InputError(f"--section {section}: that cut's side view runs along {axis.upper()}, "
                             f"not --side-axis {side_axis}")
        side_axis = axis
    notes = list(tp.notes)
    if layers is not None:
        changes = _domain_changes(tp, notes) if str(layers).strip().lower() == "auto" else ()
        chosen = [k - 1 for k in parse_layers(layers, n, domain_changes=changes)]
    elif layer is None and z_mm is None:
        chosen = [n // 2]
    else:
        chosen = [tp.layer_index(layer, z_mm)]
    result = PreviewResult(output, fmt, "", [k + 1 for k in chosen], notes=notes, toolpath=tp)
    sec = None
    if fmt in ("html",) or (fmt in ("png", "svg") and side_axis is not None):
        from .section import side_section
        sec = side_section(tp, side_axis or "x", at_mm)
        result.notes.extend(sec.notes)
    if fmt in ("png", "svg"):
        from . import render
        if side_axis is not None:
            fig, panels = render.side_view(tp, side_axis, palette=palette, section=sec)
            result.view = "side-view"
            result.layers = []
        else:
            fig, panels = render.layer_map(tp, chosen, palette=palette, travel=travel)
            result.view = "layer-map"
        write_through_temporary(output, lambda tmp: render.save_figure(fig, tmp))
        result.panels = panels
    elif fmt == "glb":
        from .glb import toolpath_scene
        scene, notes = toolpath_scene(tp, palette=palette)
        result.notes.extend(notes)
        data = scene.export(file_type="glb")
        write_through_temporary(output, lambda tmp: Path(tmp).write_bytes(data))
        result.view = "glb"
    else:
        from .html import report_html
        text, notes = report_html(tp, palette=palette, layer=chosen[0], side_axis=side_axis or "x",
                                  travel=travel, section=sec)
        result.notes.extend(notes)
        write_through_temporary(output, lambda tmp: Path(tmp).write_text(text, encoding="utf-8"))
        result.view = "html"
    result.bytes = Path(output).stat().st_size
    return result


