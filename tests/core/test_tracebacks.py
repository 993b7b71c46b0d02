"""Issue 11, "Tracebacks": each reproducer through the real CLI gives exit 2 and one clear message
(``file:line:col`` with the line and a caret where there is a line), never a traceback, and writes
nothing (no output, no temporary file)."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import textwrap

import pytest
from click.testing import CliRunner

from gcodemag.cli import main
from gcodemag.profile_schema import BOUNDS, SCHEMA, _NUM

from .oracle import SAMPLES

ROOT = SAMPLES.parent

BAR = str(SAMPLES / "bar-snns.toml")
START = "G21\nG90\nM83\nG1 X0 Y0 Z0.2 F1200\n"
#: A bed-frame map around the moves of the reproducers (x 0..100 is S then N).
BED_MAP = textwrap.dedent("""\
    version = 1
    frame = "bed"
    default = "off"
    [[region]]
    name = "a"
    box = { min = [0, 0, 0], max = [100, 100, 10] }
    stripes = { axis = "x", from = 0.0, to = 100.0, pattern = "SN" }
    """)


def _cli(args):
    res = CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=True)
    if res.exception is not None and not isinstance(res.exception, SystemExit):
        import traceback
        raise AssertionError("traceback:\n" + "".join(traceback.format_exception(res.exception)))
    return res


def _refused(tmp_path, args, first_line: str, *, outputs=("out.gcode",)):
    """Exit 2, the message's first line starts as given, no traceback, nothing written."""
    res = _cli(args)
    assert res.exit_code == 2, res.output
    assert "Traceback" not in res.output
    lines = res.output.splitlines()
    assert lines[0].startswith("gcodemag: error: ") and first_line in lines[0], res.output
    if re.search(r":\d+:\d+: ", first_line):  # file:line:col: then the line and a caret
        assert f"/{first_line}" in lines[0], res.output
        assert len(lines) == 3 and lines[2].strip() == "^", res.output
    else:
        assert len(lines) == 1, res.output
    for name in outputs:
        assert not (tmp_path / name).exists()
    assert not [p.name for p in tmp_path.iterdir() if p.name.endswith(".tmp")]
    return lines[0]


def _gcode(tmp_path, body: str):
    src = tmp_path / "in.gcode"
    src.write_text(START + body)
    mp = tmp_path / "map.toml"
    mp.write_text(BED_MAP)
    return src, mp


# -- G-code ----------------------------------------------------------------------------------------

@pytest.mark.parametrize("body,where,message", [
    ("T128\nG1 X60 E5\n", "in.gcode:5:1: ", "tool T128 out of range"),
    ("T1000\nG1 X60 E5\n", "in.gcode:5:1: ", "tool T1000 out of range"),
    ("G2 X0 Y0 I20 J0 E5 P40000\n", "in.gcode:5:20: ", "P40000: the number of turns must be 0..100"),
    ("G2 X0 Y0 I20 J0 E5 P101\n", "in.gcode:5:20: ", "P101: the number of turns must be 0..100"),
    ("G2 X0 Y0 I20 J0 E5 P-1\n", "in.gcode:5:20: ", "P-1: the number of turns must be 0..100"),
    ("G2 I0 J0 E1\n", "in.gcode:5:4: ", "G2 with a zero I/J centre offset is not an arc"),
    ("G3 X0 Y0 J0 E1\n", "in.gcode:5:10: ", "G3 with a zero I/J centre offset is not an arc"),
    ("G2 I-0 J0.000 E1\n", "in.gcode:5:4: ", "zero I/J centre offset"),
    ("G1 X²\n", "in.gcode:5:4: ", "malformed number"),  # fixed on main: kept as a check
    ("T²\n", "in.gcode:5:1: ", "command 'T²' has no number"),
])
@pytest.mark.parametrize("command", ["process", "check", "preview"])
def test_gcode_reproducers(tmp_path, body, where, message, command):
    src, mp = _gcode(tmp_path, body)
    out = tmp_path / ("out.html" if command == "preview" else "out.gcode")
    args = [command, src, "--pole-map", mp]
    if command != "check":
        args += ["-o", out]
    line = _refused(tmp_path, args, where, outputs=(out.name,))
    assert message in line


def test_arc_bounds_are_inclusive(tmp_path):
    """P0 and P100 are what Marlin takes; a tool T127 fits the tool column."""
    src, mp = _gcode(tmp_path, "T127\nG2 X0 Y0 I1 J0 E5 P100\nG2 X0 Y0 I1 J0 E5 P0\n")
    res = _cli(["process", src, "--pole-map", mp, "-o", tmp_path / "out.gcode"])
    assert res.exit_code == 0, res.output


