"""G90/G91/M82/M83 and the E mode, per firmware (issue 11, item 5).

The expectations in TABLE are worked out by hand from the firmware sources (see
:class:`gcodemag.gcode.modes.EMode` for the files): Marlin 2 lets the later of G90/G91 and M82/M83
decide, Klipper makes E relative when either G91 or M83 is in force, RepRapFirmware only listens to
M82/M83. Each sequence is followed by two moves ``G1 X1 E1`` / ``G1 X2 E1``: if E is relative the
second one extrudes 1 mm, if absolute it extrudes nothing (E stays at 1).
"""

from __future__ import annotations

import itertools
import pathlib
import sys

import pytest

import gcodemag
from gcodemag.gcode.modes import EMode
from gcodemag.gcode.reader import GcodeReader

R, A = "rel", "abs"

#: sequence -> (marlin, klipper, reprapfirmware), by hand.
TABLE = {
    "": (A, A, A),
    "G90": (A, A, A),
    "G91": (R, R, A),
    "M82": (A, A, A),
    "M83": (R, R, R),
    "G90 G90": (A, A, A),
    "G90 G91": (R, R, A),
    "G90 M82": (A, A, A),
    "G90 M83": (R, R, R),
    "G91 G90": (A, A, A),
    "G91 G91": (R, R, A),
    "G91 M82": (A, R, A),   # Klipper: G91 still in force; Marlin: M82 sets E_MODE_ABS
    "G91 M83": (R, R, R),
    "M82 G90": (A, A, A),
    "M82 G91": (R, R, A),   # the issue's case: Marlin and Klipper make E relative
    "M82 M82": (A, A, A),
    "M82 M83": (R, R, R),
    "M83 G90": (A, R, R),   # Marlin: G90 clears E_MODE_REL; Klipper keeps absolute_extrude False
    "M83 G91": (R, R, R),
    "M83 M82": (A, A, A),
    "M83 M83": (R, R, R),
    # longer ones a slicer's start/end scripts make
    "M82 G91 G90": (A, A, A),          # Cura's end script between its M82s
    "M83 G91 G90": (A, R, R),          # relative-E file whose start script lifts Z with G91/G90
    "G91 M82 G90": (A, A, A),
    "G91 M83 G90": (A, R, R),          # golden arc_rel.gcode: E absolute again on Marlin
    "G90 M83 G91 M82": (A, R, A),
    "M83 G91 M82 G90": (A, A, A),
    "M82 G91 M83 G90": (A, R, R),
}

FIRMWARES = ("marlin", "klipper", "reprapfirmware")
MOVES = "G1 X1 E1\nG1 X2 E1\n"


def _second_move_e(seq: str, firmware: str) -> float:
    text = "".join(c + "\n" for c in seq.split()) + MOVES
    r = GcodeReader(firmware=firmware)
    m = r.read_chunk(text.splitlines(keepends=True)).moves
    assert len(m) == 2
    if r.rel_xyz:  # G91: the moves went X1 then X+2; the first one always extrudes 1
        assert (m["x1"][0], m["x1"][1]) == (1, 3)
    else:
        assert (m["x1"][0], m["x1"][1]) == (1, 2)
    assert m["e_mm"][0] == 1
    return float(m["e_mm"][1])


@pytest.mark.parametrize("seq", list(TABLE))
@pytest.mark.parametrize("k", range(3))
def test_e_mode_by_hand(seq, k):
    firmware = FIRMWARES[k]
    expect = TABLE[seq][k]
    assert _second_move_e(seq, firmware) == (1.0 if expect == R else 0.0), (seq, firmware)


@pytest.mark.parametrize("vectorised", [True, False])
def test_bulk_and_careful_paths_agree(vectorised, monkeypatch):
    """Plain motion lines are parsed in bulk; the modes must be the same on both paths."""
    monkeypatch.setattr(GcodeReader, "vectorised", vectorised)
    for seq, expect in TABLE.items():
        for fw, e in zip(FIRMWARES, expect):
            assert _second_move_e(seq, fw) == (1.0 if e == R else 0.0)


@pytest.mark.parametrize("perm", list(itertools.permutations(["G90", "G91", "M82", "M83"])))
def test_all_orders_of_the_four(perm):
    """Every order of the four commands. Each appears once, so by the rules above: Marlin follows
    the last one; Klipper is relative if G91 comes after G90 or M83 after M82; RRF if M83 comes
    after M82."""
    seq = " ".join(perm)
    last = perm[-1]
    marlin = R if last in ("G91", "M83") else A
    after = lambda a, b: perm.index(a) > perm.index(b)  # noqa: E731
    klipper = R if after("G91", "G90") or after("M83", "M82") else A
    rrf = R if after("M83", "M82") else A
    for fw, e in zip(FIRMWARES, (marlin, klipper, rrf)):
        assert _second_move_e(seq, fw) == (1.0 if e == R else 0.0), (seq, fw)


def test_old_keyword_still_means_reprapfirmware():
    assert GcodeReader(g90_sets_e=False).firmware == "reprapfirmware"
    assert GcodeReader().firmware == "marlin"
    with pytest.raises(ValueError):
        EMode("grbl")


