"""Layer numbering, ``--layers auto`` at the domain changes, the side view's section, the scale bar."""

from __future__ import annotations

import numpy as np
import pytest
from click.testing import CliRunner
from PIL import Image

import gcodemag
from gcodemag.errors import InputError
from gcodemag.preview import preview
from gcodemag.preview.style import PALETTES

from .conftest import BAR_MAP, CAPSULE_MAP, SAMPLES
from .test_pictures import classify

# The bar (x 90..110, y 97.5..102.5) as a checkerboard whose cells meet at the part's centre line
# y = 100: below it N|S along X, above it S|N. A section through the centre sits on a boundary.
CHECKER_TOML = """version = 1
frame = "bed"
default = "off"

[[region]]
name = "front"
box = { min = [85, 90, 0], max = [115, 100, 5] }
stripes = { axis = "x", from = 85.0, to = 115.0, pattern = "NS" }

[[region]]
name = "back"
box = { min = [85, 100, 0], max = [115, 110, 5] }
stripes = { axis = "x", from = 85.0, to = 115.0, pattern = "SN" }
"""


def _layer_targets(tp) -> list[frozenset]:
    """Per layer, the targets the simulator gave the part's beads (an oracle apart from the map's
    section geometry that ``--layers auto`` uses)."""
    layer, part, target = tp.ext("layer"), tp.ext("part"), tp.ext("target")
    return [frozenset(target[(layer == k) & part].tolist()) for k in range(len(tp.layers_z_mm))]


def test_auto_adds_the_layers_where_the_capsules_stripes_change(processed, tmp_path, capsule_toolpath):
    sets = _layer_targets(capsule_toolpath)
    n = len(sets)
    changes = {k + 1 for k in range(1, n) if sets[k] != sets[k - 1]}
    # S-N-N-S below, N-S-S-N above: polarity changes at 5 stripe faces (not N|N or S|S)
    assert len(changes) == 5, changes
    out = tmp_path / "auto.png"
    res = preview(str(processed["capsule"]), str(out), pole_map=str(CAPSULE_MAP), layers="auto",
                  toolpath=capsule_toolpath)
    even = {1 + round(i * (n - 1) / 8) for i in range(9)}
    assert res.layers == sorted(even | changes)
    for k, panel in zip(res.layers, res.panels):
        assert panel.title == f"layer {k} of {n}, Z {capsule_toolpath.layers_z_mm[k - 1]:.2f} mm"
    # each change layer is the first of its stripe: the layer map shows the new polarity
    img = Image.open(out).convert("RGB")
    for k, panel in zip(res.layers, res.panels):
        if k not in changes:
            continue
        (want,) = sets[k - 1]
        names = [classify(img.getpixel(tuple(int(round(v)) for v in panel.to_px(
            100 + 6.25 * np.cos(a), 100 + 6.25 * np.sin(a)))), PALETTES["default"])
            for a in np.linspace(0, 2 * np.pi, 24, endpoint=False)]
        assert names.count("off N S".split()[want]) >= 18, (k, want, names)


def test_auto_without_domain_changes_is_evenly_spaced(processed, bar_toolpath, tmp_path):
    res = preview(str(processed["bar"]), str(tmp_path / "a.png"), pole_map=str(BAR_MAP), layers="auto",
                  toolpath=bar_toolpath)
    assert res.layers == sorted({1 + round(i * 9 / 8) for i in range(9)})


@pytest.fixture(scope="module")
def checker(tmp_path_factory):
    d = tmp_path_factory.mktemp("checker")
    pmap = d / "checker.toml"
    pmap.write_text(CHECKER_TOML)
    out = d / "bar-checker.mag.gcode"
    gcodemag.process(str(SAMPLES / "prusaslicer_bar.gcode"), str(pmap), output=str(out))
    from gcodemag.preview import load_toolpath
    return out, pmap, load_toolpath(str(out), str(pmap))


def _side_votes(img, panel, tp, x_ranges) -> list[dict[str, int]]:
    """Colour votes in the side view at each layer's mid-height, for each X range."""
    votes = []
    for xa, xb in x_ranges:
        counts: dict[str, int] = {}
        for z, h in zip(tp.layers_z_mm[1:], tp.layer_height_mm[1:]):
            for x in np.linspace(xa, xb, 25):
                cx, cy = panel.to_px(float(x), float(z - h / 2))
                name = classify(img.getpixel((int(round(cx)), int(round(cy)))), PALETTES["default"])
                counts[name] = counts.get(name, 0) + 1
        votes.append(counts)
    return votes


