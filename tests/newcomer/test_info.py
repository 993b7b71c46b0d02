"""`gcodemag info`: what a real slicer file holds, against facts read off the files independently."""

from __future__ import annotations

import json
import re

import pytest
from click.testing import CliRunner

from gcodemag.cli import main
from gcodemag.info import info, scan
from tests.conftest import CORPUS, SAMPLES

SLICERS = [
    (SAMPLES / "prusaslicer_bar.gcode", "PrusaSlicer", "2.5.0", "marlin2"),
    (SAMPLES / "cura_capsule.gcode", "Cura", "4.13.0", "Marlin"),
    (SAMPLES / "slic3r_bar.gcode", "Slic3r", "1.3.0", "reprap"),
    (CORPUS / "orcaslicer2.3.0b2_arcs_thumbnails.gcode", "OrcaSlicer", "2.3.0-beta2", "klipper"),
    (CORPUS / "bambustudio1.10_k1max_arcs.gcode", "BambuStudio", "01.10.02.76", "klipper"),
    (CORPUS / "ideamaker5.1.4.gcode", "ideaMaker", "5.1.4.8480", None),
    (CORPUS / "fullcontrol_ripple_vase.gcode", "FullControl", None, None),
    (CORPUS / "cura5.9.1.gcode", "Cura", "5.9.1", "Marlin"),
]


@pytest.mark.parametrize("path,slicer,version,flavour", SLICERS, ids=lambda v: getattr(v, "name", None))
def test_slicer_version_and_flavour(path, slicer, version, flavour):
    with open(path, encoding="utf-8", errors="replace", newline="") as f:
        fi = scan(f, file=str(path))
    assert (fi.slicer, fi.slicer_version, fi.flavour) == (slicer, version, flavour)


def _modes(name):
    with open(SAMPLES / name, encoding="utf-8", newline="") as f:
        return scan(f, file=name)


def test_modes_read_off_the_files():
    assert _modes("prusaslicer_capsule_relE.gcode").e_mode == "relative"
    assert _modes("prusaslicer_bar.gcode").e_mode == "absolute"
    assert _modes("prusaslicer_bar_fwretract.gcode").firmware_retractions > 0
    assert _modes("prusaslicer_bar.gcode").firmware_retractions == 0
    vase = _modes("prusaslicer_capsule_vase.gcode")
    assert vase.vase_mode and vase.spiral_top_mm == pytest.approx(19.0)
    assert not _modes("prusaslicer_capsule.gcode").vase_mode
    with open(CORPUS / "orcaslicer2.3.0b2_arcs_thumbnails.gcode", encoding="utf-8", newline="") as f:
        orca = scan(f)
    text = (CORPUS / "orcaslicer2.3.0b2_arcs_thumbnails.gcode").read_text(encoding="utf-8")
    assert orca.arcs == len(re.findall(r"^G[23] ", text, re.M))


def _oracle_box(path):
    """The object's box by a separate reading: absolute-E PrusaSlicer lines, ;TYPE: features, E up."""
    feature, e, x, y, z = None, 0.0, 0.0, 0.0, 0.0
    lo, hi = [1e9] * 3, [-1e9] * 3
    layers = set()
    for raw in path.read_text(encoding="utf-8").splitlines():
        if raw.startswith(";TYPE:"):
            feature = raw[6:]
        code = raw.split(";")[0].split()
        if not code or code[0] not in ("G0", "G1"):
            continue
        w = {t[0]: float(t[1:]) for t in code[1:]}
        nx, ny, nz, ne = w.get("X", x), w.get("Y", y), w.get("Z", z), w.get("E", e)
        if ne > e and (nx, ny) != (x, y) and feature not in (None, "Custom", "Skirt/Brim"):
            for k, (a, b) in enumerate(((x, nx), (y, ny), (z, nz))):
                lo[k], hi[k] = min(lo[k], a, b), max(hi[k], a, b)
            layers.add(round(nz, 4))
        x, y, z, e = nx, ny, nz, ne
    return lo, hi, sorted(layers)


