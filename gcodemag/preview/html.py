"""The HTML report: one self-contained file (no network, no CDN), readable offline in any browser.

It holds the check's summary (fidelity, toggles, time, coil temperature over time as inline SVG), the
layer map on a ``<canvas>`` with a layer slider, the side view on a canvas (the slider's layer marked
in it) and a rotatable 3D view (canvas 2D projection, mouse drag and wheel). The toolpath is embedded
as compact JSON: per layer, polylines in 0.01 mm integer steps, delta-encoded. A Content-Security-Policy meta tag
forbids every fetch, so a stray network access fails loudly in the browser's console.

Big files are merged and simplified (see :mod:`gcodemag.preview.polylines`); the page says so.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..polemap.model import POLARITIES, POLARITY_CODE
from .data import Toolpath
from .html_page import page
from .mapgeom import domain_sections, rings
from .polylines import merged_polylines
from .style import palette as get_palette

__all__ = ["report_html", "MAX_HTML_SEGMENTS", "MAX_HTML_TRAVEL_SEGMENTS"]

MAX_HTML_SEGMENTS = 900_000
MAX_HTML_TRAVEL_SEGMENTS = 150_000
QUANTUM_MM = 0.01


def _encode_layers(pl, n_layers: int, origin: np.ndarray, with_width: bool) -> list[list[int]]:
    """Per layer, one flat int list: [code, width (0.01 mm), n, x0, y0, dx, dy, ...] per polyline."""
    out: list[list[int]] = [[] for _ in range(n_layers)]
    if not len(pl):
        return out
    q = np.round((pl.xy - origin[None, :]) / QUANTUM_MM).astype(np.int64)
    d = q.copy()
    d[1:] -= q[:-1]
    starts = pl.offsets[:-1]
    d[starts] = q[starts]
    flat = d.ravel()
    code = (pl.realised.astype(np.int64) * 2 + pl.mismatch.astype(np.int64)).tolist()
    width = np.round(pl.width_mm / QUANTUM_MM).astype(np.int64).tolist() if with_width else None
    offsets = pl.offsets.tolist()
    layer = pl.layer.tolist()
    for i in range(len(pl)):
        a, b = offsets[i], offsets[i + 1]
        head = [code[i], width[i] if width is not None else 0, b - a]
        out[layer[i]].extend(head)
        out[layer[i]].extend(flat[2 * a:2 * b].tolist())
    return out


def _switch_points(tp: Toolpath, origin: np.ndarray, n_layers: int) -> list[list[int]]:
    """Per layer, where the coil's polarity changes (the start of the first bead after a switch)."""
    realised = tp.ext("realised")
    out: list[list[int]] = [[] for _ in range(n_layers)]
    if len(realised) < 2:
        return out
    ch = np.nonzero(realised[1:] != realised[:-1])[0] + 1
    if len(ch) > 200_000:
        ch = ch[:: len(ch) // 200_000 + 1]
    rows = np.nonzero(tp.ext_mask)[0][ch]
    xs, ys, layers = tp.seg["x0"][rows], tp.seg["y0"][rows], tp.seg["layer"][rows]
    for x, y, k in zip(xs.tolist(), ys.tolist(), layers.tolist()):
        out[int(k)].extend([int(round((x - origin[0]) / QUANTUM_MM)),
                            int(round((y - origin[1]) / QUANTUM_MM))])
    return out


def _map_layers(tp: Toolpath, view, origin: np.ndarray) -> tuple[list, list[int]]:
    """The map's domains per layer, de-duplicated: (unique sections, index per layer)."""
    if tp.pole_map is None:
        return [], [-1] * len(tp.layers_z_mm)
    uniq: dict[str, int] = {}
    sections: list = []
    index: list[int] = []
    for z in tp.layers_z_mm.tolist():
        items = []
        for geom, pol, label in domain_sections(tp.pole_map, z, view):
            rr = []
            for ring in rings(geom.simplify(QUANTUM_MM)):
                qr = np.round((ring - origin[None, :]) / QUANTUM_MM).astype(np.int64).ravel().tolist()
                rr.append(qr)
            items.append({"p": POLARITY_CODE.get(pol, 0), "l": label, "r": rr})
        key = json.dumps(items, separators=(",", ":"))
        if key not in uniq:
            uniq[key] = len(sections)
            sections.append(items)
        index.append(uniq[key])
    return sections, index


def _temp_svg(tp: Toolpath, pal: dict) -> str:
    """Coil temperature over time as inline SVG (empty text when there is no simulation)."""
    t, temp = tp.coil_t_s, tp.coil_temp_c
    if t is None or temp is None or len(t) < 2:
        return ""
    t = np.asarray(t, dtype=float)
    temp = np.asarray(temp, dtype=float)
    if len(t) > 2000:
        k = len(t) // 2000 + 1
        t, temp = t[::k], temp[::k]
    w, h, ml, mb, mt, mr = 640, 220, 50, 30, 10, 10
    t0, t1 = float(t.min()), float(t.max())
    y0, y1 = float(min(temp.min(), 20.0)), float(max(temp.max(), 30.0))
    if t1 <= t0:
        t1 = t0 + 1
    if y1 <= y0:
        y1 = y0 + 1

    def px(a, b):
        return ml + (a - t0) / (t1 - t0) * (w - ml - mr), mt + (1 - (b - y0) / (y1 - y0)) * (h - mt - mb)

    pts = " ".join("%.1f,%.1f" % px(a, b) for a, b in zip(t.tolist(), temp.tolist()))
    parts = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" role="img" '
             f'aria-label="coil temperature over time">',
             f'<rect x="{ml}" y="{mt}" width="{w - ml - mr}" height="{h - mt - mb}" fill="#fafafa" '
             'stroke="#888"/>']
    for frac in (0, 0.5, 1):
        yv = y0 + frac * (y1 - y0)
        _, yy = px(t0, yv)
        parts.append(f'<text x="{ml - 4}" y="{yy + 4:.1f}" font-size="11" text-anchor="end">{yv:.0f}'
                     '</text>')
        tv = t0 + frac * (t1 - t0)
        xx, _ = px(tv, y0)
        anchor = ("start", "middle", "end")[int(frac * 2)]
        parts.append(f'<text x="{xx:.1f}" y="{h - 12}" font-size="11" text-anchor="{anchor}">'
                     f'{tv / 60:.1f} min</text>')
    parts.append(f'<polyline fill="none" stroke="{pal["N"]}" stroke-width="1.5" points="{pts}"/>')
    parts.append(f'<text x="{ml + 6}" y="{mt + 14}" font-size="11">coil temperature (C); max '
                 f'{temp.max():.1f} C</text></svg>')
    return "".join(parts)


