"""The HTML report's page: the template, its script, and filling them in.

The page draws everything itself on canvases from the embedded JSON (:mod:`.html` makes it); the
Content-Security-Policy forbids every fetch.
"""

from __future__ import annotations

import html as html_mod
import json

__all__ = ["page", "CSP"]

CSP = "default-src 'none'; script-src 'unsafe-inline'; style-src 'unsafe-inline'; img-src data:"


def page(data: dict, summary: dict, temp_svg: str, notes: list[str], pal: dict,
         limits: list | None = None) -> str:
    """The whole page: ``data`` the toolpath JSON, ``summary`` the table's rows, ``pal`` the palette,
    ``limits`` the check's :class:`gcodemag.sim.LimitResult` list (its own texts, as ``check``
    prints them)."""
    esc = html_mod.escape
    rows = "".join(f"<tr><th>{esc(k)}</th><td>{esc(v)}</td></tr>" for k, v in summary.items())
    if limits:
        verdict = ("all limits pass" if all(x.ok for x in limits)
                   else "LIMITS FAILED (gcodemag check --explain says what each figure means)")
        lim_html = ("<table id=\"limits\">" + "".join(
            f'<tr class="{"pass" if x.ok else "fail"}"><th>[{"PASS" if x.ok else "FAIL"}]</th>'
            f"<td>{esc(x.text)}</td></tr>" for x in limits)
            + f'</table><p id="verdict">{esc(verdict)}</p>')
    else:
        lim_html = '<p class="muted" id="verdict">No check limits: the toolpath was not simulated.</p>'

    note_html = "".join(f"<li>{esc(n)}</li>" for n in notes) or "<li>none: every segment is shown</li>"
    temp = temp_svg or "<p class=\"muted\">No coil temperature: the simulation has too few samples.</p>"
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
            .replace("%ROWS%", rows).replace("%LIMITS%", lim_html).replace("%NOTES%", note_html).replace("%TEMP%", temp)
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
tr.fail th{color:#b00} tr.pass th{color:#070} .ctl{margin:6px 0} input[type=range]{width:420px;vertical-align:middle} img{max-width:100%}
</style></head><body>
<h1>gcodemag preview: %TITLE%</h1>
<div class="row"><div><h2>Check summary</h2><table id="summary">%ROWS%</table>
<h2>Check limits</h2>%LIMITS%
<h2>Shown as</h2><ul id="notes">%NOTES%</ul></div>
<div><h2>Coil temperature</h2>%TEMP%</div></div>
<h2>Layer map</h2>
<div class="ctl"><label>layer <input id="slider" type="range" min="1" max="1" value="1"></label>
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
  // k: the layer's index into D.z (from 0); the page shows and takes layer numbers (from 1).
  function drawLayer(k) {
    api.layer = k + 1;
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
      "layer " + (k + 1) + " of " + nL + ", Z " + D.z[k].toFixed(2) + " mm (height " + D.h[k].toFixed(2) + " mm)";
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
    S.at.toFixed(2) + " mm (slab " + (2 * S.half).toFixed(2) + " mm" +
    (S.moved ? ", " + S.moved.toFixed(2) + " mm off the centre, which lies on a domain boundary" : "") +
    "); shading: the map's target; " +
    "dashed: the layer shown above";
  api.sideToScreen = function (h, z) {
    const r = sc.getBoundingClientRect();
    return [r.left + window.scrollX + ux(h) * r.width / sc.width,
            r.top + window.scrollY + uy(z) * r.height / sc.height];
  };
  const slider = document.getElementById("slider");
  document.getElementById("showTravel").checked = D.travelOn;
  slider.max = String(Math.max(nL, 1));
  slider.value = String(Math.min(D.layer, nL));
  const shown = () => +slider.value - 1;
  slider.addEventListener("input", () => { drawLayer(shown()); drawSide(shown()); });
  document.getElementById("showTravel").addEventListener("change", () => drawLayer(shown()));
  document.getElementById("showMap").addEventListener("change", () => drawLayer(shown()));
  api.setLayer = function (n) { slider.value = String(n); drawLayer(n - 1); drawSide(n - 1); };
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
  if (nL > 0) { drawLayer(shown()); drawSide(shown()); draw3d(250000); }
  api.ready = true;
  document.body.setAttribute("data-ready", "1");
})();
"""
