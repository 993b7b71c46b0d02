"""Every bad input gets a clear message, exit code 2, and no damage."""

from __future__ import annotations


import pytest
from click.testing import CliRunner

import gcodemag
from gcodemag.cli import main
from gcodemag.errors import InputError, MapError, ParseError, ProfileError
from gcodemag.polemap import parse_pole_map

from .oracle import CORPUS, SAMPLES

BAR = str(SAMPLES / "bar-snns.toml")
GOOD = "G21\nG90\nM83\nG1 X0 Y0 Z0.2 F1200\nG1 X10 Y0 E1\n"


def run(*args, input=None):
    return CliRunner().invoke(main, list(args), input=input, catch_exceptions=False)


@pytest.mark.parametrize("line,col,msg", [
    ("G1 X1..2 E1", 4, "malformed number '1..2'"),
    ("G1 Xnan E1", 4, "not finite"),
    ("G1 X E1", 4, "word 'X' has no number"),
    ("G1 X1 Y2 Q", 10, "word 'Q' has no number"),
])
def test_malformed_line_cli(tmp_path, line, col, msg):
    src = tmp_path / "bad.gcode"
    src.write_text(GOOD + line + "\n")
    out = tmp_path / "out.gcode"
    r = run("process", str(src), "--pole-map", BAR, "-o", str(out))
    assert r.exit_code == 2
    assert f"bad.gcode:6:{col}: " in r.output and msg in r.output
    assert line in r.output and "^" in r.output
    assert "Traceback" not in r.output
    assert not out.exists() and not list(tmp_path.glob(".out.gcode.*"))


def test_in_place_failure_leaves_input_intact(tmp_path):
    src = tmp_path / "part.gcode"
    text = GOOD * 3000 + "G1 X1..2 E1\n"
    src.write_text(text)
    r = run("process", str(src), "--pole-map", BAR, "--in-place")
    assert r.exit_code == 2
    assert src.read_text() == text
    assert sorted(p.name for p in tmp_path.iterdir()) == ["part.gcode"]


def test_binary_gcode_refused():
    r = run("process", str(CORPUS / "NEGATIVE_prusaslicer_binary.bgcode"), "--pole-map", BAR, "-o",
            "/dev/null")
    assert r.exit_code == 2
    assert "binary G-code" in r.output and "binary_gcode = 0" in r.output


def test_already_processed_refused_then_reprocess(tmp_path):
    out = tmp_path / "o.gcode"
    gcodemag.process(str(SAMPLES / "prusaslicer_bar.gcode"), BAR, output=str(out))
    again = tmp_path / "o2.gcode"
    r = run("process", str(out), "--pole-map", BAR, "-o", str(again))
    assert r.exit_code == 2 and "already processed" in r.output and "--reprocess" in r.output
    assert not again.exists()
    r = run("process", str(out), "--pole-map", BAR, "-o", str(again), "--reprocess")
    assert r.exit_code == 0, r.output
    assert again.read_bytes() == out.read_bytes()


def test_missing_input_and_unknown_profile(tmp_path):
    r = run("process", str(tmp_path / "nope.gcode"), "--pole-map", BAR)
    assert r.exit_code == 2 and "no such file" in r.output
    src = tmp_path / "a.gcode"
    src.write_text(GOOD)
    r = run("process", str(src), "--pole-map", BAR, "--profile", "sandraw-s18")
    assert r.exit_code == 2 and "did you mean 'sandraw-s180'" in r.output
    with pytest.raises(ProfileError):
        gcodemag.load_profile("nonexistent-printer")


def test_profile_unknown_key(tmp_path):
    p = tmp_path / "mine.toml"
    p.write_text('[profile]\nname = "mine"\nextends = "sandraw-s180"\n[coil]\ncurent_a = 2.0\n')
    with pytest.raises(ProfileError, match="'curent_a' is not valid in section \\[coil\\] "
                                           "\\(did you mean 'current_a'\\?\\)"):
        gcodemag.load_profile(str(p))
    p.write_text('[profile]\nname = "mine"\nextends = "sandraw-s180"\n[coil]\ncurrent_a = 2.0\n')
    prof = gcodemag.load_profile(str(p))
    assert prof["coil"]["current_a"] == 2.0 and prof["coil"]["turns"] == 100
    assert prof.coil_commands("N") == ("M3 S255",)


MAP_HEAD = 'version = 1\n'


