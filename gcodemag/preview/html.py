"""The HTML report: one self-contained file (no network, no CDN), readable offline in any browser.

It holds the check's summary (fidelity, toggles, time, coil temperature over time as inline SVG), the
layer map on a ``<canvas>`` with a layer slider, the side view on a canvas (the slider's layer marked
in it) and a rotatable 3D view (canvas 2D projection, mouse drag and wheel). The toolpath is embedded
as compact JSON: per layer, polylines in 0.01 mm integer steps, delta-encoded. A Content-Security-Policy meta tag
forbids every fetch, so a stray network access fails loudly in the browser's console.

Big files are merged and simplified (see :mod:`gcodemag.preview.polylines`); the page says so.
"""

from __future__ import annotations

import html as html_mod
import json
from pathlib import Path

import numpy as np

from ..polemap.model import POLARITY_CODE
from .data import POL_NAMES, Toolpath
from .mapgeom import domain_sections, rings
from .polylines import merged_polylines
from .style import palette as get_palette

__all__ = ["report_html", "MAX_HTML_SEGMENTS", "MAX_HTML_TRAVEL_SEGMENTS", "CSP"]

MAX_HTML_SEGMENTS = 900_000
MAX_HTML_TRAVEL_SEGMENTS = 150_000
QUANTUM_MM = 0.01
CSP = "default-src 'none'; script-src 'unsafe-inline'; style-src 'unsafe-inline'; img-src data:"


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
    e = tp.extrusions
    out: list[list[int]] = [[] for _ in range(n_layers)]
    if len(e) < 2:
        return out
    ch = np.nonzero(e["realised"][1:] != e["realised"][:-1])[0] + 1
    if len(ch) > 200_000:
        ch = ch[:: len(ch) // 200_000 + 1]
    for i in ch.tolist():
        r = e[i]
        out[int(r["layer"])].extend([int(round((r["x0"] - origin[0]) / QUANTUM_MM)),
                                     int(round((r["y0"] - origin[1]) / QUANTUM_MM))])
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


def _side_data(tp: Toolpath, axis: str) -> dict:
    """The side view for the page's canvas: bead rectangles and the map's target grid (RLE rows)."""
    from .section import side_section, target_grid
    sec = side_section(tp, axis)
    h0, h1, z0, z1 = sec.view_mm
    q = lambda v: np.round(np.asarray(v) / QUANTUM_MM).astype(np.int64)  # noqa: E731
    code = sec.realised.astype(np.int64) * 2 + sec.mismatch.astype(np.int64)
    rects = np.column_stack([q(sec.left_mm - h0), q(sec.right_mm - h0), q(sec.bottom_mm - z0),
                             q(sec.top_mm - z0), code]).ravel().tolist()
    out = {"axis": sec.axis, "other": sec.other, "at": round(sec.at_mm, 3), "half": round(sec.half_mm, 3),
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
                travel: bool = False, max_segments: int = MAX_HTML_SEGMENTS) -> tuple[str, list[str]]:
    """The report as one HTML string (``travel``: the travel check box starts ticked).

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
    length = tp.lengths_mm(tp.extrusions)
    e = tp.extrusions
    by_pol = {name: float(length[e["realised"] == k].sum()) for k, name in enumerate(POL_NAMES)}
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
        "maps": sections, "mapIndex": map_index, "layer": int(layer), "hasMap": tp.pole_map is not None,
        "pal": [pal["off"], pal["N"], pal["S"]], "mismatch": pal["mismatch"],
        "boundary": pal["boundary"], "travelColour": pal["travel"],
    }
    data["side"] = _side_data(tp, side_axis)
    temp_svg = _temp_svg(tp, pal)
    all_notes = list(tp.notes) + notes
    return _page(data, summary, temp_svg, all_notes, pal), notes


def _page(data: dict, summary: dict, temp_svg: str, notes: list[str], pal: dict) -> str:
    esc = html_mod.escape
    rows = "".join(f"<tr><th>{esc(k)}</th><td>{esc(v)}</td></tr>" for k, v in summary.items())
    note_html = "".join(f"<li>{esc(n)}</li>" for n in notes) or "<li>none: every segment is shown</li>"
    temp = temp_svg or ("<p class=\"muted\">No coil temperature: the simulator (gcodemag.sim) is not "
                        "in this installation, so polarity is read from the coil commands with ideal "
                        "switching.</p>")
    payload = json.dumps(data, separators=(",", ":")).replace("</", "<\\/")
    legend = "".join(f'<span class="sw" style="background:{pal[k]}"></span>{t} '
                     for k, t in (("N", "N"), ("S", "S"), ("off", "coil off")))
    legend += f'<span class="sw" style="background:{pal["mismatch"]}"></span>not the map\'s polarity '
    legend += '<span class="dot"></span>coil switch'
    vx0, vy0, vx1, vy1 = data["view"]
    map_h = int(min(max(760 * (vy1 - vy0) / max(vx1 - vx0, 1e-9), 260), 760))
    sh0, sh1, sz0, sz1 = data["side"]["view"]
    side_h = int(min(max(620 * (sz1 - sz0) / max(sh1 - sh0, 1e-9), 200), 700)) + 40
    return (_TEMPLATE.replace("%CSP%", CSP).replace("%MAPH%", str(map_h))
            .replace("%TITLE%", esc(data["file"]))
            .replace("%ROWS%", rows).replace("%NOTES%", note_html).replace("%TEMP%", temp)
            .replace("%SIDEH%", str(side_h)).replace("%LEGEND%", legend).replace("%DATA%", payload)
            .replace("%JS%", _JS))


_TEMPLATE = """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<meta http-equiv="Content-Security-Policy" content="%CSP%">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>gcodemag preview: %TITLE%</title>
<style>
body{font:14px/1.4 system-ui,-apple-system,"Segoe UI",sans-serif;margin:0;padding:12px 18px;color:#222}
h1{font-size:18px;margin:4px 0 10px} h2{font-size:15px;margin:18px 0 6px}
table{border-collapse:collapse} th{text-align:left;padding:2px 14px 2px 0;font-weight:600;vertical-align:top}
td{padding:2px 0} .muted{color:#666} .sw{display:inline-block;width:22px;height:10px;margin:0 4px 0 10px;
vertical-align:middle} .dot{display:inline-block;width:7px;height:7px;border-radius:50%;background:#000;
margin:0 4px 0 10px} .row{display:flex;flex-wrap:wrap;gap:24px;align-items:flex-start}
canvas{border:1px solid #bbb;background:#fff;touch-action:none} #c3d{cursor:grab}
.ctl{margin:6px 0} input[type=range]{width:420px;vertical-align:middle} img{max-width:100%}
</style></head><body>
<h1>gcodemag preview: %TITLE%</h1>
<div class="row"><div><h2>Check summary</h2><table id="summary">%ROWS%</table>
<h2>Shown as</h2><ul id="notes">%NOTES%</ul></div>
<div><h2>Coil temperature</h2>%TEMP%</div></div>
<h2>Layer map</h2>
<div class="ctl"><label>layer <input id="slider" type="range" min="0" max="0" value="0"></label>
<span id="layerinfo"></span> <label><input id="showTravel" type="checkbox"> travel</label>
<label><input id="showMap" type="checkbox" checked> pole map</label></div>
<div class="ctl">%LEGEND%</div>
<canvas id="map" width="760" height="%MAPH%"></canvas>
<div class="row"><div><h2>Side view</h2><p class="muted" id="sideinfo"></p>
<canvas id="side" width="620" height="%SIDEH%"></canvas></div>
<div><h2>3D view</h2><p class="muted">drag to rotate, wheel to zoom</p>
<canvas id="c3d" width="620" height="520"></canvas></div></div>
<script id="gcodemag-data" type="application/json">%DATA%</script>
<script>%JS%</script>
</body></html>
"""

_JS = r"""
"use strict";
(function () {
  const D = JSON.parse(document.getElementById("gcodemag-data").textContent);
  const api = {ready: false, layer: 0};
  window.gcodemag = api;
  const nL = D.z.length, q = D.q;
  // Decode one layer's polylines: [{c, w, pts:[x,y,...] in mm}].
  function decode(flat, withWidth) {
    const out = [];
    let i = 0;
    while (i < flat.length) {
      const c = flat[i], w = flat[i + 1] * q, n = flat[i + 2];
      i += 3;
      const pts = new Float64Array(2 * n);
      let x = 0, y = 0;
      for (let k = 0; k < n; k++) {
        x = (k === 0 ? 0 : x) + flat[i]; y = (k === 0 ? 0 : y) + flat[i + 1];
        pts[2 * k] = D.origin[0] + x * q; pts[2 * k + 1] = D.origin[1] + y * q;
        i += 2;
      }
      out.push({c: c, w: withWidth ? w : 0, pts: pts});
    }
    return out;
  }
  const cache = new Map();
  function layerData(k) {
    if (!cache.has(k)) cache.set(k, {ext: decode(D.ext[k], true), travel: decode(D.travel[k], false)});
    return cache.get(k);
  }
  // ---- layer map ------------------------------------------------------------------------------
  const cv = document.getElementById("map"), ctx = cv.getContext("2d");
  const vx0 = D.view[0], vy0 = D.view[1], vx1 = D.view[2], vy1 = D.view[3];
  const margin = 30;
  const scale = Math.min((cv.width - 2 * margin) / (vx1 - vx0), (cv.height - 2 * margin) / (vy1 - vy0));
  const offX = (cv.width - scale * (vx1 - vx0)) / 2, offY = (cv.height - scale * (vy1 - vy0)) / 2;
  function sx(x) { return offX + (x - vx0) * scale; }
  function sy(y) { return cv.height - offY - (y - vy0) * scale; }
  function path(pts) {
    ctx.beginPath();
    ctx.moveTo(sx(pts[0]), sy(pts[1]));
    for (let k = 2; k < pts.length; k += 2) ctx.lineTo(sx(pts[k]), sy(pts[k + 1]));
  }
  function drawLayer(k) {
    api.layer = k;
    ctx.clearRect(0, 0, cv.width, cv.height);
    ctx.fillStyle = "#fff"; ctx.fillRect(0, 0, cv.width, cv.height);
    const showMap = document.getElementById("showMap").checked;
    const mi = D.mapIndex[k];
    if (showMap && mi >= 0) {
      for (const dom of D.maps[mi]) {
        for (const r of dom.r) {
          const pts = r.map((v, j) => D.origin[j % 2] + v * q);
          path(pts); ctx.closePath();
          ctx.globalAlpha = 0.10; ctx.fillStyle = D.pal[dom.p]; ctx.fill();
          ctx.globalAlpha = 1.0;
        }
      }
    }
    const L = layerData(k);
    if (document.getElementById("showTravel").checked) {
      ctx.setLineDash([4, 3]); ctx.lineWidth = 0.8; ctx.strokeStyle = D.travelColour;
      for (const p of L.travel) { path(p.pts); ctx.stroke(); }
      ctx.setLineDash([]);
    }
    ctx.lineJoin = "round";
    ctx.lineCap = "butt";
    for (const p of L.ext) {
      path(p.pts); ctx.strokeStyle = D.pal[p.c >> 1]; ctx.lineWidth = Math.max(p.w * scale, 0.5);
      ctx.stroke();
    }
    // Beads that disagree with the map: a halo over their neighbours, then the bead again.
    for (const p of L.ext) {
      if (p.c % 2 !== 1) continue;
      path(p.pts); ctx.lineCap = "round"; ctx.strokeStyle = D.mismatch;
      ctx.lineWidth = p.w * scale + 5; ctx.stroke();
      ctx.lineCap = "butt"; ctx.strokeStyle = D.pal[p.c >> 1];
      ctx.lineWidth = Math.max(p.w * scale, 0.5); ctx.stroke();
    }
    if (showMap && mi >= 0) {
      ctx.strokeStyle = D.boundary; ctx.lineWidth = 1;
      for (const dom of D.maps[mi]) for (const r of dom.r) {
        path(r.map((v, j) => D.origin[j % 2] + v * q)); ctx.closePath(); ctx.stroke();
      }
    }
    const sw = D.sw[k];
    ctx.fillStyle = "#000";
    for (let j = 0; j < sw.length; j += 2) {
      ctx.beginPath();
      ctx.arc(sx(D.origin[0] + sw[j] * q), sy(D.origin[1] + sw[j + 1] * q), 2.2, 0, 2 * Math.PI);
      ctx.fill();
    }
    // Scale bar.
    const span = vx1 - vx0, raw = span / 5, p10 = Math.pow(10, Math.floor(Math.log10(raw)));
    let bar = 10 * p10;
    for (const m of [1, 2, 5, 10]) { if (m * p10 >= raw) { bar = m * p10; break; } }
    ctx.strokeStyle = "#000"; ctx.lineWidth = 3; ctx.lineCap = "butt";
    ctx.beginPath(); ctx.moveTo(12, cv.height - 14); ctx.lineTo(12 + bar * scale, cv.height - 14);
    ctx.stroke();
    ctx.fillStyle = "#000"; ctx.font = "12px sans-serif";
    ctx.fillText(bar + " mm", 14, cv.height - 20);
    document.getElementById("layerinfo").textContent =
      "layer " + k + " of " + nL + ", Z " + D.z[k].toFixed(2) + " mm (height " + D.h[k].toFixed(2) + " mm)";
  }
  // ---- side view ----------------------------------------------------------------------------
  const S = D.side, sc = document.getElementById("side"), sg = sc.getContext("2d");
  const sh0 = S.view[0], sh1 = S.view[1], sz0 = S.view[2], sz1 = S.view[3];
  const sm = 34;
  const sScale = Math.min((sc.width - 2 * sm) / (sh1 - sh0), (sc.height - 2 * sm) / (sz1 - sz0));
  const sOffX = (sc.width - sScale * (sh1 - sh0)) / 2, sOffY = (sc.height - sScale * (sz1 - sz0)) / 2;
  function ux(h) { return sOffX + (h - sh0) * sScale; }
  function uy(z) { return sc.height - sOffY - (z - sz0) * sScale; }
  function drawSide(k) {
    sg.fillStyle = "#fff"; sg.fillRect(0, 0, sc.width, sc.height);
    const G = S.grid;
    if (G) {
      const nz = G.rows.length, dzc = (G.z1 - G.z0) / Math.max(nz - 1, 1);
      let nh = 0;
      for (let j = 1; j < G.rows[0].length; j += 2) nh += G.rows[0][j];
      const dhc = (G.h1 - G.h0) / Math.max(nh - 1, 1);
      const grid = [];
      for (let r = 0; r < nz; r++) {
        const row = new Int32Array(nh), rle = G.rows[r];
        let c = 0;
        for (let j = 0; j < rle.length; j += 2) {
          const v = rle[j], n = rle[j + 1];
          if (v > 0) {
            sg.globalAlpha = 0.18; sg.fillStyle = D.pal[G.pol[v]];
            sg.fillRect(ux(G.h0 + (c - 0.5) * dhc), uy(G.z0 + (r + 0.5) * dzc), n * dhc * sScale + 0.5,
                        dzc * sScale + 0.5);
            sg.globalAlpha = 1.0;
          }
          row.fill(v, c, c + n); c += n;
        }
        grid.push(row);
      }
      sg.strokeStyle = D.boundary; sg.lineWidth = 0.8; sg.beginPath();
      for (let r = 0; r < nz; r++) for (let c = 0; c < nh; c++) {
        const v = grid[r][c];
        const hx = G.h0 + (c + 0.5) * dhc, zb = G.z0 + (r - 0.5) * dzc, zt = zb + dzc;
        if (c + 1 < nh && grid[r][c + 1] !== v) { sg.moveTo(ux(hx), uy(zb)); sg.lineTo(ux(hx), uy(zt)); }
        if (r + 1 < nz && grid[r + 1][c] !== v) {
          sg.moveTo(ux(hx - dhc), uy(zt)); sg.lineTo(ux(hx), uy(zt));
        }
      }
      sg.stroke();
    }
    const R = S.rects;
    for (let i = 0; i < R.length; i += 5) {
      const l = sh0 + R[i] * q, r = sh0 + R[i + 1] * q, b = sz0 + R[i + 2] * q, t = sz0 + R[i + 3] * q;
      sg.fillStyle = D.pal[R[i + 4] >> 1];
      sg.fillRect(ux(l), uy(t), Math.max((r - l) * sScale, 0.8), Math.max((t - b) * sScale, 0.8));
      if (R[i + 4] % 2 === 1) {
        sg.strokeStyle = D.mismatch; sg.lineWidth = 1.5;
        sg.strokeRect(ux(l), uy(t), Math.max((r - l) * sScale, 0.8), Math.max((t - b) * sScale, 0.8));
      }
    }
    if (k !== undefined && nL > 0) {
      sg.setLineDash([5, 3]); sg.strokeStyle = "#000"; sg.lineWidth = 1;
      sg.strokeRect(ux(sh0) + 1, uy(D.z[k]), (sh1 - sh0) * sScale - 2, Math.max(D.h[k] * sScale, 1));
      sg.setLineDash([]);
    }
    sg.fillStyle = "#000"; sg.font = "11px sans-serif";
    sg.fillText("Z (mm)", 4, 12);
    for (let z = 0; z <= sz1; z += Math.max(1, Math.round((sz1 - sz0) / 8))) {
      sg.fillText(String(z), 4, uy(z) + 4);
      sg.fillRect(sOffX - 4, uy(z), 4, 1);
    }
    sg.fillText(S.axis.toUpperCase() + " (mm): " + sh0.toFixed(1) + " .. " + sh1.toFixed(1), sOffX,
                sc.height - 6);
  }
  document.getElementById("sideinfo").textContent = "section at " + S.other.toUpperCase() + " = " +
    S.at.toFixed(2) + " mm (slab " + (2 * S.half).toFixed(2) + " mm); shading: the map's target; " +
    "dashed: the layer shown above";
  api.sideToScreen = function (h, z) {
    const r = sc.getBoundingClientRect();
    return [r.left + window.scrollX + ux(h) * r.width / sc.width,
            r.top + window.scrollY + uy(z) * r.height / sc.height];
  };
  const slider = document.getElementById("slider");
  document.getElementById("showTravel").checked = D.travelOn;
  slider.max = String(Math.max(nL - 1, 0));
  slider.value = String(Math.min(D.layer, nL - 1));
  slider.addEventListener("input", () => { drawLayer(+slider.value); drawSide(+slider.value); });
  document.getElementById("showTravel").addEventListener("change", () => drawLayer(+slider.value));
  document.getElementById("showMap").addEventListener("change", () => drawLayer(+slider.value));
  api.setLayer = function (k) { slider.value = String(k); drawLayer(k); drawSide(k); };
  api.toScreen = function (x, y) {
    const r = cv.getBoundingClientRect();
    return [r.left + window.scrollX + sx(x) * r.width / cv.width,
            r.top + window.scrollY + sy(y) * r.height / cv.height];
  };
  // ---- 3D view (canvas 2D projection) -----------------------------------------------------------
  const c3 = document.getElementById("c3d"), g = c3.getContext("2d");
  const cx = (vx0 + vx1) / 2, cy = (vy0 + vy1) / 2, cz = D.zmax / 2;
  const radius = Math.hypot(vx1 - vx0, vy1 - vy0, D.zmax) / 2;
  let yaw = -0.6, pitch = 0.9, zoom = 1.0, dragging = false, lastX = 0, lastY = 0;
  let totalSeg = 0;
  for (let k = 0; k < nL; k++) totalSeg += D.ext[k].length / 2;
  function strideFor(budget) { return Math.max(1, Math.ceil(totalSeg / budget)); }
  function draw3d(budget) {
    const stride = strideFor(budget);
    g.fillStyle = "#fff"; g.fillRect(0, 0, c3.width, c3.height);
    const cyaw = Math.cos(yaw), syaw = Math.sin(yaw), cp = Math.cos(pitch), sp = Math.sin(pitch);
    const s = zoom * 0.9 * Math.min(c3.width, c3.height) / (2 * radius);
    const ox = c3.width / 2, oy = c3.height / 2;
    g.lineWidth = 1; g.lineCap = "round";
    for (let k = 0; k < nL; k += stride) {
      const z = D.z[k] - cz;
      const L = layerData(k).ext;
      for (const p of L) {
        g.strokeStyle = D.pal[p.c >> 1];
        g.beginPath();
        for (let j = 0; j < p.pts.length; j += 2) {
          const x = p.pts[j] - cx, y = p.pts[j + 1] - cy;
          const xr = cyaw * x - syaw * y, yr = syaw * x + cyaw * y;
          const u = ox + s * xr, v = oy - s * (cp * z - sp * yr);
          if (j === 0) g.moveTo(u, v); else g.lineTo(u, v);
        }
        g.stroke();
      }
    }
    g.fillStyle = "#555"; g.font = "12px sans-serif";
    g.fillText(stride > 1 ? "one layer in " + stride + " shown (decimated for speed)" : "all layers", 8, 16);
  }
  c3.addEventListener("pointerdown", (ev) => {
    dragging = true; lastX = ev.clientX; lastY = ev.clientY; c3.setPointerCapture(ev.pointerId);
  });
  c3.addEventListener("pointermove", (ev) => {
    if (!dragging) return;
    yaw += (ev.clientX - lastX) * 0.01; pitch += (ev.clientY - lastY) * 0.01;
    pitch = Math.max(-Math.PI / 2, Math.min(Math.PI / 2, pitch));
    lastX = ev.clientX; lastY = ev.clientY;
    requestAnimationFrame(() => draw3d(40000));
  });
  c3.addEventListener("pointerup", () => { dragging = false; draw3d(250000); });
  c3.addEventListener("wheel", (ev) => {
    ev.preventDefault(); zoom *= Math.exp(-ev.deltaY * 0.001); draw3d(80000);
  }, {passive: false});
  if (nL > 0) { drawLayer(+slider.value); drawSide(+slider.value); draw3d(250000); }
  api.ready = true;
  document.body.setAttribute("data-ready", "1");
})();
"""