def _fmt_time(s: float | None) -> str:
    if s is None:
        return "n/a"
    h, rem = divmod(int(round(s)), 3600)
    m, sec = divmod(rem, 60)
    return f"{h} h {m:02d} min {sec:02d} s" if h else f"{m} min {sec:02d} s"


def _side_data(tp: Toolpath, sec) -> dict:
    """The side view for the page's canvas: bead rectangles and the map's target grid (RLE rows)."""
    from .section import target_grid
    h0, h1, z0, z1 = sec.view_mm
    q = lambda v: np.round(np.asarray(v) / QUANTUM_MM).astype(np.int64)  # noqa: E731
    code = sec.realised.astype(np.int64) * 2 + sec.mismatch.astype(np.int64)
    rects = np.column_stack([q(sec.left_mm - h0), q(sec.right_mm - h0), q(sec.bottom_mm - z0),
                             q(sec.top_mm - z0), code]).ravel().tolist()
    out = {"axis": sec.axis, "other": sec.other, "at": round(sec.at_mm, 3), "half": round(sec.half_mm, 3),
           "moved": round(sec.moved_mm, 3),
           "view": [round(v, 4) for v in sec.view_mm], "rects": rects, "grid": None}
    grid = target_grid(tp, sec, nh=300, nz=200)
    if grid is not None:
        hs, zs, dom, pol = grid
        rows = []
        for row in dom.tolist():
            rle: list[int] = []
            for v in row:
                if rle and rle[-2] == v:
                    rle[-1] += 1
                else:
                    rle += [v, 1]
            rows.append(rle)
        out["grid"] = {"h0": float(hs[0]), "h1": float(hs[-1]), "z0": float(zs[0]), "z1": float(zs[-1]),
                       "pol": pol.tolist(), "rows": rows}
    return out