def test_split_relative_e_with_exponent(tmp_path):
    """``E1e308`` once reached ``int('1e308')`` in the writer. The lexer reads it as Klipper does
    (``E1`` then ``e308``: the last E word wins, E = 308), and the split pieces add up to that."""
    src, mp = _gcode(tmp_path, "G1 X90 E1e308\n")
    out = tmp_path / "out.gcode"
    res = _cli(["process", src, "--pole-map", mp, "-o", out])
    assert res.exit_code == 0, res.output
    pieces = [ln for ln in out.read_text().splitlines() if "gcodemag-split" in ln]
    assert len(pieces) == 2
    total = sum(float(p.split(" E")[1].split()[0]) for p in pieces)
    assert total == 308


@pytest.mark.parametrize("feed", ["F0", "F-100", "F-0"])
def test_non_positive_feed_is_ignored_on_marlin(tmp_path, feed):
    """Marlin (gcode.cpp get_destination_from_command) takes F only when > 0: the move runs at the
    feed rate in force, so the estimate equals that of the same file without the F word."""
    times = []
    for f in (feed, ""):
        src, mp = _gcode(tmp_path, f"G1 X60 E5 {f}\nG1 X80 E1\n")
        res = _cli(["check", src, "--pole-map", mp, "--json", tmp_path / "r.json"])
        assert res.exit_code in (0, 1), res.output
        times.append(json.loads((tmp_path / "r.json").read_text())["summary"]["total_time_s"])
    assert times[0] == times[1]
    assert times[0] < 60  # 80 mm at 20 mm/s, not at a crawl


def test_non_positive_feed_is_refused_on_klipper(tmp_path):
    """Klipper (gcode_move.py cmd_G1): "Invalid speed" for F <= 0."""
    src, mp = _gcode(tmp_path, "G1 X60 E5 F0\n")
    line = _refused(tmp_path, ["process", src, "--pole-map", mp, "--profile", "klipper",
                               "-o", tmp_path / "out.gcode"], "in.gcode:5:11: ")
    assert "invalid speed F0" in line


_CRASH = textwrap.dedent("""\
    import sys
    import gcodemag.gcode.reader as r
    def boom(self, lines):
        raise OverflowError("a bug in the reader")
    r.GcodeReader.read_chunk = boom
    from gcodemag.cli import main
    main(sys.argv[1:])
    """)


def test_worker_bug_reported_once_as_in_one_process(tmp_path):
    """A bug (not a GcodemagError) in the --jobs 2 worker once printed the traceback twice (the
    parent's RuntimeError quoting the worker's). Now the worker's own exception is raised once,
    with one traceback, ending in the same line as in one process."""
    src, mp = _gcode(tmp_path, "G1 X60 E5\n")
    script = tmp_path / "crash.py"
    script.write_text(_CRASH)
    errs = {}
    for jobs in ("1", "2"):
        out = tmp_path / "out.gcode"
        p = subprocess.run([sys.executable, str(script), "process", str(src), "--pole-map", str(mp),
                            "-o", str(out), "--jobs", jobs], capture_output=True, text=True,
                           env={**os.environ, "PYTHONPATH": str(ROOT)})
        assert p.returncode == 1
        assert p.stderr.count("Traceback (most recent call last)") == 1, p.stderr
        assert p.stderr.count("OverflowError: a bug in the reader") == 1, p.stderr
        assert not out.exists()
        errs[jobs] = p.stderr
    assert "raised in the analysis worker process" in errs["2"]
    assert "in boom" in errs["2"]  # the worker's frames are shown, once


# -- maps ------------------------------------------------------------------------------------------

def _map_refused(tmp_path, text, message):
    src = tmp_path / "in.gcode"
    src.write_text(START + "G1 X60 E5\n")
    mp = tmp_path / "m.toml"
    mp.write_text(text)
    line = _refused(tmp_path, ["process", src, "--pole-map", mp, "-o", tmp_path / "out.gcode"],
                    "")
    assert f"m.toml: {message}" in line, line


def test_map_cylinder_radius_1e308(tmp_path):
    _map_refused(tmp_path, 'version = 1\n[[region]]\nname = "c"\ncylinder = { base = [0, 0, 0], '
                 'axis = "z", radius = 1e308, length = 5 }\npolarity = "N"\n',
                 "region \"c\", key 'cylinder'.radius: must be within +-1e+06 mm, got 1e+308")