@pytest.mark.parametrize("body,needle", [
    ('[[region]]\nname = "a"\nbox = { min = [0,0,0], max = [1,1,1] }\npolarty = "N"\n',
     'region "a": unknown key \'polarty\' (did you mean \'polarity\'?)'),
    ('[[region]]\nname = "a"\npolarity = "N"\n', 'region "a": has no shape'),
    ('[[region]]\nname = "a"\neverywhere = true\nbox = { min = [0,0,0], max = [1,1,1] }\n'
     'polarity = "N"\n', 'region "a": has two shapes (box, everywhere)'),
    ('[[region]]\nname = "a"\neverywhere = true\n', 'region "a": has no polarity'),
    ('[[region]]\nname = "a"\neverywhere = true\npolarity = "N"\n'
     'stripes = { axis = "x", from = 0, to = 1, pattern = "NS" }\n',
     "has both 'polarity' and 'stripes'"),
    ('[[region]]\nname = "a"\neverywhere = true\nstripes = { axis = "x", from = 0, to = 4, '
     'pattern = "NXS" }\n', "letter 'X' at position 2 of 'NXS' is not N, S or - (off)"),
    ('[[region]]\nname = "a"\neverywhere = true\nstripes = { axis = "x", from = 0, to = 4, '
     'pattern = "NS", widths = [1, 2] }\n', "widths sum to 3, but to - from is 4"),
    ('frame = "part"\n[[region]]\nname = "a"\neverywhere = true\npolarity = "S"\n',
     "key 'extent': frame = \"part\" needs an 'extent'"),
    ('[[region]]\nname = "a"\neverywhere = true\npolarity = "north"\n',
     "polarity must be \"N\", \"S\" or \"off\", got 'north'"),
    ('defualt = "N"\n', "unknown key 'defualt' (did you mean 'default'?)"),
    ('[[region]]\nname = "a"\nbox = { min = [0,0,0], max = [1,1] }\npolarity = "N"\n',
     "region \"a\", key 'box'.max: expected a list of 3 numbers"),
])
def test_bad_maps(tmp_path, body, needle):
    path = tmp_path / "m.toml"
    path.write_text(MAP_HEAD + body)
    with pytest.raises(MapError) as exc:
        gcodemag.load_pole_map(path)
    assert needle in str(exc.value)
    assert str(path) in str(exc.value)
    src = tmp_path / "a.gcode"
    src.write_text(GOOD)
    r = run("process", str(src), "--pole-map", str(path), "-o", str(tmp_path / "o.gcode"))
    assert r.exit_code == 2 and needle in r.output
    assert not (tmp_path / "o.gcode").exists()


def test_toml_syntax_error_has_line_and_column(tmp_path):
    path = tmp_path / "m.toml"
    path.write_text("version = 1\n[[region]\n")
    with pytest.raises(MapError) as exc:
        gcodemag.load_pole_map(path)
    assert f"{path}:2:" in str(exc.value)


def test_non_closed_mesh(tmp_path):
    import trimesh
    mesh = trimesh.creation.box((1, 1, 1))
    mesh.update_faces(list(range(len(mesh.faces) - 1)))  # one face missing: not watertight
    mesh.export(tmp_path / "open.stl")
    path = tmp_path / "m.toml"
    path.write_text('version = 1\n[[region]]\nname = "m"\nmesh = { file = "open.stl" }\npolarity = "N"\n')
    with pytest.raises(MapError, match="is not closed"):
        gcodemag.load_pole_map(path)


def test_region_matching_nothing_warns(tmp_path):
    """One region of two receives nothing: a warning (the other region is printed)."""
    src = tmp_path / "a.gcode"
    src.write_text(GOOD)
    m = parse_pole_map('version = 1\n[[region]]\nname = "far"\nbox = { min = [100,100,0], '
                       'max = [101,101,1] }\npolarity = "N"\n[[region]]\nname = "near"\n'
                       'box = { min = [-1,-1,0], max = [11,1,1] }\npolarity = "S"\n',
                       source="m.toml")
    s = gcodemag.process(str(src), m, output=str(tmp_path / "o.gcode"))
    assert any('region "far" matches no extrusion' in w for w in s.warnings)
    assert not any('region "near"' in w for w in s.warnings)


def test_errors_are_one_family():
    for cls in (InputError, ParseError, MapError, ProfileError):
        assert issubclass(cls, gcodemag.GcodemagError)
