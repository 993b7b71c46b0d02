"""Golden cases: input + map -> expected output, byte for byte; each also stable under --reprocess."""

from __future__ import annotations

import pathlib

import pytest

import gcodemag

GOLDEN = pathlib.Path(__file__).parent / "golden"
CASES = sorted(p.stem for p in GOLDEN.glob("*.gcode") if not p.name.endswith(".expected.gcode"))


@pytest.mark.parametrize("case", CASES)
def test_golden(tmp_path, case):
    out = tmp_path / "out.gcode"
    # The header names the map file; run from the golden folder's copies so names match.
    gcodemag.process(str(GOLDEN / f"{case}.gcode"), str(GOLDEN / f"{case}.toml"), output=str(out))
    expected = (GOLDEN / f"{case}.expected.gcode").read_text()
    assert out.read_text() == expected
    again = tmp_path / "again.gcode"
    gcodemag.process(str(out), str(GOLDEN / f"{case}.toml"), output=str(again), reprocess=True)
    assert again.read_text() == expected


def test_annotate_moves(tmp_path):
    out = tmp_path / "out.gcode"
    gcodemag.process(str(GOLDEN / "bar_abs.gcode"), str(GOLDEN / "bar_abs.toml"), output=str(out),
                     annotate_moves=True)
    ext = [ln for ln in out.read_text().splitlines() if " E" in ln and ln.startswith("G1 X")]
    assert ext and all(ln.split(" ; pole=")[-1] in ("N", "S", "off") for ln in ext)
    assert ext[0].endswith("; crosses three stripe boundaries ; pole=S")
    again = tmp_path / "again.gcode"
    gcodemag.process(str(out), str(GOLDEN / "bar_abs.toml"), output=str(again), reprocess=True,
                     annotate_moves=True)
    assert again.read_text() == out.read_text()


def test_coil_off_on_long_travel(tmp_path):
    src = tmp_path / "t.gcode"
    src.write_text("G90\nM83\nG1 X1 Y1 Z0.2 F600\nG1 X4 Y1 E1\nG1 X60 Y1\nG1 X61 Y1 E1\n"
                   "G1 X62 Y1\nG1 X63 Y1 E1\n")
    m = gcodemag.parse_pole_map('version = 1\n[[region]]\nname = "all"\neverywhere = true\n'
                                'polarity = "N"\n')
    out = tmp_path / "o.gcode"
    gcodemag.process(str(src), m, output=str(out), coil_off_on_travel_mm=10)
    lines = out.read_text().splitlines()
    i = lines.index("G1 X4 Y1 E1")
    assert lines[i + 1].startswith("M5 ; gcodemag: travel of 56.0 mm")
    assert lines[i + 2] == "G1 X60 Y1" and lines[i + 3].startswith("M3 S255")
    # the 1 mm travel keeps the coil on
    j = lines.index("G1 X62 Y1")
    assert lines[j + 1] == "G1 X63 Y1 E1"


def test_crlf_kept_and_no_final_newline(tmp_path):
    src = tmp_path / "c.gcode"
    src.write_bytes(b"G90\r\nM83\r\nG1 X0 Y0 Z0.2\r\nG1 X20 Y0 E2")
    out = tmp_path / "o.gcode"
    gcodemag.process(str(src), str(GOLDEN / "bar_abs.toml"), output=str(out))
    data = out.read_bytes()
    assert b"\n" not in data.replace(b"\r\n", b"")
    # no final newline in, none out (it used to add one, and --reprocess did not give the input back)
    assert data.endswith(b"G1 X20 Y0 E0.5 ; gcodemag-split 3/3\r\nM5 ; gcodemag: after the last extrusion")
    again = tmp_path / "again.gcode"
    gcodemag.process(str(out), str(GOLDEN / "bar_abs.toml"), output=str(again), reprocess=True)
    assert again.read_bytes() == data
    # (with a final newline restored, the second run would end in one: again == data proves the
    # restore gave the input back byte for byte)
    assert b"G1 X5 Y0 E0.5 ; gcodemag-split 1/3 of: G1 X20 Y0 E2\r\n" in data


def test_stdin_stdout():
    from click.testing import CliRunner
    from gcodemag.cli import main
    text = (GOLDEN / "bar_abs.gcode").read_text()
    r = CliRunner().invoke(main, ["process", "-", "--pole-map", str(GOLDEN / "bar_abs.toml"), "-o",
                                  "-"], input=text)
    assert r.exit_code == 0
    assert "M3 S255 ; gcodemag: N" in r.stdout


def _run(text, pmap, **opts):
    from gcodemag.process import process_lines
    from gcodemag.process_options import ProcessOptions
    from gcodemag.profiles import load_profile
    it, proc = process_lines(text.splitlines(keepends=True), pmap, load_profile(),
                             ProcessOptions(header="x", **opts))
    return "".join(it), proc.summary


CHUNK_CASES = [("bar_abs", {}), ("bar_abs", {"annotate_moves": True}),
               ("bar_abs", {"coil_off_on_travel_mm": 3.0}), ("arc_rel", {}),
               ("arc_rel", {"coil_off_on_travel_mm": 1.0, "annotate_moves": True})]


@pytest.mark.parametrize("case,opts", CHUNK_CASES)
@pytest.mark.parametrize("size", [1, 2, 3, 5, 8])
def test_chunk_size_does_not_change_output(case, opts, size):
    """Streaming in chunks of any size gives the same file (state carried across chunks)."""
    pmap = gcodemag.load_pole_map(GOLDEN / f"{case}.toml")
    text = (GOLDEN / f"{case}.gcode").read_text()
    whole, s1 = _run(text, pmap, **opts)
    parts, s2 = _run(text, pmap, chunk_lines=size, **opts)
    assert parts == whole
    assert (s1.toggles, s1.split_moves, s1.pauses) == (s2.toggles, s2.split_moves, s2.pauses)


def test_chunk_size_on_a_real_file():
    from .oracle import SAMPLES
    pmap = gcodemag.load_pole_map(SAMPLES / "bar-snns.toml").translated([90, 97.5, 0])
    text = (SAMPLES / "prusaslicer_bar.gcode").read_text()
    for opts in ({}, {"coil_off_on_travel_mm": 2.0}):
        whole, _ = _run(text, pmap, **opts)
        for size in (7, 64, 333):
            assert _run(text, pmap, chunk_lines=size, **opts)[0] == whole