def report_html(tp: Toolpath, *, palette: str | None = None, layer: int = 0, side_axis: str = "x",
                travel: bool = False, max_segments: int = MAX_HTML_SEGMENTS, section=None
                ) -> tuple[str, list[str]]:
    """The report as one HTML string (``travel``: the travel check box starts ticked; ``layer`` the
    0-based index of the layer the slider starts at; ``section`` the side view's
    :class:`.section.Section`, default through the centre along ``side_axis``).

    Returns (text, notes on what was thinned).
    """
    pal = get_palette(palette)
    n = len(tp.layers_z_mm)
    lo, hi = tp.bounds_mm()
    pad = 2.0 + 0.06 * float(max(hi[0] - lo[0], hi[1] - lo[1]))
    view = (float(lo[0] - pad), float(lo[1] - pad), float(hi[0] + pad), float(hi[1] + pad))
    origin = np.array([view[0], view[1]])
    pl, notes = merged_polylines(tp, max_segments)
    ext_layers = _encode_layers(pl, n, origin, True)
    travel_layers: list[list[int]] = [[] for _ in range(n)]
    travel_count = int(np.count_nonzero(tp.seg["kind"] == 0))
    if travel_count <= MAX_HTML_TRAVEL_SEGMENTS:
        tpl, _ = merged_polylines(tp, MAX_HTML_TRAVEL_SEGMENTS, kind=0)
        travel_layers = _encode_layers(tpl, n, origin, False)
    else:
        notes.append(f"{travel_count} travel moves are left out of the page (more than "
                     f"{MAX_HTML_TRAVEL_SEGMENTS})")
    sections, map_index = _map_layers(tp, view, origin)
    length = tp.lengths_mm()[tp.ext_mask]
    e = tp.rows(tp.ext_mask, ("realised", "target"))
    by_pol = {name: float(length[e["realised"] == k].sum()) for k, name in enumerate(POLARITIES)}
    summary = {
        "polarity from": tp.source,
        "fidelity": "n/a (no pole map)" if tp.fidelity_r is None else f"{tp.fidelity_r * 100:.2f} % of "
                    "the extruded length has the map's polarity",
        "coil toggles": str(tp.toggles),
        "print time": _fmt_time(tp.time_s),
        "layers": f"{n}, Z {tp.layers_z_mm[0]:.2f} .. {tp.layers_z_mm[-1]:.2f} mm" if n else "0",
        "extruded length": ", ".join(f"{k} {v:.0f} mm" for k, v in by_pol.items()),
        "filament diameter": f"{tp.filament_diameter_mm:g} mm",
    }
    for k, v in tp.summary.items():
        summary.setdefault(k, str(v))
    if tp.pole_map is not None:
        bad = (e["target"] >= 0) & (e["realised"] != e["target"])
        summary["beads not as the map says"] = f"{float(length[bad].sum()):.1f} mm"
    data = {
        "file": Path(tp.file).name, "q": QUANTUM_MM, "origin": origin.round(4).tolist(),
        "view": [round(v, 4) for v in view], "zmax": float(hi[2]),
        "z": [round(float(z), 4) for z in tp.layers_z_mm],
        "h": [round(float(h), 4) for h in tp.layer_height_mm],
        "ext": ext_layers, "travel": travel_layers, "travelOn": bool(travel),
        "sw": _switch_points(tp, origin, n),
        "maps": sections, "mapIndex": map_index, "layer": int(layer) + 1, "hasMap": tp.pole_map is not None,
        "pal": [pal["off"], pal["N"], pal["S"]], "mismatch": pal["mismatch"],
        "boundary": pal["boundary"], "travelColour": pal["travel"],
    }
    if section is None:
        from .section import side_section
        section = side_section(tp, side_axis)
    data["side"] = _side_data(tp, section)
    temp_svg = _temp_svg(tp, pal)
    all_notes = list(tp.notes) + notes + section.notes
    return page(data, summary, temp_svg, all_notes, pal, tp.limits), notes
