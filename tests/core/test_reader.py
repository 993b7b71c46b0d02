"""The modal reader: firmware-like state tracking, checked by hand and against independent readers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gcodemag.gcode.lexer import lex
from gcodemag.gcode.moves import Kind
from gcodemag.gcode.reader import GcodeReader

from .oracle import CORPUS, SAMPLES


def read(text, **kw):
    r = GcodeReader(**kw)
    return r, r.read_chunk(text.splitlines(keepends=True)).moves


def test_modes_by_hand():
    text = """G21
G90
M83
G1 X10 Y0 Z0.2 F1200
G1 X20 E1.5
G91
G1 X-5 Y5 E0.5
G90
M83
G92 X0 Y0
G1 X1 Y1 E0.25
G20
G1 X1 E0.1
G21
G10
G11
G1 E-1
G1 E1
G1 X3 E-0.2
G28 X
"""
    # (Marlin 2: the G90 cleared the first M83, so the file says M83 again; see test_emode.py)
    r, m = read(text)
    kinds = [Kind.NAMES[k] for k in m["kind"]]
    assert kinds == ["travel", "extrude", "extrude", "extrude", "extrude", "fw_retract",
                     "fw_unretract", "retract", "unretract", "wipe", "home"]
    assert m["x1"][1] == 20 and m["e_mm"][1] == 1.5
    assert (m["x1"][2], m["y1"][2]) == (15, 5)
    # G92 X0 Y0 at machine (15, 5): logical (1, 1) is machine (16, 6)
    assert (m["x1"][3], m["y1"][3]) == (16, 6)
    assert m["x1"][4] == pytest.approx(15 + 25.4) and m["e_mm"][4] == pytest.approx(2.54)
    assert m["feed_mm_s"][1] == 20.0
    assert m["x1"][-1] == 0.0  # homed X: machine 0, offset cleared


def test_g90_sets_e_mode_on_marlin_not_on_rrf():
    text = "G91\nG1 X1 E1\nG1 X2 E1\n"
    _, m = read(text)
    assert list(m["e_mm"]) == [1, 1]  # G91 made E relative too (Marlin)
    _, m = read("M82\n" + text)
    assert list(m["e_mm"]) == [1, 1]  # a later G91 overrides M82 on Marlin 2 (issue 11)
    _, m = read("M82\n" + text, firmware="klipper")
    assert list(m["e_mm"]) == [1, 1]  # and on Klipper
    _, m = read(text, firmware="reprapfirmware")
    assert list(m["e_mm"]) == [1, 0]  # RepRapFirmware: G91 never touches E


def test_arcs_ij_and_r():
    _, m = read("G1 X10 Y0\nG3 X0 Y10 I-10 J0 E1\nG2 X10 Y0 R10 E2\n")
    assert (m["cx"][1], m["cy"][1]) == (0, 0) and m["arc"][1] == 3
    assert math.hypot(m["cx"][2] - 0, m["cy"][2] - 10) == pytest.approx(10)
    assert math.hypot(m["cx"][2] - 10, m["cy"][2] - 0) == pytest.approx(10)


def test_arc_radius_mismatch_is_an_error():
    from gcodemag.errors import ParseError
    with pytest.raises(ParseError, match="not on the arc's circle"):
        read("G1 X10 Y0\nG2 X0 Y3 I-10 J0 E1\n")


FILES = sorted(CORPUS.glob("*.gcode")) + sorted(SAMPLES.glob("*.gcode"))


@pytest.mark.parametrize("path", FILES, ids=[p.name for p in FILES])
def test_bulk_reader_equals_careful_reader(path):
    """The numpy path for plain lines gives exactly what the lexer path gives, on real files."""
    lines = path.read_text(encoding="utf-8", errors="surrogateescape").splitlines(keepends=True)
    fast = GcodeReader()
    slow = GcodeReader()
    slow.vectorised = False
    a = np.concatenate([fast.read_chunk(lines[k:k + 5000]).moves for k in range(0, len(lines), 5000)])
    b = np.concatenate([slow.read_chunk(lines[k:k + 5000]).moves for k in range(0, len(lines), 5000)])
    assert len(a) == len(b)
    for name in a.dtype.names:
        assert np.array_equal(a[name], b[name]), name


def _read_both(text: str, chunk: int = 7):
    """(moves, error text) of the bulk and the careful reader, fed ``chunk`` lines at a time."""
    lines = text.splitlines(keepends=True)
    out = []
    for vectorised in (True, False):
        r = GcodeReader(firmware="klipper")
        r.vectorised = vectorised
        moves, err = [], None
        try:
            for k in range(0, len(lines), chunk):
                moves.append(r.read_chunk(lines[k:k + chunk]).moves)
        except Exception as e:  # noqa: BLE001 - the two paths must fail alike
            err = f"{type(e).__name__}: {e}"
        out.append((np.concatenate(moves) if moves else None, err, r.pos, r.motion, r.feed_mm_s))
    return out


def test_bulk_arcs_equal_careful_arcs():
    """G2/G3 lines are read in bulk too: random I/J arcs (partial and full circles, helical, with
    comments, after G92 offsets, in both E modes) give what the lexer path gives, field by field."""
    rng = np.random.default_rng(15)
    text = ["G90", "M83", "G1 X0 Y0 Z0.2 F3000"]
    x = y = 0.0
    for k in range(400):
        if k % 97 == 50:  # a G92 offset: the logical position is the one given
            x, y = round(rng.uniform(-5, 5), 3), round(rng.uniform(-5, 5), 3)
            text.append(f"G92 X{x:.3f} Y{y:.3f}")
        if k % 131 == 70:
            text.append("M82" if k % 2 else "M83")
        cx, cy = x + rng.uniform(-20, 20), y + rng.uniform(-20, 20)
        r = math.hypot(x - cx, y - cy)
        a = math.atan2(y - cy, x - cx) + rng.choice([0.0, rng.uniform(-6, 6)])
        nx, ny = round(cx + r * math.cos(a), 3), round(cy + r * math.sin(a), 3)
        words = [rng.choice(["G2", "G3"]), f"X{nx:.3f}", f"Y{ny:.3f}", f"I{cx - x:.3f}", f"J{cy - y:.3f}"]
        if rng.random() < 0.3:
            words.append(f"Z{0.2 + 0.01 * k:.2f}")
        if rng.random() < 0.8:
            words.append(f"E{rng.uniform(-0.1, 1):.4f}")
        if rng.random() < 0.2:
            words.append(f"F{rng.integers(600, 6000)}")
        line = " ".join(words) + (" ; arc" if rng.random() < 0.1 else "")
        text += [line, f"G1 X{nx:.3f} Y{ny:.3f} E0.1"]
        x, y = nx, ny
    (a, err_a, *state_a), (b, err_b, *state_b) = _read_both("\n".join(text) + "\n")
    assert err_a is None and err_b is None
    arc = a["arc"] != 0
    assert arc.sum() == 400
    for name in a.dtype.names:
        # A straight move's centre is no centre: the careful path leaves the G92 offset there.
        keep = arc if name in ("cx", "cy") else slice(None)
        assert np.array_equal(a[name][keep], b[name][keep]), name
    assert state_a == state_b


@pytest.mark.parametrize("arc, message", [
    ("G2 X11 Y0 I0 J0 E1", "zero I/J centre offset"),
    ("G2 X11 Y0 E1", "needs I/J or R"),
    ("G2 X11.06 Y0 I5 J0", "not on the arc's circle"),      # radius 5.06 against 5: refused
    ("G2 X11.05 Y0 I5 J0", None),                           # within the 0.05 mm (+ 1e-6 |cx|)
    ("G2 X11.050006 Y0 I5 J0", "?"),                        # on the bound: both paths alike
    ("G2 X11 Y0 I5 J0 P2", None),                           # P: read line by line
    ("G3 X11 Y0 I5 J0 ; comment", None),                   # a commented arc: in the run too
    ("G3 X11 Y0 I5 J0 E1e-1", None),                        # an exponent: line by line
    ("G2 X1 Y0 I2000000 J0", "move out of range"),           # the centre is 2 km away
])
def test_bulk_arcs_refused_like_careful_arcs(arc, message):
    text = f"G90\nG1 X0 Y0 Z0.2 F600\nG1 X1 Y0 E1\n{arc}\nG1 X5 Y5 E1\n"
    (a, err_a, *state_a), (b, err_b, *state_b) = _read_both(text, chunk=10)
    assert err_a == err_b
    assert (err_a is None) if message is None else (message == "?" or message in err_a), err_a
    if err_a is None:
        for name in a.dtype.names:
            assert np.array_equal(a[name], b[name]), name
        assert state_a == state_b


ORACLE_FILES = [p for p in FILES if "fullcontrol" not in p.name][:6]  # FullControl: E on every move


@pytest.mark.parametrize("path", ORACLE_FILES, ids=[p.name for p in ORACLE_FILES])
def test_lexer_matches_pygcode(path):
    """pygcode as an independent oracle for the words of motion lines (it knows no E axis)."""
    pygcode = pytest.importorskip("pygcode")
    n = 0
    for raw in path.read_text().splitlines()[:4000]:
        code = raw.split(";", 1)[0].strip()
        if not code.startswith(("G0 ", "G1 ", "G2 ", "G3 ")) or "E" in code:
            continue
        ours = lex(raw).words
        line = pygcode.Line(code)
        theirs = {w.letter: float(w.value) for w in line.block.words if w.letter != "G"}
        assert {k: float(v) for k, v in ours.items()} == theirs, raw
        n += 1
    assert n > 50


@pytest.mark.parametrize("name,map_name", [("prusaslicer_bar.gcode", "bar-snns.toml"),
                                           ("cura_capsule.gcode", "capsule-nssnnssn.toml"),
                                           ("prusaslicer_capsule_relE.gcode", "capsule-nssn-snns.toml")])
def test_bulk_reader_on_processed_files(tmp_path, name, map_name):
    """Processed files interleave coil commands and commented split pieces with the moves."""
    import gcodemag
    out = tmp_path / "o.gcode"
    gcodemag.process(str(SAMPLES / name), str(SAMPLES / map_name), output=str(out),
                     annotate_moves=True)
    lines = out.read_text().splitlines(keepends=True)
    fast, slow = GcodeReader(), GcodeReader()
    slow.vectorised = False
    ca, cb = fast.read_chunk(lines), slow.read_chunk(lines)
    for name_ in ca.moves.dtype.names:
        assert np.array_equal(ca.moves[name_], cb.moves[name_]), name_
    assert [e[:2] for e in ca.events] == [e[:2] for e in cb.events]
