"""Layer map, side view and SVG: pixel tests on the processed samples."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pytest
from PIL import Image

from gcodemag.preview import preview
from gcodemag.preview.style import PALETTES, hex_to_rgb

from .conftest import BAR_MAP, CAPSULE_MAP

# The bar on the bed: x 90..110, y 97.5..102.5; S|N|N|S along X.
BAR_X0, BAR_X1, BAR_YC = 90.0, 110.0, 100.0


def classify(rgb, pal: dict) -> str:
    """Nearest of the palette's N / S / off colours, or 'bg' for white-ish and anything far off."""
    refs = {k: np.array(hex_to_rgb(pal[k]), dtype=float) for k in ("N", "S", "off")}
    refs["bg"] = np.array([255.0, 255.0, 255.0])
    c = np.asarray(rgb[:3], dtype=float)
    name, dist = min(((k, float(np.linalg.norm(c - v))) for k, v in refs.items()), key=lambda kv: kv[1])
    return name if dist < 60 else "other"


def quarter_votes(img: Image.Image, to_px, pal: dict, y_mm: float = BAR_YC) -> list[dict[str, int]]:
    """Colour votes along the bar's centre line in each quarter (away from the quarter edges)."""
    votes = []
    q = (BAR_X1 - BAR_X0) / 4
    for k in range(4):
        counts: dict[str, int] = {}
        for x in np.linspace(BAR_X0 + k * q + 0.6, BAR_X0 + (k + 1) * q - 0.6, 41):
            for dy in (-0.8, -0.4, 0.0, 0.4, 0.8):
                cx, cy = to_px(float(x), y_mm + dy)
                name = classify(img.getpixel((int(round(cx)), int(round(cy)))), pal)
                counts[name] = counts.get(name, 0) + 1
        votes.append(counts)
    return votes


def assert_snns(votes: list[dict[str, int]], pal_name: str = "default") -> None:
    for k, expect, other in ((0, "S", "N"), (1, "N", "S"), (2, "N", "S"), (3, "S", "N")):
        v = votes[k]
        total = sum(v.values())
        assert v.get(expect, 0) / total > 0.6, (pal_name, k, v)
        assert v.get(other, 0) / total < 0.03, (pal_name, k, v)


@pytest.mark.parametrize("palette", ["default", "colorblind"])
@pytest.mark.parametrize("layer", [1, 6, -1])
def test_bar_layer_map_outer_quarters_s_middle_n(processed, tmp_path, palette, layer):
    out = tmp_path / "bar.png"
    res = preview(str(processed["bar"]), str(out), pole_map=str(BAR_MAP), layer=layer, palette=palette)
    assert res.view == "layer-map" and len(res.panels) == 1
    img = Image.open(out).convert("RGB")
    assert_snns(quarter_votes(img, res.panels[0].to_px, PALETTES[palette]), palette)


def test_layer_map_without_pole_map_and_with_travel(processed, tmp_path):
    out = tmp_path / "bar.png"
    res = preview(str(processed["bar"]), str(out), layer=3, travel=True)
    img = Image.open(out).convert("RGB")
    assert_snns(quarter_votes(img, res.panels[0].to_px, PALETTES["default"]))
    assert res.toolpath.fidelity_r is None


def test_bead_width_from_e(bar_toolpath):
    # PrusaSlicer's bar: 0.45 mm perimeters / solid infill at 0.2 mm layers (E per mm from the file).
    e = bar_toolpath.extrusions
    inner = e[(e["layer"] > 0) & e["part"]]
    assert bar_toolpath.filament_diameter_mm == pytest.approx(1.75)
    assert 0.35 < float(np.median(inner["width_mm"])) < 0.55
    assert np.allclose(bar_toolpath.layer_height_mm[1:], 0.2)


