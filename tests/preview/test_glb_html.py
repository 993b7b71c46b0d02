"""GLB round trip through trimesh, and the HTML report in a real headless Chromium."""

from __future__ import annotations

import io
import re

import numpy as np
import pytest
from PIL import Image

import gcodemag
from gcodemag.preview import preview
from gcodemag.preview.style import PALETTES, hex_to_rgb

from .cdp import chromium_path
from .conftest import BAR_MAP, CAPSULE_MAP, SAMPLES
from .test_pictures import BAR_X0, BAR_X1, BAR_YC, assert_snns, classify


def _polarity_lengths(tp) -> dict[str, float]:
    e = tp.extrusions
    length = tp.lengths_mm(e)
    return {name: float(length[e["realised"] == k].sum()) for k, name in enumerate(("off", "N", "S"))}


@pytest.mark.parametrize("which, pmap", [("bar", BAR_MAP), ("capsule", CAPSULE_MAP)])
def test_glb_loads_back_with_colours_in_proportion_to_length(processed, tmp_path, which, pmap):
    import trimesh
    out = tmp_path / f"{which}.glb"
    res = preview(str(processed[which]), str(out), pole_map=str(pmap))
    assert out.read_bytes()[:4] == b"glTF"
    scene = trimesh.load(str(out))
    assert isinstance(scene, trimesh.Scene)
    lengths = _polarity_lengths(res.toolpath)
    pal = PALETTES["default"]
    area = {}
    for name, geom in scene.geometry.items():
        colours = np.unique(geom.visual.vertex_colors[:, :3], axis=0)
        assert len(colours) == 1 and tuple(colours[0]) == hex_to_rgb(pal[name]), (name, colours)
        assert len(geom.vertices) == 8 * len(geom.faces) // 12  # a box per bead
        area[name] = float(geom.area)
    assert set(area) == {k for k, v in lengths.items() if v > 0}
    # A box's area is about 2 (w + h) L: the colour shares follow the extruded length.
    total_a, total_l = sum(area.values()), sum(lengths.values())
    for name in ("N", "S"):
        assert area[name] / total_a == pytest.approx(lengths[name] / total_l, abs=0.03), name


def test_glb_decimates_to_its_budget(capsule_toolpath):
    from gcodemag.preview.glb import toolpath_scene
    scene, notes = toolpath_scene(capsule_toolpath, max_segments=5000)
    faces = sum(len(g.faces) for g in scene.geometry.values())
    assert faces <= 12 * 5000
    assert notes and any("simplified" in n or "every" in n for n in notes)


def test_html_is_self_contained(processed, tmp_path):
    out = tmp_path / "bar.html"
    preview(str(processed["bar"]), str(out), pole_map=str(BAR_MAP))
    text = out.read_text()
    assert "Content-Security-Policy" in text and "default-src 'none'" in text
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:|//)""", text)
    assert "<link" not in text and "@import" not in text
    assert "<img" not in text  # every picture is drawn by the page itself
    assert 'aria-label="coil temperature over time"' in text and "<polyline" in text
    assert "simulator (sync model: stop)" in text


def _open(path, expressions, before=None):
    from .cdp import Browser
    profile = path.parent / "chromium-profile"  # fresh per test (tmp_path); pytest cleans it up
    profile.mkdir()
    with Browser(str(profile)) as b:
        return b.open(str(path), expressions, before)


_CANVAS_HASH = ("(() => { const c = document.getElementById('c3d');"
                " const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;"
                " let h = 0; for (let i = 0; i < d.length; i += 4)"
                " h = (h * 31 + d[i] + 7 * d[i + 2]) % 1000000007;"
                " return h; })()")


@pytest.mark.skipif(chromium_path() is None,
                    reason="chromium is not installed (Debian: apt-get install chromium); CI installs it")
def test_html_3d_view_turns_when_dragged(processed, tmp_path):
    pytest.importorskip("websocket", reason="needs websocket-client (pip install websocket-client)")
    out = tmp_path / "bar.html"
    preview(str(processed["bar"]), str(out), pole_map=str(BAR_MAP))

    def drag(b):
        before = b.evaluate(_CANVAS_HASH)
        r = b.evaluate("(() => { const c = document.getElementById('c3d'); c.scrollIntoView();"
                       " const r = c.getBoundingClientRect();"
                       " return [r.left, r.top, r.width, r.height]; })()")
        x, y = r[0] + r[2] / 2, r[1] + r[3] / 2
        b.drag(x, y, x + 120, y + 40)
        return {"before": before}

    run = _open(out, {"after": _CANVAS_HASH}, before=drag)
    assert run.console_errors == []
    assert run.values["before"] != run.values["after"]