@pytest.mark.parametrize("axis", ["[1e308, 0, 0]", "[1e308, 1e308, 0]"])
def test_map_huge_axis(tmp_path, axis):
    _map_refused(tmp_path, f'version = 1\n[[region]]\nname = "c"\ncylinder = {{ base = [0, 0, 0], '
                 f'axis = {axis}, radius = 5, length = 5 }}\npolarity = "N"\n',
                 "region \"c\", key 'cylinder'.axis: numbers must be within +-1e+06 mm")


def test_map_huge_normal_and_stripe_axis(tmp_path):
    _map_refused(tmp_path, 'version = 1\n[[region]]\nname = "h"\nhalfspace = { point = [0, 0, 0], '
                 'normal = [0, 0, 1e308] }\npolarity = "N"\n',
                 "region \"h\", key 'halfspace'.normal: numbers must be within")
    _map_refused(tmp_path, 'version = 1\n[[region]]\nname = "b"\nbox = { min = [0, 0, 0], '
                 'max = [1, 1, 1] }\nstripes = { axis = [1e308, 0, 0], from = 0, to = 1, '
                 'pattern = "NS" }\n', "region \"b\", key 'stripes'.axis: numbers must be within")


def test_map_normal_that_normalises_to_nothing(tmp_path):
    """A direction too short to normalise (subnormal) is refused, not silently made zero."""
    _map_refused(tmp_path, 'version = 1\n[[region]]\nname = "h"\nhalfspace = { point = [0, 0, 0], '
                 'normal = [1e-320, 0, 0] }\npolarity = "N"\n',
                 "region \"h\", key 'halfspace'.normal: normal must not be zero")


@pytest.mark.parametrize("version", ["true", "1.0", '"1"', "2"])
def test_map_version_must_be_integer_one(tmp_path, version):
    _map_refused(tmp_path, f'version = {version}\n[[region]]\neverywhere = true\npolarity = "N"\n',
                 "key 'version': must be 1")


@pytest.mark.parametrize("where", ["top", "polarity", "box"])
def test_map_deep_nesting(tmp_path, where):
    deep = "[" * 5000 + "]" * 5000
    text = {"top": f"version = 1\nx = {deep}\n",
            "polarity": f'version = 1\n[[region]]\neverywhere = true\npolarity = {deep}\n',
            "box": f'version = 1\n[[region]]\nbox = {{ min = {deep}, max = [1, 1, 1] }}\n'
                   'polarity = "N"\n'}[where]
    _map_refused(tmp_path, text, "TOML nested too deeply")


def test_map_moderately_nested_value_is_named_shortly(tmp_path):
    """Nesting tomllib can parse still gets a short message (the value's repr is cut)."""
    deep = "[" * 300 + "]" * 300
    _map_refused(tmp_path, f'version = 1\n[[region]]\neverywhere = true\npolarity = {deep}\n',
                 "region 1, key 'polarity': polarity must be")


# -- profiles --------------------------------------------------------------------------------------

def _profile_refused(tmp_path, body: str, message: str, command="process", name="u.toml"):
    src = tmp_path / "in.gcode"
    src.write_text(START + "G1 X60 E5\n")
    prof = tmp_path / name
    if not prof.exists():
        prof.write_text('[profile]\nname = "u"\nextends = "sandraw-s180"\n' + body)
    args = [command, src, "--pole-map", BAR, "--profile", prof]
    if command == "process":
        args += ["-o", tmp_path / "out.gcode"]
    line = _refused(tmp_path, args, "")
    assert message in line, line


@pytest.mark.parametrize("body,message", [
    ("[planner]\nplanner_blocks = -5\n", "[planner] planner_blocks = -5: must have minimum of 1"),
    ("[planner]\nplanner_blocks = 0\n", "[planner] planner_blocks = 0: must have minimum of 1"),
    ("[planner]\nplanner_blocks = 1e26\n", "[planner] planner_blocks = 1e+26: expected an integer"),
    ("[planner]\nplanner_blocks = 100000000000000000000000000\n",
     "[planner] planner_blocks = 100000000000000000000000000: must have maximum of 1024"),
    ("[planner]\njunction_deviation_mm = -0.1\n",
     "[planner] junction_deviation_mm = -0.1: must have minimum of 0.01"),
    ("[planner]\nprint_accel_mm_s2 = 0\n", "[planner] print_accel_mm_s2 = 0: must be above 0"),
    ("[planner]\nmax_feedrate_mm_s = { x = 1e300 }\n",
     "[planner] max_feedrate_mm_s.x = 1e+300: must have maximum of 100000"),
    ("[limits]\nmax_duty_r = 1.5\n", "[limits] max_duty_r = 1.5: must have maximum of 1"),
    ("[coil]\nswitch_time_s = -1\n", "[coil] switch_time_s = -1: must have minimum of 0"),
    ("[stream]\nmax_line_bytes = 0\n", "[stream] max_line_bytes = 0: must have minimum of 8"),
])
@pytest.mark.parametrize("command", ["process", "check"])
def test_profile_bounds(tmp_path, body, message, command):
    _profile_refused(tmp_path, body, message, command)


