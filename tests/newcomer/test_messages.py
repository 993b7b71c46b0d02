"""Messages that tell a new user what to do (each wording the issue asks for, through the CLI)."""

from __future__ import annotations

import pytest
import trimesh
from click.testing import CliRunner

from gcodemag.cli import main
from tests.conftest import SAMPLES

BAR = str(SAMPLES / "prusaslicer_bar.gcode")


def _fails(*args, words):
    r = CliRunner().invoke(main, [str(a) for a in args])
    assert r.exit_code == 2, r.output
    assert "Traceback" not in r.output
    for w in words:
        assert w in r.output, (w, r.output)
    return r.output


def _map(tmp_path, body, head='version = 1\n'):
    p = tmp_path / "m.toml"
    p.write_text(head + '[[region]]\nname = "a"\neverywhere = true\n' + body + "\n")
    return p


@pytest.mark.parametrize("written,hint", [("north", "N"), ("s", "S"), ("South", "S"), ("none", "off")])
def test_polarity_words_get_the_letter_they_mean(tmp_path, written, hint):
    m = _map(tmp_path, f'polarity = "{written}"')
    _fails("process", BAR, "--pole-map", m, "-o", tmp_path / "o.gcode",
           words=[f"got '{written}'", f'(did you mean "{hint}"?)'])


def test_a_polarity_nothing_like_one_gets_no_wrong_hint(tmp_path):
    out = _fails("process", BAR, "--pole-map", _map(tmp_path, 'polarity = "bogus"'), "-o", tmp_path / "o.gcode",
                 words=['polarity must be "N", "S" or "off"'])
    assert "did you mean" not in out


def test_missing_version_says_what_to_add(tmp_path):
    _fails("process", BAR, "--pole-map", _map(tmp_path, 'polarity = "N"', head=""), "-o", tmp_path / "o.gcode",
           words=["key 'version'", "add the line `version = 1`"])


@pytest.fixture(params=["stl_ascii", "stl", "obj", "ply"])
def mesh_file(request, tmp_path):
    p = tmp_path / f"part.{request.param.replace('stl_ascii', 'stl')}"
    trimesh.creation.box((20, 5, 2)).export(str(p), file_type=request.param)
    return p


@pytest.mark.parametrize("command", ["process", "check", "preview", "info"])
def test_a_mesh_given_as_gcode_says_it_needs_slicing(tmp_path, mesh_file, command):
    extra = {"process": ["--pole-map", SAMPLES / "bar-snns.toml", "-o", tmp_path / "o.gcode"],
             "preview": ["-o", tmp_path / "o.png"]}.get(command, [])
    _fails(command, mesh_file, *extra, words=["mesh, not G-code", "slice it first"])
    assert not (tmp_path / "o.gcode").exists()


def test_the_shipped_binary_stl_says_it_needs_slicing(tmp_path):
    _fails("process", SAMPLES / "meshes" / "bar.stl", "--pole-map", SAMPLES / "bar-snns.toml",
           "-o", tmp_path / "o.gcode", words=["binary STL mesh", "slice it first"])


def test_swapped_arguments_are_named(tmp_path):
    _fails("process", SAMPLES / "bar-snns.toml", "--pole-map", BAR, "-o", tmp_path / "o.gcode",
           words=["TOML syntax error", "looks like G-code", "swapped"])


SKEINFORGE = """(<skeinforge_gcode>)
(<extruderInitialization>)
(<setting> carve Layer_Height_(mm): 0.4 </setting>)
(<setting> speed Feed_Rate_(mm/s): 16.0 </setting>)
(</extruderInitialization>)
G21
G90
M82
G92 E0
(<layer> 0.2 )
G1 Z0.2 F600
G1 X85 Y90 F1200
G1 X95 Y90 E1 (<perimeter> outer (first) )
(</layer>)
"""


def test_skeinforge_nested_parentheses_are_comments(tmp_path):
    src = tmp_path / "skein.gcode"
    src.write_text(SKEINFORGE)
    m = tmp_path / "bed.toml"
    m.write_text('version = 1\nframe = "bed"\n[[region]]\nname = "a"\nbox = { min = [80, 80, 0], max = [100, 100, 1] }\n'
                 'polarity = "N"\n')
    out = tmp_path / "o.gcode"
    r = CliRunner().invoke(main, ["process", str(src), "--pole-map", str(m), "-o", str(out)])
    assert r.exit_code == 0, r.output
    assert "extruded length N 10.0 mm" in r.output
    assert out.read_text().count("(<setting>") == 2  # comments are copied, untouched