def test_default_section_moves_off_a_checkerboard_boundary_and_says_so(checker, tmp_path):
    src, pmap, tp = checker
    out = tmp_path / "side.png"
    res = preview(str(src), str(out), pole_map=str(pmap), side_axis="x", toolpath=tp)
    (note,) = [n for n in res.notes if "domain boundary" in n]
    assert "Y = 100.00 mm" in note and "moved by" in note and "--section y=100" in note
    panel = res.panels[0]
    assert "off the centre" in panel.title
    at = float(panel.title.split("Y = ")[1].split(" mm")[0])
    # moved about one bead width (0.45 mm), to either side
    assert 0.3 < abs(at - 100.0) < 1.5, panel.title
    left, right = ("S", "N") if at > 100 else ("N", "S")
    img = Image.open(out).convert("RGB")
    for votes, want in zip(_side_votes(img, panel, tp, [(91.0, 98.5), (101.5, 109.0)]), (left, right)):
        total = sum(votes.values())
        assert votes.get(want, 0) / total > 0.6, (want, votes)
        assert votes.get({"N": "S", "S": "N"}[want], 0) / total < 0.03, (want, votes)


def test_section_on_the_boundary_is_speckled_and_says_so(checker, tmp_path):
    """What the default avoids (and why): cut through the centre, both cells' beads are in the slab."""
    src, pmap, tp = checker
    out = tmp_path / "centre.png"
    res = preview(str(src), str(out), pole_map=str(pmap), section="y=100", toolpath=tp)
    assert res.view == "side-view" and "Y = 100.00 mm" in res.panels[0].title
    assert any("lies on a domain boundary" in n for n in res.notes)
    img = Image.open(out).convert("RGB")
    mixed = _side_votes(img, res.panels[0], tp, [(91.0, 98.5)])[0]
    assert mixed.get("N", 0) > 0.1 * sum(mixed.values()) and mixed.get("S", 0) > 0.1 * sum(mixed.values())


def test_section_in_the_part_frame_is_the_bed_position_plus_the_offset(processed, capsule_toolpath,
                                                                       tmp_path):
    # the capsule's part-frame map is placed at (100, 100): part x = 1.5 is bed x = 101.5
    a = preview(str(processed["capsule"]), str(tmp_path / "a.png"), section="part:x=1.5",
                toolpath=capsule_toolpath)
    b = preview(str(processed["capsule"]), str(tmp_path / "b.png"), section="x=101.5",
                toolpath=capsule_toolpath)
    assert a.panels[0].title == b.panels[0].title and "X = 101.50 mm" in a.panels[0].title
    assert (tmp_path / "a.png").read_bytes() == (tmp_path / "b.png").read_bytes()
    assert a.panels[0].xlim_mm[0] < 95 < 105 < a.panels[0].xlim_mm[1]   # the picture runs along Y


@pytest.mark.parametrize("kwargs, message", [
    ({"section": "z=3"}, "AXIS=MM"),
    ({"section": "y=100", "side_axis": "y"}, "runs along X"),
    ({"section": "part:y=0", "out": "x.png"}, "part frame"),
    ({"section": "y=100", "out": "x.glb"}, "a .glb has none"),
])
def test_section_errors(processed, bar_toolpath, tmp_path, kwargs, message):
    from gcodemag.preview.data import Toolpath
    tp = bar_toolpath
    if "part:" in kwargs["section"]:
        tp = Toolpath(**{**{f: getattr(tp, f) for f in ("file", "seg", "layers_z_mm", "layer_height_mm",
                                                         "filament_diameter_mm", "pole_map", "source")},
                         "placement": None})
    out = str(tmp_path / kwargs.pop("out", "x.png"))
    with pytest.raises(InputError, match=message):
        preview(str(processed["bar"]), out, toolpath=tp, **kwargs)


def test_cli_section_and_one_based_layers(processed, tmp_path):
    from gcodemag.cli.group import MainGroup
    from gcodemag.cli.preview import preview_command
    cli = MainGroup(name="gcodemag", commands=[preview_command])
    r = CliRunner().invoke(cli, ["preview", str(processed["bar"]), "--pole-map", str(BAR_MAP), "-o",
                                 str(tmp_path / "s.png"), "--section", "y=99"])
    assert r.exit_code == 0, r.output
    assert "side view" in r.output
    r = CliRunner().invoke(cli, ["preview", str(processed["bar"]), "-o", str(tmp_path / "g.png"),
                                 "--layers", "1,-1"])
    assert r.exit_code == 0, r.output
    assert "layers 1 (Z 0.20), 10 (Z 2.00) of 10" in r.output
    assert "from 1" in preview_command.get_help(__import__("click").Context(preview_command))