def test_every_numeric_profile_key_has_bounds():
    for section, keys in SCHEMA.items():
        for key, (typ, _, _) in keys.items():
            numeric = typ in (int, _NUM) or key in ("max_feedrate_mm_s", "max_accel_mm_s2",
                                                    "jerk_mm_s")
            if numeric:
                assert key in BOUNDS.get(section, {}), f"[{section}] {key} has no bounds"


def test_shipped_profiles_within_bounds():
    from gcodemag.profiles import list_profiles, load_profile
    for name in list_profiles():
        load_profile(name)


def test_extends_chain_too_deep(tmp_path):
    for i in range(1200):
        parent = f"./c{i + 1}.toml" if i < 1199 else "sandraw-s180"
        (tmp_path / f"c{i}.toml").write_text(f'[profile]\nname = "c{i}"\nextends = "{parent}"\n')
    _profile_refused(tmp_path, "", "c32.toml: [profile] extends: more than 32 profiles extend each "
                     "other in a chain", name="c0.toml")


def test_extends_chain_at_the_bound(tmp_path):
    """31 files and the shipped profile at the end: 32 profiles, the most a chain may hold."""
    for i in range(31):
        parent = f"./c{i + 1}.toml" if i < 30 else "sandraw-s180"
        (tmp_path / f"c{i}.toml").write_text(f'[profile]\nname = "c{i}"\nextends = "{parent}"\n')
    from gcodemag.profiles import load_profile
    assert load_profile(str(tmp_path / "c0.toml")).name == "c0"


def test_extends_not_a_string(tmp_path):  # fixed on main: kept as a check
    (tmp_path / "u.toml").write_text('[profile]\nname = "u"\nextends = 5\n')
    _profile_refused(tmp_path, "", "[profile] extends = 5: expected a profile name or path")


def test_profile_not_utf8(tmp_path):  # fixed on main: kept as a check
    (tmp_path / "u.toml").write_bytes(b'[profile]\nname = "\xe9"\nextends = "sandraw-s180"\n')
    _profile_refused(tmp_path, "", "profile is not UTF-8 text")


def test_profile_deep_nesting(tmp_path):
    (tmp_path / "u.toml").write_text("[variables]\nx = " + "[" * 5000 + "]" * 5000 + "\n")
    _profile_refused(tmp_path, "", "TOML nested too deeply")


def test_template_index_field(tmp_path):  # fixed on main: kept as a check
    _profile_refused(tmp_path, '[coil]\nn = ["M3 S{duty[0]}"]\n', "must be a plain {name}")


# -- non-finite times in check: found by the fuzzer (format_time got infinity) ---------------------

NINES = "9" * 400  # plain digits, no exponent: a float of infinity


@pytest.mark.parametrize("body,where,message", [
    (f"G1 X{NINES}\n", "in.gcode:5:4: ", "is not finite"),
    (f"G1 X60 E{NINES}\n", "in.gcode:5:8: ", "is not finite"),
    (f"G1 X60 E1 F{NINES}\n", "in.gcode:5:11: ", "is not finite"),
    ("G1 X1000001 E1\n", "in.gcode:5:4: ", "move out of range: X reaches 1000001 mm"),
    ("G1 X1000 Y-2000000 E1\n", "in.gcode:5:10: ", "move out of range: Y reaches -2000000 mm"),
    ("G92 X-999999\nG1 X10 E1\n", "in.gcode:6:4: ", "move out of range: X reaches 1000009 mm"),
    ("G2 X0 Y0 I2000000 J0 E1\n", "in.gcode:5:10: ", "move out of range: I reaches 2000000 mm"),
    ("G1 X10 E2000000000\n", "in.gcode:5:8: ", "move out of range: E reaches 2000000000 mm"),
    ("M82\nG92 E-2000000000\nG1 X10 E1\n", "in.gcode:6:5: ", "G92 E-2000000000: out of range"),
    ("G92 Z9000000\n", "in.gcode:5:5: ", "G92 Z9000000: out of range"),
])
@pytest.mark.parametrize("command", ["process", "check"])
def test_numbers_no_move_can_reach(tmp_path, body, where, message, command):
    src, mp = _gcode(tmp_path, body)
    args = [command, src, "--pole-map", mp] + (["-o", tmp_path / "out.gcode"] if command == "process"
                                                else [])
    assert message in _refused(tmp_path, args, where)


