"""Golden cases, one file per case (tests/core/golden/*.case, format in golden_case.py): input +
map + options -> expected output, byte for byte. Every case is also checked, as black checks its
own cases, for what must hold whatever the expected text says:

- stable: processing the output again (--reprocess) gives the same bytes;
- lines preserved: every input line comes out unchanged, or as split pieces whose first piece
  carries it (the oracle's split check);
- E preserved per layer, and geometry preserved: the output's path visits the input's points in
  order, every added point lying on the move it splits (read by the independent oracle).
"""

from __future__ import annotations

import numpy as np
import pytest

import gcodemag

from .golden_case import GOLDEN, case_names, load_case, run_case
from .oracle import read_moves, split_check

CASES = case_names()


def _coil():
    prof = gcodemag.load_profile()
    return {p: list(prof.coil_commands(p)) for p in ("N", "S", "off")}


def _e_per_layer(moves, layers: np.ndarray) -> dict[float, float]:
    """E extruded per layer; a piece belongs to the first layer Z at or above its end (so the pieces
    of a move rising in Z, as in a spiral vase, count with the move they come from)."""
    ext = moves.take(moves.extruding)
    k = np.searchsorted(layers, ext.end[:, 2] - 1e-6)
    assert np.all(k < len(layers)), "extrusion above the input's last layer"
    return {float(z): float(ext.de[k == i].sum()) for i, z in enumerate(layers)}


def _fraction_along(moves, k: int, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(fraction 0..1 along input move k, distance off it) of points."""
    s, e = moves.start[k], moves.end[k]
    if np.isnan(moves.centre[k, 0]):
        d = e - s
        L2 = float(d @ d)
        t = np.zeros(len(pts)) if L2 == 0 else (pts - s) @ d / L2
        off = np.linalg.norm(pts - (s + np.clip(t, 0, 1)[:, None] * d), axis=1)
        return t, off
    c = moves.centre[k]
    r = np.hypot(*(s[:2] - c))
    a0 = np.arctan2(s[1] - c[1], s[0] - c[0])
    sweep = np.arctan2(e[1] - c[1], e[0] - c[0]) - a0
    cw = bool(moves.cw[k])
    if cw and sweep >= 0:
        sweep -= 2 * np.pi
    if not cw and sweep <= 0:
        sweep += 2 * np.pi
    a = np.arctan2(pts[:, 1] - c[1], pts[:, 0] - c[0]) - a0
    a = np.where(cw, -np.mod(-a, 2 * np.pi), np.mod(a, 2 * np.pi))  # the way the arc turns
    t = a / sweep
    z = s[2] + (e[2] - s[2]) * t
    off = np.abs(np.hypot(pts[:, 0] - c[0], pts[:, 1] - c[1]) - r) + np.abs(pts[:, 2] - z)
    return t, off


def assert_geometry_preserved(inp: str, out: str, tol_mm: float = 2e-3) -> None:
    """The output's moves follow the input's: each input move ends where one output move ends, in
    order, and the output moves between are pieces of it (their ends on it, in order)."""
    coil = _coil()
    a, b = read_moves(inp, coil), read_moves(out, coil)
    j = 0
    for k in range(len(a)):
        start_j = j
        while j < len(b) and np.abs(b.end[j] - a.end[k]).max() > tol_mm:
            j += 1
        assert j < len(b), f"input move at line {a.line_no[k]} never reached in the output"
        pieces = b.end[start_j:j + 1]
        t, off = _fraction_along(a, k, pieces)
        where = f"the pieces of input line {a.line_no[k]} (output lines {b.line_no[start_j]}.." \
                f"{b.line_no[j]})"
        assert np.all(off < tol_mm), f"{where} leave the move by {off.max():.4f} mm"
        if len(pieces) > 1:
            assert np.all(np.diff(t) > 0) and t[0] > 0, f"{where} go back along it: {t}"
        j += 1
    assert j == len(b), f"output moves after the input's last: from line {b.line_no[j]}"


@pytest.mark.parametrize("name", CASES)
def test_golden(tmp_path, name):
    case = load_case(name)
    assert case.output is not None, f"{name}.case has no output section"
    out = run_case(case, tmp_path)
    assert out.decode() == case.output
    # stable: the output processed again is the output
    again = tmp_path / "again.gcode"
    gcodemag.process(str(tmp_path / f"{name}.out.gcode"), str(case.map_path), output=str(again),
                     reprocess=True, **case.options)
    assert again.read_bytes() == out
    # the input's lines are all there, and the path and E are the input's
    text = out.decode()
    split_check(case.input.splitlines(keepends=True), text.splitlines(keepends=True))
    coil = _coil()
    moves_in = read_moves(case.input, coil)
    layers = np.unique(np.round(moves_in.end[moves_in.extruding, 2], 4))
    e_in, e_out = _e_per_layer(moves_in, layers), _e_per_layer(read_moves(text, coil), layers)
    assert e_out == pytest.approx(e_in, rel=1e-6, abs=1e-4)
    assert_geometry_preserved(case.input, text)


def test_every_sample_map_has_a_case():
    maps = {load_case(n).map_path.name for n in CASES}
    from .oracle import SAMPLES
    missing = {p.name for p in SAMPLES.glob("*.toml")} - maps
    assert not missing, f"sample maps with no golden case: {sorted(missing)}"


def _case_input(name: str, folder) -> str:
    return str(load_case(name).write_input(folder))


def test_annotate_moves(tmp_path):
    out = tmp_path / "out.gcode"
    gcodemag.process(_case_input("bar_abs", tmp_path), str(GOLDEN / "bar_abs.toml"), output=str(out),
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
    text = load_case("bar_abs").input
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
    text = load_case(case).input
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