@pytest.mark.skipif(chromium_path() is None,
                    reason="chromium is not installed (Debian: apt-get install chromium); CI installs it")
def test_html_report_in_headless_chromium(processed, tmp_path):
    pytest.importorskip("websocket", reason="needs websocket-client (pip install websocket-client)")
    out = tmp_path / "bar.html"
    preview(str(processed["bar"]), str(out), pole_map=str(BAR_MAP), layer=6, travel=True)
    q = (BAR_X1 - BAR_X0) / 4
    xs = [float(x) for k in range(4)
          for x in np.linspace(BAR_X0 + k * q + 0.6, BAR_X0 + (k + 1) * q - 0.6, 21)]
    dys = (-0.8, -0.4, 0.0, 0.4, 0.8)
    pts_js = "[" + ",".join(f"window.gcodemag.toScreen({x},{BAR_YC + dy})" for x in xs for dy in dys) + "]"
    run = _open(out, {"ready": "window.gcodemag.ready", "layer": "window.gcodemag.layer",
                      "pts": pts_js, "canvases": "document.querySelectorAll('canvas').length",
                      "summary": "document.getElementById('summary').innerText",
                      "layerinfo": "document.getElementById('layerinfo').textContent",
                      "travel": "document.getElementById('showTravel').checked",
                      "slider": "[document.getElementById('slider').min, document.getElementById('slider').max,"
                                " document.getElementById('slider').value]",
                      "limits": "document.getElementById('limits').innerText",
                      "verdict": "document.getElementById('verdict').textContent"})
    assert run.console_errors == [] and run.console_warnings == []
    page_url = "file://" + str(out.resolve())
    foreign = [u for u in run.requests if u != page_url and not u.startswith("data:")]
    assert foreign == [], foreign
    assert run.values["ready"] is True and run.values["layer"] == 6 and run.values["canvases"] == 3
    assert "fidelity" in run.values["summary"] and "layer 6 of 10, Z 1.20 mm" in run.values["layerinfo"]
    assert run.values["travel"] is True
    assert run.values["slider"] == ["1", "10", "6"]     # the slider counts layers from 1, as slicers do
    shown = [" ".join(row.split()) for row in run.values["limits"].splitlines() if row.strip()]
    assert shown == [" ".join(w.split()) for w in _check_limit_lines(processed["bar"], BAR_MAP)]
    assert run.values["verdict"] == "all limits pass"
    img = Image.open(io.BytesIO(run.screenshot_png)).convert("RGB")
    pal = PALETTES["default"]
    votes = []
    per_q = 21 * len(dys)
    pts = run.values["pts"]
    for k in range(4):
        counts: dict[str, int] = {}
        for cx, cy in pts[k * per_q:(k + 1) * per_q]:
            name = classify(img.getpixel((int(round(cx)), int(round(cy)))), pal)
            counts[name] = counts.get(name, 0) + 1
        votes.append(counts)
    assert_snns(votes)


@pytest.mark.skipif(chromium_path() is None,
                    reason="chromium is not installed (Debian: apt-get install chromium); CI installs it")
def test_html_slider_and_3d_in_chromium_capsule(processed, tmp_path):
    pytest.importorskip("websocket", reason="needs websocket-client (pip install websocket-client)")
    out = tmp_path / "caps.html"
    preview(str(processed["capsule"]), str(out), pole_map=str(CAPSULE_MAP), palette="colorblind")
    # Layer 5 (Z 1.0, lower S stripe): the slider redraws the canvas.
    js_pt = "window.gcodemag.toScreen(106.25, 100)"
    stripe = 19.0 / 8
    side_pts = [(wall, (k + 0.5) * stripe) for wall in (93.75, 106.25) for k in range(8)]
    side_js = "[" + ",".join(f"window.gcodemag.sideToScreen({h},{z})" for h, z in side_pts) + "]"
    run = _open(out, {"a": f"(window.gcodemag.setLayer(5), {js_pt})", "side": side_js,
                      "mid3d": "(() => { const c = document.getElementById('c3d');"
                               " const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;"
                               " let n = 0; for (let i = 0; i < d.length; i += 4)"
                               " if (d[i] !== 255 || d[i+1] !== 255 || d[i+2] !== 255) n++; return n; })()"})
    assert run.console_errors == []
    assert run.values["mid3d"] > 5000  # the 3D view drew the part
    img = Image.open(io.BytesIO(run.screenshot_png)).convert("RGB")
    cx, cy = run.values["a"]
    pal = PALETTES["colorblind"]
    names = [classify(img.getpixel((int(cx) + dx, int(cy) + dy)), pal)
             for dx in (-1, 0, 1) for dy in (-1, 0, 1)]
    assert names.count("S") >= 6, names
    # The side view: lower half S-N-N-S, upper half N-S-S-N from bottom to top, on both walls.
    got = "".join(classify(img.getpixel((int(round(x)), int(round(y)))), pal)[0]
                  for x, y in run.values["side"])
    assert got == "SNNSNSSN" * 2, got


