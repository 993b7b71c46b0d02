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


def parse_layers(spec: str | list[int] | None, n_layers: int) -> list[int]:
    """Layer numbers for a grid: "0,5,9", "0:10:2" (Python slice), "all", or "auto" (up to 9, even)."""
    if spec is None:
        return []
    if isinstance(spec, (list, tuple)):
        items = [int(v) for v in spec]
    else:
        text = str(spec).strip().lower()
        if text == "all":
            items = list(range(n_layers))
        elif text == "auto":
            k = min(9, n_layers)
            items = sorted({round(i * (n_layers - 1) / max(k - 1, 1)) for i in range(k)})
        else:
            items = []
            for part in text.split(","):
                part = part.strip()
                m = _RANGE.match(part)
                if m:
                    a, b, step = (int(g) if g else None for g in m.groups())
                    items.extend(range(n_layers)[slice(a, b, step)])
                elif re.fullmatch(r"-?\d+", part):
                    items.append(int(part))
                else:
                    raise InputError(f"--layers {spec!r}: give numbers and ranges like 0,4,8 or 0:20:5, "
                                     "or 'all' or 'auto'")
    out = []
    for v in items:
        if not -n_layers <= v < n_layers:
            raise InputError(f"--layers: layer {v} does not exist (the file has layers 0..{n_layers - 1})")
        out.append(v % n_layers)
    if not out:
        raise InputError(f"--layers {spec!r} selects no layer")
    if len(out) > 64:
        raise InputError(f"--layers selects {len(out)} layers; a grid takes at most 64 (use the HTML "
                         "report's slider for all of them)")
    return out


def preview(path: str, output: str, pole_map: str | os.PathLike | PoleMap | None = None,
            profile: str | Profile | None = None, *, layer: int | None = None, z_mm: float | None = None,
            layers: str | list[int] | None = None, side_axis: str | None = None,
            palette: str | None = None, travel: bool = False,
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
        Printer profile (its coil commands are recognised in the file). Default ``sandraw-s180``.
    layer, z_mm : optional
        One layer by 0-based number (negative counts from the top) or by Z (nearest layer top).
        Default: the middle layer.
    layers : str or list of int, optional
        A grid of layers instead: "0,5,9", "0:10:2", "all" or "auto".
    side_axis : "x" or "y", optional
        The side view's horizontal axis (its section is through the part's centre).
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
    out_dir = Path(output).parent
    if str(out_dir) and not out_dir.exists():
        raise InputError("the output's folder does not exist", file=output)
    tp = toolpath if toolpath is not None else load_toolpath(path, pole_map, profile)
    n = len(tp.layers_z_mm)
    if n == 0:
        raise InputError(f"nothing to draw: {NO_EXTRUSION_WHY}", file=path)
    if layers is not None:
        chosen = parse_layers(layers, n)
    elif layer is None and z_mm is None:
        chosen = [n // 2]
    else:
        chosen = [tp.layer_index(layer, z_mm)]
    result = PreviewResult(output, fmt, "", chosen, notes=list(tp.notes), toolpath=tp)
    if fmt in ("png", "svg"):
        from . import render
        if side_axis is not None:
            fig, panels = render.side_view(tp, side_axis, palette=palette)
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
                                  travel=travel)
        result.notes.extend(notes)
        write_through_temporary(output, lambda tmp: Path(tmp).write_text(text, encoding="utf-8"))
        result.view = "html"
    result.bytes = Path(output).stat().st_size
    return result


