"""Where the realised polarity comes from: the simulator (when present) and the coil commands."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

import gcodemag
from gcodemag.files.inputs import open_gcode_lines
from gcodemag.preview import load_toolpath, preview
from gcodemag.preview.data import collect
from gcodemag.preview.style import PALETTES, hex_to_rgb
from gcodemag.profiles import load_profile

from .conftest import BAR_MAP, SAMPLES



def _mismatch_mm(tp) -> float:
    e = tp.extrusions
    bad = (e["target"] >= 0) & (e["realised"] != e["target"])
    return float(tp.lengths_mm(e)[bad].sum())


def test_ideal_switching_from_coil_commands_realises_the_map(processed):
    from gcodemag.api import resolve_map
    from gcodemag.frame import part_offset
    prof = load_profile(None)
    pmap = resolve_map(str(BAR_MAP))
    with open_gcode_lines(str(processed["bar"])) as lines:
        off, _ = part_offset(lines, pmap, firmware=prof.firmware)
    with open_gcode_lines(str(processed["bar"])) as lines:
        tp = collect(lines, prof, pmap.translated(off), file=str(processed["bar"]))
    assert tp.source.startswith("coil commands")
    assert tp.fidelity_r == pytest.approx(1.0)
    assert _mismatch_mm(tp) == 0.0
    assert tp.toggles == 206  # what `gcodemag process` reported for this file


def test_simulator_and_ideal_agree_for_a_stop_sync_profile(processed, bar_toolpath):
    assert bar_toolpath.source.startswith("simulator")
    with open_gcode_lines(str(processed["bar"])) as lines:
        ideal = collect(lines, load_profile(None), bar_toolpath.pole_map, file="bar")
    a, b = bar_toolpath.extrusions, ideal.extrusions
    la, lb = bar_toolpath.lengths_mm(a), ideal.lengths_mm(b)
    for code in (0, 1, 2):
        assert la[a["realised"] == code].sum() == pytest.approx(lb[b["realised"] == code].sum(), rel=1e-6)
    assert bar_toolpath.coil_temp_c is not None and bar_toolpath.coil_temp_c.max() > 25.0


def test_late_switches_are_drawn_where_the_simulator_puts_them(tmp_path):
    """Klipper's output_pin minimum interval delays some switches: those beads are flagged, and the
    flagged length is the simulator's misplaced length."""
    from gcodemag.sim import simulate
    src = tmp_path / "bar_klipper.gcode"
    gcodemag.process(str(SAMPLES / "prusaslicer_bar.gcode"), str(BAR_MAP), profile="klipper", output=str(src))
    tp = load_toolpath(str(src), str(BAR_MAP), "klipper")
    with open_gcode_lines(str(src)) as lines:
        res = simulate(lines, load_profile("klipper"), gcodemag.load_pole_map(str(BAR_MAP)))
    assert res.summary["misplaced_mm"] > 1.0
    assert _mismatch_mm(tp) == pytest.approx(res.summary["misplaced_mm"], rel=1e-3)
    layer = int(np.bincount(tp.extrusions["layer"][(tp.extrusions["target"] >= 0)
                                                  & (tp.extrusions["realised"] != tp.extrusions["target"])]
                            ).argmax())
    out = tmp_path / "late.png"
    preview(str(src), str(out), layer=layer + 1, toolpath=tp)  # layers are numbered from 1
    img = np.asarray(Image.open(out).convert("RGB")).reshape(-1, 3).astype(int)
    yellow = np.array(hex_to_rgb(PALETTES["default"]["mismatch"]))
    assert np.count_nonzero(np.abs(img - yellow).sum(axis=1) < 30) > 300


def test_spiral_vase_is_binned_into_layers():
    tp = load_toolpath(str(SAMPLES / "prusaslicer_capsule_vase.gcode"))
    assert 90 <= len(tp.layers_z_mm) <= 100  # 19 mm of 0.2 mm layers, not one layer per move
    assert np.allclose(tp.layer_height_mm[1:-1], 0.2, atol=0.01)
    e = tp.extrusions
    assert 0.3 < float(np.median(e["width_mm"][e["layer"] > 5])) < 0.6
    assert any("spiral" in n for n in tp.notes)


def test_arcs_are_drawn_along_the_circle(tmp_path):
    """G2/G3 moves are sampled along their arc (the simulator's records are chords only)."""
    src = tmp_path / "arcs.gcode"
    src.write_text("G21\nG90\nM83\nM5\nG1 Z0.2 F600\nG1 X110 Y100 F3000\nM3 S255\n"
                   "G2 X90 Y100 I-10 J0 E1.5 F1200\nM4 S255\nG2 X110 Y100 I10 J0 E1.5\nM5\n"
                   "G1 Z0.4\nM3 S255\nG3 X110 Y100 I-10 J0 E3.0\nM5\n")
    tp = load_toolpath(str(src))
    e = tp.extrusions
    r = np.hypot(e["x1"] - 100, e["y1"] - 100)
    assert len(e) > 40 and np.allclose(r, 10.0, atol=1e-6)
    lower = e[e["layer"] == 0]
    # The first half circle (y <= 100, clockwise from +x) is N, the second S.
    assert set(lower["realised"][lower["y1"] < 99.9].tolist()) == {1}
    assert set(lower["realised"][lower["y1"] > 100.1].tolist()) == {2}
    out = tmp_path / "arcs.png"
    res = preview(str(src), str(out), layer=1)
    img = Image.open(out).convert("RGB")
    pal = PALETTES["default"]
    for ang, pol in ((-np.pi / 2, "N"), (np.pi / 2, "S")):
        x, y = res.panels[0].to_px(100 + 10 * np.cos(ang), 100 + 10 * np.sin(ang))
        assert np.abs(np.array(img.getpixel((int(round(x)), int(round(y))))) -
                      np.array(hex_to_rgb(pal[pol]))).sum() < 40
