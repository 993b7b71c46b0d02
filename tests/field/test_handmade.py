"""Hand-written G-code whose moments are known by hand: symmetry, the direction models, no E."""

from __future__ import annotations

import math

import numpy as np
import pytest

import gcodemag

from .conftest import BAR_MAP, gcodemag_cli, serpentine_block

AREA_MM2 = math.pi * 1.75 ** 2 / 4


def test_symmetric_snns_bar_has_no_net_moment_and_sum_is_m0_v(tmp_path):
    raw = tmp_path / "block.gcode"
    e_total = serpentine_block(raw)
    out = tmp_path / "block.mag.gcode"
    gcodemag_cli("process", str(raw), "--pole-map", str(BAR_MAP), "-o", str(out))
    m0 = 100.0  # kA/m
    for model in ("coil-axis", "travel", "axis=[0,1,0]"):
        r = gcodemag.field(str(out), str(BAR_MAP), model=model, m0_ka_m=m0, plane="none", lines=[])
        v_mm3 = e_total * AREA_MM2
        assert r.mass.volume_mm3 == pytest.approx(v_mm3, rel=1e-9)
        assert r.sum_abs_a_m2 == pytest.approx(m0 * 1e3 * v_mm3 * 1e-9, rel=1e-9)
        assert np.linalg.norm(r.moment_a_m2) < 1e-12 * r.sum_abs_a_m2, (model, r.moment_a_m2)
        # each stripe holds a quarter of the material, with the map's sign along the model's axis
        stripes = {k: v for k, v in r.by_domain.items() if k.startswith("bar ")}
        assert len(stripes) == 4
        for name, v in stripes.items():
            assert v["sum_abs_a_m2"] == pytest.approx(r.sum_abs_a_m2 / 4, rel=1e-6)


TWO_LINES = """; two parallel lines, both N, laid in opposite directions
; filament_diameter = 1.75
G21
G90
M82
G92 E0
G0 X90 Y100 Z0.2 F3000
M3 S255
G1 X100 Y100 E0.40000 F1200
G0 X100 Y100.45
G1 X90 Y100.45 E0.80000
M5
"""


def test_travel_model_cancels_antiparallel_lines_coil_axis_adds_them(tmp_path):
    # MAGNETICS.md's calibration print: two parallel lines, same polarity, opposite travel
    path = tmp_path / "two_lines.gcode"
    path.write_text(TWO_LINES)
    m_line = 100e3 * 0.4 * AREA_MM2 * 1e-9          # M0 V of one line, A m2
    coil = gcodemag.field(str(path), m0_ka_m=100.0, plane="none", lines=[])
    np.testing.assert_allclose(coil.moment_a_m2, [0, 0, 2 * m_line], rtol=1e-9, atol=1e-15)
    travel = gcodemag.field(str(path), m0_ka_m=100.0, model="travel", plane="none", lines=[])
    assert np.linalg.norm(travel.moment_a_m2) < 1e-12 * m_line
    assert travel.sum_abs_a_m2 == pytest.approx(2 * m_line, rel=1e-9)
    fixed = gcodemag.field(str(path), m0_ka_m=100.0, model="axis=-x", plane="none", lines=[])
    np.testing.assert_allclose(fixed.moment_a_m2, [-2 * m_line, 0, 0], rtol=1e-9, atol=1e-15)
    # tilted towards the travel, the in-plane parts of the two lines cancel, the vertical ones add
    tilted = gcodemag.field(str(path), m0_ka_m=100.0, tilt_deg=10.0, plane="none", lines=[])
    np.testing.assert_allclose(tilted.moment_a_m2, [0, 0, 2 * m_line * math.cos(math.radians(10))],
                               rtol=1e-9, atol=1e-15)
    one = tmp_path / "one_line.gcode"
    one.write_text(TWO_LINES.split("G0 X100 Y100.45")[0] + "M5\n")       # the first line only (+x)
    lone = gcodemag.field(str(one), m0_ka_m=100.0, tilt_deg=10.0, plane="none", lines=[])
    a = math.radians(10)
    np.testing.assert_allclose(lone.moment_a_m2, [m_line * math.sin(a), 0, m_line * math.cos(a)],
                               rtol=1e-9, atol=1e-15)
    with pytest.raises(gcodemag.InputError, match="coil-axis model only"):
        gcodemag.field(str(path), model="travel", tilt_deg=5.0)
    # mass: the density times E x filament area
    assert coil.mass.volume_mm3 == pytest.approx(0.8 * AREA_MM2)


def test_a_file_without_e_lays_beads_where_the_coil_is_on(tmp_path):
    # pneumatic DIW: no E axis; volume = length x bead width x layer height
    path = tmp_path / "diw.gcode"
    path.write_text("G21\nG90\nG0 X0 Y0 Z0.25 F3000\nM4 S255\nG1 X12 Y0 F600\nM5\nG0 X0 Y5\n")
    prof = tmp_path / "diw.toml"
    prof.write_text('[profile]\nname = "diw"\nextends = "sandraw-s180"\n'
                    '[material]\nbead_width_mm = 0.5\nmagnetisation_ka_m = 80\n')
    r = gcodemag.field(str(path), profile=str(prof), plane="none", lines=[])
    assert r.mass.volume_mm3 == pytest.approx(12 * 0.5 * 0.25)
    np.testing.assert_allclose(r.moment_a_m2, [0, 0, -80e3 * 1.5e-9], rtol=1e-9)
    assert any("no E" in n for n in r.notes)