def test_an_inch_arc_error_speaks_inches(tmp_path):
    p = tmp_path / "inch.gcode"
    p.write_text("G20\nG90\nM83\nG1 Z0.01 F20\nG1 X1 Y1\nG2 X2 Y1 R0.4 E0.1\n")
    _fails("check", p, words=["inch.gcode:6:10", "arc radius 0.4 in = 10.16 mm", "half the chord (0.5 in = 12.7 mm)"])
    p.write_text("G20\nG90\nM83\nG1 Z0.01 F20\nG1 X1 Y1\nG2 X3 Y1 I0.3 J0.3 E0.1\n")
    _fails("check", p, words=["0.424264 in = 10.7763 mm at the start", "differ by 0.05 in"])


@pytest.mark.parametrize("command", ["process", "preview", "map-new"])
def test_no_e_axis_says_why(tmp_path, command):
    p = tmp_path / "laser.gcode"
    p.write_text("G21\nG90\nG1 X10 Y10 F600\nG1 X20 Y10\nG1 X20 Y20\n")
    args = {"process": ["process", p, "--pole-map", SAMPLES / "bar-snns.toml", "-o", tmp_path / "o.gcode"],
            "preview": ["preview", p, "-o", tmp_path / "o.png"],
            "map-new": ["map", "new", p, "--polarity", "N"]}[command]
    _fails(*args, words=["no E axis", "slice the part for an extruder"])


@pytest.mark.parametrize("ending,last", [("\n", "\n"), ("\r\n", "\r\n"), ("\n", ""), ("\r", "\r")],
                         ids=["lf", "crlf", "no-final-newline", "cr"])
@pytest.mark.parametrize("jobs", ["1", "2"])
def test_report_counts_the_lines_written(tmp_path, ending, last, jobs):
    """--report's lines_out is the output file's line count (it was always 0)."""
    text = (SAMPLES / "prusaslicer_bar.gcode").read_text(encoding="utf-8").splitlines()
    src = tmp_path / "in.gcode"
    src.write_bytes((ending.join(text) + last).encode())
    out, rep = tmp_path / "o.gcode", tmp_path / "r.json"
    r = CliRunner().invoke(main, ["process", str(src), "--pole-map", str(SAMPLES / "bar-snns.toml"),
                                  "-o", str(out), "--report", str(rep), "--jobs", jobs])
    assert r.exit_code == 0, r.output
    import json
    d = json.loads(rep.read_text())
    assert d["lines_in"] == len(text)
    assert d["lines_out"] == len(out.read_bytes().decode().splitlines()) > d["lines_in"]


def test_a_wrong_port_lists_the_ports_there_are(tmp_path):
    from serial.tools import list_ports
    processed = tmp_path / "bar.mag.gcode"
    assert CliRunner().invoke(main, ["process", BAR, "--pole-map", str(SAMPLES / "bar-snns.toml"),
                                     "-o", str(processed)]).exit_code == 0
    out = _fails("stream", processed, "--port", tmp_path / "ttyUSB9", "--no-keys", "--startup-wait", "0",
                 words=["cannot open", "ttyUSB9"])
    ports = [p.device for p in list_ports.comports()]
    if ports:
        assert "serial ports on this machine:" in out and all(p in out for p in ports[:8])
    else:
        assert "no serial ports found" in out


def test_a_port_without_permission_names_the_dialout_group():
    from gcodemag.stream.transport import _port_hint
    err = PermissionError(13, "Permission denied", "/dev/ttyUSB0")
    assert "dialout" in _port_hint("/dev/ttyUSB0", err)
    assert _port_hint("socket://localhost:9", ConnectionRefusedError(111, "refused")) == ""


def test_a_failed_check_says_what_to_do_and_explain_says_what_figures_mean(tmp_path):
    """'[FAIL] 55802 toggles <= 20000' gave no advice: each failed limit now has a line of what to
    do, large numbers have separators, and --explain gives each figure's meaning."""
    prof = tmp_path / "few-toggles.toml"
    prof.write_text('[profile]\nname = "few-toggles"\nextends = "sandraw-s180"\n[limits]\nmax_toggles = 10\n')
    out = tmp_path / "bar.mag.gcode"
    assert CliRunner().invoke(main, ["process", BAR, "--pole-map", str(SAMPLES / "bar-snns.toml"), "-o", str(out),
                                     "--profile", str(prof)]).exit_code == 0
    r = CliRunner().invoke(main, ["check", str(out), "--pole-map", str(SAMPLES / "bar-snns.toml"), "--explain"])
    assert r.exit_code == 1, r.output
    lines = r.output.splitlines()
    k = next(i for i, ln in enumerate(lines) if "[FAIL]" in ln and "toggles <= 10" in ln)
    assert "fewer, larger domains" in lines[k + 1]
    assert "LIMITS FAILED (--explain" in r.output
    for figure in ("undefined after switches:", "domains too short to resolve:", "fidelity:"):
        assert figure in r.output
    assert "1,848 lines" in r.output   # thousands separators