def test_grid_of_layers_has_one_panel_each(processed, tmp_path):
    out = tmp_path / "grid.png"
    res = preview(str(processed["bar"]), str(out), pole_map=str(BAR_MAP), layers="1,5,10")
    assert res.layers == [1, 5, 10] and len(res.panels) == 3
    assert [p.title for p in res.panels] == ["layer 1 of 10, Z 0.20 mm", "layer 5 of 10, Z 1.00 mm",
                                             "layer 10 of 10, Z 2.00 mm"]
    img = Image.open(out).convert("RGB")
    for panel in res.panels:
        assert_snns(quarter_votes(img, panel.to_px, PALETTES["default"]))
    for i, a in enumerate(res.panels):  # a grid: no panel drawn over another
        for b in res.panels[i + 1:]:
            apart_x = a.bbox_px[2] <= b.bbox_px[0] or b.bbox_px[2] <= a.bbox_px[0]
            apart_y = a.bbox_px[3] <= b.bbox_px[1] or b.bbox_px[3] <= a.bbox_px[1]
            assert apart_x or apart_y


def test_capsule_side_view_shows_the_stripes(processed, tmp_path):
    """Lower half S-N-N-S, upper half N-S-S-N from bottom to top, on both walls of the section."""
    out = tmp_path / "side.png"
    res = preview(str(processed["capsule"]), str(out), pole_map=str(CAPSULE_MAP), side_axis="x")
    assert res.view == "side-view"
    img = Image.open(out).convert("RGB")
    pal = PALETTES["default"]
    stripe = 19.0 / 8
    expect = "SNNSNSSN"
    panel = res.panels[0]
    for wall_x in (93.75, 106.25):  # the tube wall, R 7.5 / r 5 around x = 100
        for k, pol in enumerate(expect):
            names = []
            for z in np.linspace(k * stripe + 0.45, (k + 1) * stripe - 0.45, 6):
                cx, cy = panel.to_px(wall_x, float(z))
                names.append(classify(img.getpixel((int(round(cx)), int(round(cy)))), pal))
            assert names.count(pol) >= 5, (wall_x, k, pol, names)


def test_capsule_layer_map_upper_first_stripe_is_n(processed, tmp_path):
    out = tmp_path / "caps.png"
    res = preview(str(processed["capsule"]), str(out), pole_map=str(CAPSULE_MAP), z_mm=10.6)
    img = Image.open(out).convert("RGB")
    panel = res.panels[0]
    assert panel.z_mm == pytest.approx(10.6)
    names = [classify(img.getpixel(tuple(int(round(v)) for v in panel.to_px(100 + 6.25 * np.cos(a),
                                                                             100 + 6.25 * np.sin(a)))),
                      PALETTES["default"]) for a in np.linspace(0, 2 * np.pi, 24, endpoint=False)]
    assert names.count("N") >= 20, names


def test_svg_is_xml_with_the_polarity_colours(processed, tmp_path):
    out = tmp_path / "bar.svg"
    res = preview(str(processed["bar"]), str(out), pole_map=str(BAR_MAP), layer=2)
    assert res.format == "svg"
    text = out.read_text()
    ET.fromstring(text)
    for key in ("N", "S"):
        assert PALETTES["default"][key] in text


def test_unprocessed_file_is_split_at_the_map_and_shows_its_target(tmp_path):
    """Without coil commands there is nothing realised: the beads show the map's target, split at
    its boundaries (what process would program), and nothing is flagged."""
    from gcodemag.preview import load_toolpath
    from .conftest import SAMPLES
    src = str(SAMPLES / "prusaslicer_bar.gcode")
    tp = load_toolpath(src, str(BAR_MAP))
    e = tp.extrusions
    part = e[e["part"]]
    length = tp.lengths_mm(part)
    n_len = float(length[part["target"] == 1].sum())
    s_len = float(length[part["target"] == 2].sum())
    assert n_len == pytest.approx(s_len, rel=0.05)
    assert np.all(part["realised"] == part["target"]) and tp.fidelity_r is None
    assert "target" in tp.source
    out = tmp_path / "raw.png"
    res = preview(src, str(out), pole_map=str(BAR_MAP), layer=5, toolpath=tp)
    img = np.asarray(Image.open(out).convert("RGB")).reshape(-1, 3).astype(int)
    yellow = np.array(hex_to_rgb(PALETTES["default"]["mismatch"]))
    red = np.array(hex_to_rgb(PALETTES["default"]["N"]))
    assert np.count_nonzero(np.abs(img - yellow).sum(axis=1) < 30) == 0  # no highlight
    assert np.count_nonzero(np.abs(img - red).sum(axis=1) < 30) > 500     # the N domains drawn
    assert res.panels