@pytest.mark.skipif(chromium_path() is None,
                    reason="chromium is not installed (Debian: apt-get install chromium); CI installs it")
def test_the_browser_check_catches_a_network_access(processed, tmp_path):
    """The harness is not vacuous: a page that tries to load something is caught."""
    pytest.importorskip("websocket", reason="needs websocket-client (pip install websocket-client)")
    out = tmp_path / "bar.html"
    preview(str(processed["bar"]), str(out))
    text = out.read_text().replace("<h1>", '<img src="http://127.0.0.1:9/x.png" alt=""><h1>', 1)
    bad = tmp_path / "bad.html"
    bad.write_text(text)
    run = _open(bad, {"ready": "window.gcodemag.ready"})
    assert run.values["ready"] is True
    assert any("127.0.0.1:9" in m for m in run.console_errors + run.requests)


def test_html_says_on_the_page_what_was_thinned(capsule_toolpath):
    from gcodemag.preview.html import report_html
    text, notes = report_html(capsule_toolpath, max_segments=20_000)
    assert notes and any("simplified" in n for n in notes)
    shown = text[text.index('<ul id="notes">'):text.index("</ul>", text.index('<ul id="notes">'))]
    for n in notes:
        assert n.split(" (")[0] in shown
    full, full_notes = report_html(capsule_toolpath)
    assert full_notes == [] and "every segment is shown" in full
    assert len(text) < len(full)


def _check_limit_lines(path, pmap) -> list[str]:
    """The [PASS]/[FAIL] lines that ``gcodemag check`` prints for the file (the oracle)."""
    from click.testing import CliRunner
    from gcodemag.cli import main
    r = CliRunner().invoke(main, ["check", str(path), "--pole-map", str(pmap)])
    assert r.exit_code in (0, 1), r.output
    return [ln.strip() for ln in r.output.splitlines() if ln.strip().startswith(("[PASS]", "[FAIL]"))]


@pytest.mark.parametrize("which", ["processed", "slicer file"])
def test_html_lists_the_limits_check_prints(processed, tmp_path, which):
    import html as html_mod
    src = processed["bar"] if which == "processed" else SAMPLES / "prusaslicer_bar.gcode"
    want = _check_limit_lines(src, BAR_MAP)
    assert any(w.startswith("[FAIL]") for w in want) == (which == "slicer file")
    out = tmp_path / "bar.html"
    preview(str(src), str(out), pole_map=str(BAR_MAP))
    text = out.read_text()
    table = text[text.index('<table id="limits">'):text.index("</table>", text.index('<table id="limits">'))]
    got = [html_mod.unescape(re.sub(r"<[^>]+>", " ", row)).split()
           for row in re.findall(r"<tr[^>]*>(.*?)</tr>", table)]
    assert [" ".join(g) for g in got] == [" ".join(w.split()) for w in want]
    verdict = "all limits pass" if which == "processed" else "LIMITS FAILED"
    assert verdict in text[text.index('id="verdict"'):]


def test_report_limits_use_the_profile_the_header_names_as_check_does(tmp_path):
    """A file processed for another profile: without --profile, preview (like check) simulates it
    with the profile its header names, so the report's limits are the ones check prints."""
    import html as html_mod
    from gcodemag.profiles import load_profile
    src = tmp_path / "bar_klipper.gcode"
    gcodemag.process(str(SAMPLES / "prusaslicer_bar.gcode"), str(BAR_MAP), profile="klipper", output=str(src))
    out = tmp_path / "k.html"
    res = preview(str(src), str(out), pole_map=str(BAR_MAP))
    assert res.toolpath.source == f"simulator (sync model: {load_profile('klipper').sync})"
    text = out.read_text()
    table = text[text.index('<table id="limits">'):text.index("</table>", text.index('<table id="limits">'))]
    got = [" ".join(html_mod.unescape(re.sub(r"<[^>]+>", " ", row)).split())
           for row in re.findall(r"<tr[^>]*>(.*?)</tr>", table)]
    assert got == [" ".join(w.split()) for w in _check_limit_lines(src, BAR_MAP)]