def test_fuzz_found_infinite_time(tmp_path):
    """The fuzzer's case: a plain 400-digit X made the estimate infinite and format_time raised."""
    src, mp = _gcode(tmp_path, "")
    src.write_text("G21\nG90\nM83\nG1 Z0.2 F600\nG1 X85 Y90 F3000\nG1 Z0.000 F60\nG1 X" + NINES)
    _refused(tmp_path, ["check", src, "--pole-map", mp], "in.gcode:7:4: ")


def test_crawling_feed_gives_a_finite_time(tmp_path):
    """F0.000...1 (a feed of 1e-300 mm/min) is taken, but the planner floors a block's feed as
    Marlin floors its step rate: the estimate stays finite and is printed."""
    tiny = "0." + "0" * 299 + "1"
    moves = "".join(f"G1 X{x} E1\n" for x in (999999, -999999) * 4)
    src, mp = _gcode(tmp_path, f"M205 S0 T0\nG1 X50 E1 F{tiny}\n" + moves)
    res = _cli(["check", src, "--pole-map", mp, "--json", tmp_path / "r.json"])
    assert res.exit_code in (0, 1), res.output
    assert "estimated time" in res.output
    t = json.loads((tmp_path / "r.json").read_text())["summary"]["total_time_s"]
    assert 1e8 < t < 1e10  # 16e6 mm at 0.01 mm/s


@pytest.mark.parametrize("j,taken", [("0.02", True), ("0.3", True), ("0.01", True), ("-0.1", False),
                                     ("0", False), ("0.5", False), ("0.009", False)])
def test_m205_j_in_a_file_follows_marlin(tmp_path, j, taken):
    """A negative junction deviation reached check through M205 J as well: Marlin takes J only
    within 0.01..0.3 (M200-M205.cpp, "?J out of range"), otherwise the value in force stays."""
    from gcodemag.profiles import load_profile
    from gcodemag.sim.motion_limits import apply_limit_command, limits_from_profile
    prof = tmp_path / "jd.toml"
    prof.write_text('[profile]\nname = "jd"\nextends = "sandraw-s180"\n'
                    "[planner]\njunction_deviation_mm = 0.05\n")
    lim = limits_from_profile(load_profile(str(prof)))
    after = apply_limit_command(lim, "M205", {"J": j}, f"M205 J{j}", "marlin")
    assert after.junction_deviation_mm == (float(j) if taken else 0.05)


def test_arc_after_an_infinite_position(tmp_path):
    """split.py _trig_roots raised "cannot convert float NaN to integer": an arc starting at the
    infinite X a 400-digit number gave (its sweep is NaN). The number is refused where it is read."""
    src, mp = _gcode(tmp_path, f"G1 X50 E1\nG1 X{NINES}\nG2 X0 Y0 I1 J0 E1\n")
    line = _refused(tmp_path, ["process", src, "--pole-map", mp, "-o", tmp_path / "out.gcode",
                               "--allow-unmagnetised"], "in.gcode:6:4: ")
    assert "is not finite" in line


def test_summary_has_no_infinite_length(tmp_path):
    """On main an arc with a 400-digit I was accepted and the summary said "off inf mm"."""
    src, mp = _gcode(tmp_path, f"G1 X50 E1\nG2 X0 Y0 I{NINES} J0 E1\n")
    _refused(tmp_path, ["process", src, "--pole-map", mp, "-o", tmp_path / "out.gcode"],
             "in.gcode:6:10: ")


# -- Environment (fixed on main; full disk and Ctrl-C at import are tests/core/test_files.py) ------

@pytest.mark.parametrize("flag", ["-o", "--report"])
def test_output_is_a_directory(tmp_path, flag):
    src, mp = _gcode(tmp_path, "G1 X60 E5\n")
    (tmp_path / "adir").mkdir()
    args = ["process", src, "--pole-map", mp, flag, tmp_path / "adir"]
    if flag == "--report":
        args += ["-o", tmp_path / "out.gcode"]
    line = _refused(tmp_path, args, "adir: ")
    assert "is a directory" in line
    assert list((tmp_path / "adir").iterdir()) == []