def test_profile_firmware_reaches_the_processor():
    """The split of a move after ``M82`` ``G91`` (issue 11, item 5): on Marlin and Klipper the pieces
    are relative E that add up to the move's E; on RepRapFirmware absolute E interpolated."""
    pmap = gcodemag.parse_pole_map('version = 1\ndefault = "S"\n[[region]]\nname = "half"\n'
                                   'box = { min = [0, -1, -1], max = [5, 1, 1] }\npolarity = "N"\n')
    from gcodemag.process import process_lines
    from gcodemag.process_options import ProcessOptions
    from gcodemag.profiles import load_profile
    text = "G90\nM82\nG1 X0 Y0 Z0.2\nG1 X2 E2\nG91\nG1 X6 E3\nG90\n"
    for name, pieces in (("sandraw-s180", ["E1.5", "E1.5"]), ("klipper", ["E1.5", "E1.5"]),
                         ("reprapfirmware", ["E2.5", "E3"])):
        it, proc = process_lines(text.splitlines(keepends=True), pmap, load_profile(name),
                                 ProcessOptions(header="x"))
        out = "".join(it).splitlines()
        split = [ln for ln in out if "gcodemag-split" in ln]
        assert [ln.split()[2] for ln in split] == pieces, (name, split)
        # the coil goes off after the split move (the last extrusion), before G90
        assert out[-1] == "G90" and out[-2].split(";")[0].strip() in (
            "M5", "SET_PIN PIN=coil_enable VALUE=0", "M42 P1 S0"), (name, out)


# -- Klipper's own gcode_move, run on the same sequences ---------------------------------------------

#: The project's reference copy of Klipper: ../shared/ beside the checkout (as CI lays it out).
KLIPPER = pathlib.Path(__file__).resolve().parents[2].parent / "shared" / "klipper" / "klipper" / "klippy" / "extras"


class _Fake:
    """Just enough of Klipper's printer, config and gcode objects to construct GCodeMove."""

    def __init__(self):
        self.commands = {}

    # config / printer
    def get_printer(self):
        return self

    def lookup_object(self, name, default=None):
        return self

    def register_event_handler(self, *a):
        pass

    # gcode
    def register_command(self, cmd, func, *a, **k):
        self.commands[cmd] = func

    Coord = tuple


class _Cmd:
    def __init__(self, line):
        words = line.split()
        self.params = {w[0]: w[1:] for w in words[1:]}
        self.line = line

    def get_command_parameters(self):
        return self.params

    def get_commandline(self):
        return self.line

    def error(self, msg):
        return RuntimeError(msg)


def _klipper_second_move_e(seq: str) -> float:
    sys.path.insert(0, str(KLIPPER))
    try:
        import gcode_move  # Klipper's module, unmodified
    finally:
        sys.path.pop(0)
    fake = _Fake()
    gm = gcode_move.GCodeMove(fake)
    positions = []
    gm.move_with_transform = lambda pos, speed: positions.append(list(pos))
    for line in seq.split() + MOVES.splitlines():
        fake.commands[line.split()[0]](_Cmd(line))
    return positions[1][3] - positions[0][3]


@pytest.mark.skipif(not (KLIPPER / "gcode_move.py").exists(), reason="no Klipper copy in ../shared/klipper beside the checkout")
@pytest.mark.parametrize("seq", list(TABLE))
def test_klipper_gcode_move_agrees(seq):
    """Klipper's own ``GCodeMove`` (cmd_G90/G91/M82/M83/G1) gives the E the table and the reader
    give for Klipper."""
    expect = 1.0 if TABLE[seq][1] == R else 0.0
    assert _klipper_second_move_e(seq) == expect
    assert _second_move_e(seq, "klipper") == expect


@pytest.mark.parametrize("profile", ["sandraw-s180", "marlin-m42", "klipper"])
def test_issue_reproducer_no_extrusion_after_the_final_off(profile):
    """Issue 11, item 5: after ``M82`` then ``G91`` the firmware reads E as relative; the old reader
    kept it absolute, took ``E0.5`` after ``E5`` for wipes, and put the final coil-off before two
    moves that the printer extrudes."""
    from gcodemag.process import process_lines
    from gcodemag.process_options import ProcessOptions
    from gcodemag.profiles import load_profile
    pmap = gcodemag.parse_pole_map('version = 1\n[[region]]\nname = "all"\neverywhere = true\n'
                                   'polarity = "N"\n')
    text = "M82\nG1 X0 Y0 Z0.2\nG1 X10 E5\nG91\nG1 X1 E0.5\nG1 X1 E0.5\nG90\n"
    it, proc = process_lines(text.splitlines(keepends=True), pmap, load_profile(profile),
                             ProcessOptions(header="x"))
    out = "".join(it).splitlines()
    assert proc.summary.extrusion_moves == 3
    last_ext = max(i for i, ln in enumerate(out) if ln.startswith("G1 X1 E0.5"))
    assert out[last_ext + 1].endswith("; gcodemag: after the last extrusion")
