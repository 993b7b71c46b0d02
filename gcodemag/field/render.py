"""The field picture (PNG/SVG, matplotlib with Agg, preview's colours): |B| on the plane with arrows
and the part's beads, the line profiles, and the moment per domain (or per layer without a map)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import InputError
from ..preview.render import save_figure
from ..preview.style import palette as get_palette

__all__ = ["field_figure", "write_picture", "FORMATS"]

FORMATS = ("png", "svg")
_AX = {"x": 0, "y": 1, "z": 2}
_OUTLINE_MAX = 20_000


def _plt():
    import matplotlib
    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    return plt


def check_picture_path(output: str) -> None:
    ext = Path(output).suffix.lower().lstrip(".")
    if ext not in FORMATS:
        raise InputError(f"the picture must end in .png or .svg, not {Path(output).name!r}", file=output)
    parent = Path(output).parent
    if str(parent) and not parent.exists():
        raise InputError("the picture's folder does not exist", file=output)


def field_figure(result, *, palette: str | None = None, title: str | None = None):
    """A matplotlib figure: plane map, line profiles and moments (panels without data are left out)."""
    plt = _plt()
    pal = get_palette(palette)
    panels = [p for p in ("plane", "lines", "moments")
              if (p != "plane" or result.plane is not None) and (p != "lines" or result.lines)]
    fig, axes = plt.subplots(1, len(panels), figsize=(5.2 * len(panels), 5.0), dpi=150, squeeze=False)
    for ax, kind in zip(axes[0], panels):
        {"plane": _plane, "lines": _lines, "moments": _moments}[kind](ax, result, pal)
    head = title or Path(result.file).name
    fig.suptitle(f"{head}: model {result.model}, M0 {result.material.magnetisation_a_m / 1e3:.0f} kA/m "
                 f"(assumed); |net m| {result.net_a_m2:.3g} A m2, sum |m| {result.sum_abs_a_m2:.3g} A m2",
                 fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 0.94))
    return fig


def write_picture(result, output: str, *, palette: str | None = None) -> None:
    """Write the figure through a temporary file beside ``output`` (no half-written pictures)."""
    from ..files.outputs import write_through_temporary
    check_picture_path(output)
    fig = field_figure(result, palette=palette)
    write_through_temporary(output, lambda tmp: save_figure(fig, tmp))


def _plane(ax, result, pal) -> None:
    from matplotlib.colors import LogNorm
    pr = result.plane
    pl = pr.plane
    u, v = pl.grid()
    b = pr.b_t * 1e3
    mag = np.linalg.norm(b, axis=2)
    pos = mag[mag > 0]
    lo = max(float(np.percentile(pos, 2)) if len(pos) else 1e-6, 1e-9)
    hi = max(float(mag.max()), lo * 10)
    im = ax.pcolormesh(u, v, np.maximum(mag, lo), norm=LogNorm(vmin=lo, vmax=hi), cmap="magma",
                       shading="gouraud", zorder=1)
    ax.figure.colorbar(im, ax=ax, fraction=0.046, pad=0.03, label="|B| (mT)")
    iu, iv = _AX[pl.axes[0]], _AX[pl.axes[1]]
    bu, bv = b[:, :, iu], b[:, :, iv]
    norm = np.hypot(bu, bv)
    norm[norm == 0] = 1.0
    step = max(1, pl.n // 20)
    uu, vv = np.meshgrid(u, v, indexing="xy")
    ax.quiver(uu[::step, ::step], vv[::step, ::step], (bu / norm)[::step, ::step], (bv / norm)[::step, ::step],
              color="white", alpha=0.8, scale=30, width=0.004, zorder=3)
    c, s = result.outline
    if len(c):
        for sign, key in ((1, "N"), (-1, "S"), (0, "off")):
            sel = s == sign
            if sel.any():
                ax.scatter(c[sel, iu], c[sel, iv], s=0.6, color=pal[key], alpha=0.9, linewidths=0,
                           zorder=2, label=key if key != "off" else "coil off")
        ax.legend(loc="upper right", fontsize=7, markerscale=12, frameon=True)
    ax.set_xlim(u[0], u[-1])
    ax.set_ylim(v[0], v[-1])
    ax.set_aspect("equal")
    ax.set_xlabel(f"{pl.axes[0]} (mm, from the part's centre)", fontsize=8)
    ax.set_ylabel(f"{pl.axes[1]} (mm)", fontsize=8)
    ax.set_title(f"|B| and its direction on the {pl.name}\n(dots: the beads within 0.6 mm of it)",
                 fontsize=9)
    ax.tick_params(labelsize=7)


def _lines(ax, result, pal) -> None:
    colours = ["#1a1a1a", "#2ca02c", "#9467bd", "#8c564b", "#e377c2"]
    for k, ln in enumerate(result.lines):
        d = ln.line.distance_mm()
        bb = np.linalg.norm(ln.b_t, axis=1) * 1e3
        ax.plot(d, bb, color=colours[k % len(colours)], lw=1.6, label=f"|B| along {ln.line.name}")
    ax.set_yscale("log")
    ax.set_xlabel("distance from the part's centre (mm)", fontsize=8)
    ax.set_ylabel("|B| (mT)", fontsize=8)
    ax.set_title("line profiles", fontsize=9)
    ax.grid(True, which="both", lw=0.3, alpha=0.5)
    ax.legend(fontsize=7)
    ax.tick_params(labelsize=7)


def _moments(ax, result, pal) -> None:
    m = np.asarray(result.moment_a_m2, dtype=float)
    main = int(np.argmax(np.abs(m))) if np.abs(m).max() > 0 else 2
    per_domain = len(result.by_domain) > 1 and any(" " in k for k in result.by_domain)
    if per_domain:
        names = list(result.by_domain)
        vals = np.array([result.by_domain[n]["net_a_m2"] for n in names])
        colours = [pal["N"] if "(N)" in n else pal["S"] if "(S)" in n else pal["off"] for n in names]
        y = np.arange(len(names))
        comp = _dominant(vals)
        ax.barh(y, vals[:, comp] * 1e3, color=colours)
        ax.set_yticks(y, names, fontsize=7)
        ax.invert_yaxis()
        ax.set_xlabel(f"m_{'xyz'[comp]} per domain (mA m2)", fontsize=8)
        ax.set_title("moment per domain (the map's domains, realised polarity)", fontsize=9)
    else:
        zs = sorted(result.by_layer)
        vals = np.array([result.by_layer[z]["net_a_m2"] for z in zs]) if zs else np.zeros((0, 3))
        for a, col in zip(range(3), ("#d62728", "#2ca02c", "#1f5fd6")):
            ax.plot(vals[:, a] * 1e3 if len(vals) else [], zs, marker=".", lw=1, color=col,
                    label=f"m_{'xyz'[a]}")
        ax.set_ylabel("layer Z (printer, mm)", fontsize=8)
        ax.set_xlabel("moment per layer (mA m2)", fontsize=8)
        ax.set_title("moment per layer", fontsize=9)
        ax.legend(fontsize=7)
    ax.axvline(0, color="#1a1a1a", lw=0.6)
    ax.tick_params(labelsize=7)
    ax.text(0.02, 0.02, f"net m_{'xyz'[main]} {m[main] * 1e3:.3g} mA m2", transform=ax.transAxes, fontsize=7)


def _dominant(vals: np.ndarray) -> int:
    return int(np.argmax(np.abs(vals).sum(axis=0))) if len(vals) else 2