@pytest.mark.parametrize("name", ["prusaslicer_bar.gcode", "prusaslicer_capsule.gcode"])
def test_object_box_and_layers_agree_with_an_independent_reading(name):
    lo, hi, layers = _oracle_box(SAMPLES / name)
    fi = _modes(name)
    assert fi.part_min_mm == pytest.approx(lo, abs=1e-9) and fi.part_max_mm == pytest.approx(hi, abs=1e-9)
    assert fi.layer_z_mm == pytest.approx(layers)
    assert fi.part_centre_mm == pytest.approx(((lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2))


def test_part_centre_is_where_process_puts_a_centred_map(tmp_path):
    """The offset info announces is the one process prints for a map whose extent is centred on 0,0."""
    m = tmp_path / "m.toml"
    m.write_text('version = 1\nframe = "part"\ndefault = "off"\nextent = { min = [-5, -5, 0], max = [5, 5, 19] }\n'
                 '[[region]]\nname = "all"\neverywhere = true\npolarity = "N"\n')
    for name in ("prusaslicer_capsule.gcode", "cura_bar.gcode"):
        r = CliRunner().invoke(main, ["process", str(SAMPLES / name), "--pole-map", str(m),
                                      "-o", str(tmp_path / "o.gcode")])
        assert r.exit_code == 0, r.output
        ox, oy = map(float, re.search(r"offset X([-+\d.]+) Y([-+\d.]+)", r.output).groups())
        cx, cy = _modes(name).part_centre_mm
        assert (round(cx, 6), round(cy, 6)) == (ox, oy)


def test_extrusion_per_feature_sums_to_the_file(tmp_path):
    fi = _modes("prusaslicer_bar.gcode")
    lo, hi, _ = _oracle_box(SAMPLES / "prusaslicer_bar.gcode")
    assert set(fi.extrusion_e_mm) >= {"Perimeter", "External perimeter", "Solid infill", "Skirt/Brim"}
    # absolute E: what is extruded in all is the final E less the retractions; compare to the check
    import gcodemag
    total = gcodemag.check(str(SAMPLES / "prusaslicer_bar.gcode")).summary["extruded_e_mm"]
    assert sum(fi.extrusion_e_mm.values()) == pytest.approx(total, rel=1e-9)


def _write(tmp_path, text, name="f.gcode"):
    p = tmp_path / name
    p.write_text(text)
    return str(p)


@pytest.mark.parametrize("label", [
    ("M486 S0\n", "M486 S1\n", "object 0", "object 1"),
    ("EXCLUDE_OBJECT_START NAME=a\n", "EXCLUDE_OBJECT_START NAME=b\n", "a", "b"),
    ("; printing object a id:0 copy 0\n", "; printing object b id:1 copy 0\n", "a id:0 copy 0", "b id:1 copy 0"),
    (";MESH:a.stl\n", ";MESH:b.stl\n", "a.stl", "b.stl"),
], ids=["M486", "klipper", "prusaslicer", "cura"])
def test_objects_get_their_own_boxes_and_a_warning(tmp_path, label):
    a, b, na, nb = label
    text = ("G21\nG90\nM83\n;TYPE:Skirt/Brim\nG1 Z0.2 F600\nG1 X0 Y0\nG1 X200 Y0 E5\n;TYPE:Perimeter\n"
            f"{a}G1 X10 Y10\nG1 X20 Y10 E1\nG1 X20 Y15 E1\n{b}G1 X50 Y50\nG1 X60 Y52 E1\n")
    fi = info(_write(tmp_path, text), estimate=False)
    assert [(o.name, o.min_mm[:2], o.max_mm[:2]) for o in fi.objects] == [
        (na, (10, 10), (20, 15)), (nb, (50, 50), (60, 52))]
    assert fi.part_min_mm[:2] == (10, 10) and fi.part_max_mm[:2] == (60, 52)  # the skirt left out
    assert any("2 objects" in w for w in fi.warnings)


def test_a_file_without_e_says_so(tmp_path):
    fi = info(_write(tmp_path, "G21\nG90\nG1 X10 Y10 F600\nG1 X20 Y10\n"), estimate=False)
    assert fi.part_min_mm is None and any("no E axis" in w for w in fi.warnings)


def test_cli_text_and_json(tmp_path):
    path = str(SAMPLES / "prusaslicer_bar.gcode")
    r = CliRunner().invoke(main, ["info", path])
    assert r.exit_code == 0, r.output
    # home_time_s = 15 for a full G28; the closing "G28 X0" homes one axis of three: 5 s
    for want in ("PrusaSlicer 2.5.0", "layers      10, Z 0.200 .. 2.000 mm", "Skirt/Brim", "part frame",
                 "of which 20 s for 2 G28"):
        assert want in r.output, (want, r.output)
    r = CliRunner().invoke(main, ["info", path, "--json", "--no-time"])
    d = json.loads(r.output)
    assert d["layers"] == 10 and d["slicer"] == "PrusaSlicer" and d["time_s"] is None
    assert d["part_centre_mm"] == [100.0, 100.0]


@pytest.mark.parametrize("args,msg", [
    (["info", "missing.gcode"], "missing.gcode"),
    (["info", str(SAMPLES / "bar-snns.toml")], None),
])
def test_cli_bad_input_is_one_line_and_exit_2(args, msg):
    r = CliRunner().invoke(main, args)
    assert r.exit_code == 2 and "Traceback" not in r.output
    if msg:
        assert msg in r.output
