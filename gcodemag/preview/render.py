"""Matplotlib pictures: the layer map (top view of one layer or a grid) and the side view.

Beads are drawn at their real width: a LineCollection whose line widths are converted from mm to
points with the figure's fixed scale (the axes are placed by hand so that one mm is the same number of
points along X and Y). matplotlib is imported here, inside the functions, with the Agg backend.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..polemap.model import POLARITIES
from .data import Toolpath
from .mapgeom import domain_sections, rings
from .style import palette as get_palette

__all__ = ["Panel", "layer_map", "side_view", "save_figure"]

_PANEL_IN = 5.0          # width of one panel's axes, inches
_MAX_PANEL_H_IN = 6.0
_DPI = 150
_MARGIN_MM = 2.0  # around the part in the layer map
_BAR_PAD_PT = 8.0  # the scale bar's distance from the left and bottom of the frame
_BAR_LW_PT = 2.0


@dataclass(frozen=True, slots=True)
class Panel:
    """Where one panel's data landed in the saved image (for tests and image maps).

    xlim_mm, ylim_mm : (min, max) of the axes in data mm (side view: horizontal axis, Z)
    bbox_px : (left, top, right, bottom) in image pixels, origin top-left
    """

    title: str
    z_mm: float | None
    xlim_mm: tuple[float, float]
    ylim_mm: tuple[float, float]
    bbox_px: tuple[float, float, float, float]

    def to_px(self, x_mm: float, y_mm: float) -> tuple[float, float]:
        """Data mm -> image pixel (column, row)."""
        left, top, right, bottom = self.bbox_px
        fx = (x_mm - self.xlim_mm[0]) / (self.xlim_mm[1] - self.xlim_mm[0])
        fy = (y_mm - self.ylim_mm[0]) / (self.ylim_mm[1] - self.ylim_mm[0])
        return left + fx * (right - left), bottom - fy * (bottom - top)


def _mpl():
    try:
        import matplotlib
    except ImportError:
        from ..errors import GcodemagError
        raise GcodemagError("PNG and SVG previews need matplotlib (pip install matplotlib); "
                            "the .html and .glb previews do not") from None
    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    return matplotlib, plt


def _view_extent(tp: Toolpath) -> tuple[float, float, float, float]:
    lo, hi = tp.bounds_mm()
    pad = _MARGIN_MM + 0.06 * max(hi[0] - lo[0], hi[1] - lo[1])
    return lo[0] - pad, lo[1] - pad, hi[0] + pad, hi[1] + pad


def _panel_size(dx: float, dy: float) -> tuple[float, float]:
    w = _PANEL_IN
    h = w * dy / dx
    if h > _MAX_PANEL_H_IN:
        h = _MAX_PANEL_H_IN
        w = h * dx / dy
    return w, h


def _scale_bar_mm(span_mm: float) -> float:
    raw = span_mm / 5.0
    p = 10 ** math.floor(math.log10(raw))
    for m in (1, 2, 5, 10):
        if m * p >= raw:
            return m * p
    return 10 * p


def _scale_bar(ax, x0_mm: float, y0_mm: float, bar_mm: float, pt_per_mm: float) -> None:
    """The scale bar in the lower left corner, placed in points from the frame (not in shares of the
    view, which put it on the frame in a flat panel), its label left-aligned above it (a label
    centred on a short bar ran past the left spine)."""
    pad_mm = _BAR_PAD_PT / pt_per_mm
    bx, by = x0_mm + pad_mm, y0_mm + pad_mm
    ax.plot([bx, bx + bar_mm], [by, by], color="black", lw=_BAR_LW_PT, zorder=6, solid_capstyle="butt",
            gid="scale-bar")
    ax.annotate(f"{bar_mm:g} mm", (bx, by), xytext=(0, _BAR_LW_PT / 2 + 2.0), textcoords="offset points",
                ha="left", va="bottom", fontsize=7, zorder=6, gid="scale-bar-label")


def _legend(fig, pal: dict, *, travel: bool, has_map: bool, mismatch: bool, y: float) -> None:
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch
    handles = [Line2D([], [], color=pal["N"], lw=5, label="N"),
               Line2D([], [], color=pal["S"], lw=5, label="S"),
               Line2D([], [], color=pal["off"], lw=5, label="coil off")]
    if mismatch:
        handles.append(Line2D([], [], color=pal["mismatch"], lw=8, label="not the map's polarity"))
    if travel:
        handles.append(Line2D([], [], color=pal["travel"], lw=0.8, ls="--", label="travel"))
    if has_map:
        handles.append(Patch(facecolor="none", edgecolor=pal["boundary"], lw=1.0, label="pole-map domains"))
    ncol = min(len(handles), max(2, int(fig.get_figwidth() / 1.5)))
    fig.legend(handles=handles, loc="lower center", ncol=ncol, frameon=False, fontsize=9,
               bbox_to_anchor=(0.5, y))


def layer_map(tp: Toolpath, layers: list[int], *, palette: str | None = None, travel: bool = False,
              title: str | None = None):
    """Top view of the given layers (0-based indices into ``tp.layers_z_mm``; the titles number
    them from 1) as a matplotlib figure.

    Returns (figure, panels) with one :class:`Panel` per layer, in the order given.
    """
    _, plt = _mpl()
    from matplotlib.collections import LineCollection
    from matplotlib.patches import PathPatch
    from matplotlib.path import Path as MPath
    pal = get_palette(palette)
    x0, y0, x1, y1 = _view_extent(tp)
    dx, dy = x1 - x0, y1 - y0
    n = len(layers)
    ncol = 1 if n == 1 else min(n, max(1, math.ceil(math.sqrt(n))))
    nrow = math.ceil(n / ncol)
    pw, ph = _panel_size(dx, dy)
    if ncol > 1:
        pw, ph = pw * 0.7, ph * 0.7
    gap_w, gap_h, top_in, bottom_in, side_in = 0.75, 0.85, 0.75, 0.95, 0.7
    fig_w = side_in * 2 + ncol * pw + (ncol - 1) * gap_w
    fig_h = top_in + bottom_in + nrow * ph + (nrow - 1) * gap_h
    fig = plt.figure(figsize=(fig_w, fig_h), dpi=_DPI)
    pt_per_mm = pw * 72.0 / dx
    seg = tp.seg
    any_mismatch = False
    panels_ax = []
    for j, k in enumerate(layers):
        r, c = divmod(j, ncol)
        left = (side_in + c * (pw + gap_w)) / fig_w
        bottom = (bottom_in + (nrow - 1 - r) * (ph + gap_h)) / fig_h
        ax = fig.add_axes((left, bottom, pw / fig_w, ph / fig_h))
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
        ax.set_aspect("auto")
        ax.tick_params(labelsize=7)
        z = float(tp.layers_z_mm[k])
        if tp.pole_map is not None:
            for geom, pol, _label in domain_sections(tp.pole_map, z, (x0, y0, x1, y1)):
                colour = pal.get(pol, pal["off"])
                for ring in rings(geom):
                    ax.add_patch(PathPatch(MPath(ring), facecolor=colour, alpha=0.10, edgecolor="none",
                                           zorder=1))
                    ax.plot(ring[:, 0], ring[:, 1], color=pal["boundary"], lw=0.7, zorder=5)
        s = seg[seg["layer"] == k]
        ext = s[s["kind"] == 1]
        if travel:
            tr = s[s["kind"] == 0]
            if len(tr):
                lines = np.stack([np.column_stack([tr["x0"], tr["y0"]]),
                                  np.column_stack([tr["x1"], tr["y1"]])], axis=1)
                ax.add_collection(LineCollection(lines, colors=pal["travel"], linewidths=0.5,
                                                 linestyles=(0, (3, 2)), zorder=4))
        if len(ext):
            lines = np.stack([np.column_stack([ext["x0"], ext["y0"]]),
                              np.column_stack([ext["x1"], ext["y1"]])], axis=1)
            widths = ext["width_mm"] * pt_per_mm
            bad = (ext["target"] >= 0) & (ext["realised"] != ext["target"])
            colours = np.array([pal[p] for p in POLARITIES], dtype=object)[ext["realised"]]
            ax.add_collection(LineCollection(lines, colors=list(colours), linewidths=widths,
                                             capstyle="butt", joinstyle="round", zorder=3))
            if bad.any():
                # Drawn over their neighbours, so a short wrong piece is seen at any size.
                any_mismatch = True
                ax.add_collection(LineCollection(lines[bad], colors=pal["mismatch"],
                                                 linewidths=widths[bad] + 4.0, capstyle="round",
                                                 zorder=3.5))
                ax.add_collection(LineCollection(lines[bad], colors=list(colours[bad]),
                                                 linewidths=widths[bad], capstyle="butt", zorder=3.6))
        ptitle = f"layer {k + 1} of {len(tp.layers_z_mm)}, Z {z:.2f} mm"
        ax.set_title(ptitle, fontsize=9)
        _scale_bar(ax, x0, y0, _scale_bar_mm(dx), pt_per_mm)
        ax.set_xlabel("X (mm)", fontsize=7)
        if c == 0:
            ax.set_ylabel("Y (mm)", fontsize=7)
        panels_ax.append((ax, ptitle, z))
    name = Path(tp.file).name
    head = title or name
    sub = f"polarity: {tp.source}"
    if n == 1:
        head += f" - layer {layers[0] + 1}, Z {float(tp.layers_z_mm[layers[0]]):.2f} mm"
    fig.suptitle(head + "\n" + sub, fontsize=10, y=1 - 0.08 / fig_h)
    _legend(fig, pal, travel=travel, has_map=tp.pole_map is not None, mismatch=any_mismatch,
            y=0.02 / fig_h)
    return fig, _panels(fig, panels_ax)


def _panels(fig, panels_ax) -> list[Panel]:
    fig.canvas.draw()
    h_px = fig.get_figheight() * fig.dpi
    out = []
    for ax, title, z in panels_ax:
        bb = ax.get_window_extent()
        out.append(Panel(title, z, tuple(map(float, ax.get_xlim())), tuple(map(float, ax.get_ylim())),
                         (float(bb.x0), float(h_px - bb.y1), float(bb.x1), float(h_px - bb.y0))))
    return out


def side_view(tp: Toolpath, axis: str = "x", *, palette: str | None = None, at_mm: float | None = None,
              title: str | None = None, section=None):
    """Section through the part: beads that cross a thin slab, polarity against height.

    ``axis`` is the horizontal axis of the picture ("x": the slab is at Y = ``at_mm``, default the
    part's centre, see :func:`.section.side_section`), or ``section`` an already cut
    :class:`.section.Section`. The pole map's target is shaded behind, with its boundaries, so it is
    plain which layers fall in which stripe. Returns (figure, [Panel]).
    """
    from .section import side_section, target_grid
    sec = section if section is not None else side_section(tp, axis, at_mm)
    _, plt = _mpl()
    from matplotlib.collections import PolyCollection
    pal = get_palette(palette)
    h0, h1, z0, z1 = sec.view_mm
    pw, ph = _panel_size(h1 - h0, z1 - z0)
    top_in, bottom_in, side_in = 0.75, 0.95, 0.55
    fig_w, fig_h = pw + 2 * side_in, ph + top_in + bottom_in
    fig = plt.figure(figsize=(fig_w, fig_h), dpi=_DPI)
    ax = fig.add_axes((side_in / fig_w, bottom_in / fig_h, pw / fig_w, ph / fig_h))
    ax.set_xlim(h0, h1)
    ax.set_ylim(z0, z1)
    ax.tick_params(labelsize=7)
    grid = target_grid(tp, sec)
    if grid is not None:
        _side_background(ax, grid, pal)
    bad = sec.mismatch
    if len(sec.left_mm):
        l, r, b, t = sec.left_mm, sec.right_mm, sec.bottom_mm, sec.top_mm
        verts = np.stack([np.column_stack([l, b]), np.column_stack([r, b]),
                          np.column_stack([r, t]), np.column_stack([l, t])], axis=1)
        colours = np.array([pal[p] for p in POLARITIES], dtype=object)[sec.realised]
        edge = np.where(bad, pal["mismatch"], "none")
        ax.add_collection(PolyCollection(verts, facecolors=list(colours), edgecolors=list(edge),
                                         linewidths=np.where(bad, 1.2, 0.0), zorder=3))
    ax.set_xlabel(f"{sec.axis.upper()} (mm)", fontsize=8)
    ax.set_ylabel("Z (mm)", fontsize=8)
    ptitle = (f"side view: section at {sec.other.upper()} = {sec.at_mm:.2f} mm "
              f"(slab {2 * sec.half_mm:.2f} mm)")
    if sec.moved_mm:
        ptitle += f",\n{sec.moved_mm:+.2f} mm off the centre, which lies on a domain boundary"
    ax.set_title(ptitle, fontsize=9)
    head = (title or Path(tp.file).name) + "\n" + f"polarity: {tp.source}" + (
        "; shading: pole-map target" if tp.pole_map is not None else "")
    fig.suptitle(head, fontsize=10, y=1 - 0.08 / fig_h)
    _legend(fig, pal, travel=False, has_map=tp.pole_map is not None, mismatch=bool(bad.any()),
            y=0.02 / fig_h)
    return fig, _panels(fig, [(ax, ptitle, None)])


def _side_background(ax, grid, pal) -> None:
    """The map's target in the section plane (sampled), shaded, with its boundaries."""
    from matplotlib.colors import ListedColormap
    hs, zs, dom, pol = grid
    cmap = ListedColormap([pal["off"], pal["N"], pal["S"]])
    shown = np.where(dom > 0, pol[dom], -1).astype(float)
    shown[shown < 0] = np.nan
    ax.imshow(shown, extent=(hs[0], hs[-1], zs[0], zs[-1]), origin="lower", cmap=cmap, vmin=0, vmax=2,
              alpha=0.18, aspect="auto", interpolation="nearest", zorder=1)
    if dom.max() > 0:
        ax.contour(hs, zs, dom, levels=np.arange(dom.max() + 1) + 0.5, colors=pal["boundary"],
                   linewidths=0.6, zorder=2)


def save_figure(fig, output: str) -> None:
    """Save a figure to PNG or SVG (by the extension) and close it."""
    _, plt = _mpl()
    try:
        fig.savefig(output, dpi=_DPI, format=Path(output).suffix.lstrip(".").lower())
    finally:
        plt.close(fig)