# ---- the scale bar ---------------------------------------------------------------------------------

def _strip_gcode(path, w_mm: float, h_mm: float) -> None:
    """A real file: 4 layers of one rectangular loop, ``w_mm`` x ``h_mm``, at (100, 100)."""
    e_per_mm = 0.45 * 0.2 / (np.pi * 1.75 ** 2 / 4)
    x0, y0, x1, y1 = 100 - w_mm / 2, 100 - h_mm / 2, 100 + w_mm / 2, 100 + h_mm / 2
    lines = ["G21", "G90", "M83", "G28"]
    for k in range(1, 5):
        lines += [f"G1 Z{0.2 * k:.1f} F600", f"G1 X{x0:.3f} Y{y0:.3f} F6000"]
        for (xa, ya), (xb, yb) in zip([(x0, y0), (x1, y0), (x1, y1), (x0, y1)],
                                      [(x1, y0), (x1, y1), (x0, y1), (x0, y0)]):
            length = float(np.hypot(xb - xa, yb - ya))
            lines.append(f"G1 X{xb:.3f} Y{yb:.3f} E{e_per_mm * length:.5f} F1800")
    path.write_text("\n".join(lines) + "\n")


@pytest.mark.parametrize("w_mm, h_mm", [(40.0, 0.6), (0.6, 60.0), (3.0, 3.0)])
def test_scale_bar_label_sits_inside_the_frame_clear_of_the_bar(tmp_path, w_mm, h_mm):
    """Measured with matplotlib's renderer: the label's box is inside the axes' frame, a few pixels
    from every spine, and does not touch the bar; for a flat, a tall and a tiny part, one panel and a
    grid."""
    from gcodemag.preview import load_toolpath
    from gcodemag.preview import render
    src = tmp_path / "strip.gcode"
    _strip_gcode(src, w_mm, h_mm)
    tp = load_toolpath(str(src))
    for layers in ([1], [0, 1, 2, 3]):
        fig, panels = render.layer_map(tp, layers)
        renderer = fig.canvas.get_renderer()
        assert len(fig.axes) == len(layers)
        for ax in fig.axes:
            frame = ax.get_window_extent(renderer)
            spine_px = max(s.get_linewidth() for s in ax.spines.values()) * fig.dpi / 72
            (label,) = [t for t in ax.texts if t.get_gid() == "scale-bar-label"]
            (bar,) = [ln for ln in ax.lines if ln.get_gid() == "scale-bar"]
            box = label.get_window_extent(renderer)
            clear = spine_px + 2.0
            assert box.x0 >= frame.x0 + clear and box.x1 <= frame.x1 - clear, (box, frame)
            assert box.y0 >= frame.y0 + clear and box.y1 <= frame.y1 - clear, (box, frame)
            bar_box = bar.get_window_extent(renderer)
            assert bar_box.y0 >= frame.y0 + clear and bar_box.x0 >= frame.x0 + clear
            half_lw_px = bar.get_linewidth() * fig.dpi / 72 / 2
            assert box.y0 > bar_box.y0 + (bar_box.y1 - bar_box.y0) / 2 + half_lw_px, (box, bar_box)
            assert label.get_text() == f"{render._scale_bar_mm(ax.get_xlim()[1] - ax.get_xlim()[0]):g} mm"
        render.save_figure(fig, str(tmp_path / "x.png"))


def test_report_side_view_is_moved_off_the_boundary_too(checker, tmp_path):
    pytest.importorskip("websocket", reason="needs websocket-client (pip install websocket-client)")
    from .cdp import chromium_path
    from .test_glb_html import _open
    if chromium_path() is None:
        pytest.skip("chromium is not installed (Debian: apt-get install chromium); CI installs it")
    src, pmap, tp = checker
    out = tmp_path / "c.html"
    res = preview(str(src), str(out), pole_map=str(pmap), toolpath=tp)
    (note,) = [n for n in res.notes if "domain boundary" in n]
    run = _open(out, {"side": "document.getElementById('sideinfo').textContent",
                      "notes": "document.getElementById('notes').innerText"})
    assert run.console_errors == []
    at = note.split("to Y = ")[1].split(" mm")[0]
    assert f"section at Y = {at} mm" in run.values["side"] and "off the centre" in run.values["side"]
    assert "moved by" in run.values["notes"]
