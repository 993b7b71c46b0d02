"""Placement on processed files: exact when correct; a removed or late toggle is caught precisely."""

import numpy as np
import pytest

import gcodemag
from gcodemag.gcode.moves import Kind
from gcodemag.files.inputs import read_text_lines
from gcodemag.polemap import load_pole_map
from gcodemag.profiles import load_profile
from gcodemag.sim import simulate

from .conftest import SAMPLES

BAR_MAP = SAMPLES / "bar-snns.toml"


#: These assume the processed bar is exact; its top layer (z = 2, the box's max) is not, by the
#: splitter's face bug (issue 10), which check now sees.


@pytest.fixture(scope="module")
def bar_processed(tmp_path_factory):
    out = tmp_path_factory.mktemp("bar") / "bar.mag.gcode"
    gcodemag.process(str(SAMPLES / "prusaslicer_bar.gcode"), str(BAR_MAP), output=str(out))
    return read_text_lines(str(out))


def _coil_lines(lines):
    return [i for i, raw in enumerate(lines) if raw.startswith(("M3 ", "M4 ", "M5"))]


def test_processed_file_is_exact(bar_processed):
    r = simulate(bar_processed, load_profile("sandraw-s180"), load_pole_map(BAR_MAP))
    s = r.summary
    assert s["fidelity_r"] == pytest.approx(1.0, abs=1e-12)
    assert s["misplaced_mm"] == pytest.approx(0.0, abs=1e-9)
    assert s["boundaries"]["count"] > 100 and s["boundaries"]["missing"] == 0
    assert s["boundaries"]["max_mm"] == pytest.approx(0.0, abs=1e-9)
    assert s["stops"] == len(_coil_lines(bar_processed)) and s["stops_time_added_s"] > 0
    ext = r.moves[r.moves["kind"] == Kind.EXTRUDE]
    assert (ext["realised"] == ext["target"]).all()
    assert s["undefined_mm"] > 0  # transition_mm after each switch


def test_unprocessed_file_is_all_off(make_profile):
    lines = read_text_lines(str(SAMPLES / "prusaslicer_bar.gcode"))
    r = simulate(lines, load_profile("sandraw-s180"), load_pole_map(BAR_MAP))
    s = r.summary
    assert s["toggles"] == 0 and s["realised_e_mm"]["N"] == 0 and s["realised_e_mm"]["S"] == 0
    off_share = s["target_e_mm"]["off"] / s["extruded_e_mm"]
    assert s["fidelity_r"] == pytest.approx(off_share, rel=1e-9)
    assert s["boundaries"]["landed"] == 0 and s["boundaries"]["missing"] == s["boundaries"]["count"]


def test_removed_toggle_is_caught_with_its_lines(bar_processed):
    prof, pmap = load_profile("sandraw-s180"), load_pole_map(BAR_MAP)
    good = simulate(bar_processed, prof, pmap)
    coil = _coil_lines(bar_processed)
    # A toggle in the middle of the print with a few extrusions before the next one.
    c = next(c for c, nxt in zip(coil[len(coil) // 2:], coil[len(coil) // 2 + 1:])
             if nxt - c > 4 and bar_processed[c].startswith("M4"))
    nxt = coil[coil.index(c) + 1]
    broken = bar_processed[:c] + bar_processed[c + 1:]
    r = simulate(broken, prof, pmap)
    m = good.moves
    hit = (m["kind"] == Kind.EXTRUDE) & (m["line"] > c + 1) & (m["line"] < nxt + 1)
    assert hit.sum() >= 2
    e_wrong = m["e_mm"][hit].sum()
    e_all = m["e_mm"][m["kind"] == Kind.EXTRUDE].sum()
    assert r.summary["fidelity_r"] == pytest.approx(1 - e_wrong / e_all, rel=1e-9)
    wrong_lines = set((m["line"][hit] - 1).tolist())  # one line fewer above them now
    bad = r.moves[r.moves["mismatch_mm"] > 0]
    assert set(bad["line"].tolist()) == wrong_lines
    assert {w["line"] for w in r.summary["worst_moves"]} <= wrong_lines
    # The boundary written there now lands elsewhere (or nowhere): the worst one is at that move.
    worst = r.summary["boundaries"]["worst"][0]
    assert worst["line"] == min(wrong_lines)
    assert worst["distance_mm"] is None or worst["distance_mm"] > 0


def test_toggle_one_move_late_is_caught_on_that_move(bar_processed):
    prof, pmap = load_profile("sandraw-s180"), load_pole_map(BAR_MAP)
    good = simulate(bar_processed, prof, pmap)
    coil = _coil_lines(bar_processed)
    c = next(c for c in coil[len(coil) // 2:]
             if bar_processed[c + 1].startswith("G1 X") and " E" in bar_processed[c + 1])
    late = list(bar_processed)
    late[c], late[c + 1] = late[c + 1], late[c]
    r = simulate(late, prof, pmap)
    move = good.moves[good.moves["line"] == c + 2][0]    # the extrusion right after the command
    bad = r.moves[r.moves["mismatch_mm"] > 0]
    assert bad["line"].tolist() == [c + 1]               # now one line earlier, before the command
    assert bad["mismatch_mm"][0] == pytest.approx(move["length_mm"])
    e_all = good.moves["e_mm"][good.moves["kind"] == Kind.EXTRUDE].sum()
    assert r.summary["fidelity_r"] == pytest.approx(1 - move["e_mm"] / e_all, rel=1e-9)
    assert r.summary["worst_moves"][0]["line"] == c + 1
    # The boundary now lands one move late: the distance is that move's length.
    assert r.summary["boundaries"]["max_mm"] == pytest.approx(move["length_mm"], rel=1e-6)


def test_arcs_are_classified_along_the_arc(make_profile):
    # A half circle from (90, 100) over the top to (110, 100): its chord runs along y = 100, the arc
    # reaches y = 110. Only the arc's top (y > 105) is in the S box; the chord never is.
    from gcodemag.polemap import parse_pole_map
    pmap = parse_pole_map('version = 1\nframe = "bed"\ndefault = "N"\n[[region]]\nname = "top"\n'
                          'box = { min = [0, 105, 0], max = [200, 200, 10] }\npolarity = "S"\n')
    lines = ["G21\n", "G90\n", "M83\n", "G1 X90 Y100 Z0.2 F6000\n", "M3 S255\n",
             "G2 X110 Y100 I10 J0 E1 F1200\n", "M5\n"]
    r = simulate(lines, load_profile("sandraw-s180"), pmap)
    k = int(np.nonzero(r.moves["kind"] == Kind.EXTRUDE)[0][0])
    pieces = r.splits[k]
    pols = [pmap.polarity_of[p[2]] for p in pieces]
    assert pols == ["N", "S", "N"]
    # y > 105 on the circle of radius 10 about (100, 100): from 30 to 150 degrees, 2/3 of the half
    # circle; the coil is N throughout, so that part is misplaced.
    assert pieces[1][1] - pieces[1][0] == pytest.approx(2 / 3, abs=1e-6)
    assert r.moves["length_mm"][k] == pytest.approx(10 * np.pi)
    assert r.summary["misplaced_mm"] == pytest.approx(r.moves["length_mm"][k] * 2 / 3, rel=1e-6)


def test_crlf_file_gives_the_same_answer(bar_processed):
    prof, pmap = load_profile("sandraw-s180"), load_pole_map(BAR_MAP)
    a = simulate(bar_processed, prof, pmap).summary
    b = simulate([raw.replace("\n", "\r\n") for raw in bar_processed], prof, pmap).summary
    for key in ("total_time_s", "fidelity_r", "toggles", "stops", "coil_peak_c", "misplaced_mm"):
        assert a[key] == b[key]


#: A box whose face sits half its on-boundary band (1e-9 mm) inside a G-code coordinate: the bead at
#: X10 lies in the band, so the box (and its stripes) holds it, as Box.contains says.
_BAND_MAP = """version = 1
frame = "bed"
default = "off"
[[region]]
name = "b"
box = { min = [0, 0, 0], max = [9.9999999995, 10, 2] }
stripes = { axis = "y", from = 0, to = 10, pattern = "SN" }
"""


def test_a_bead_in_a_faces_band_is_traced_across_its_stripes():
    """Found by the box-shortcut property test: the check listed a bead's regions by their nominal
    bounds, so this bead (outside them by 5e-10 mm, inside the closed box) met no region and kept its
    first point's domain: a file printing all of it S scored fidelity 1.00000."""
    from gcodemag.polemap import parse_pole_map
    pmap = parse_pole_map(_BAND_MAP)
    prof = load_profile("sandraw-s180")
    head = ["G21", "G90", "M83", "M5", "G1 Z1 F600", "G1 X10 Y2 F1200"]
    wrong = head + ["M4 S255", "G1 X10 Y8 E1", "M5"]
    s = simulate(wrong, prof, pmap).summary
    # by hand: y 2..5 is stripe S (correct), y 5..8 stripe N printed S: 3 of 6 mm wrong
    assert s["fidelity_r"] == pytest.approx(0.5, abs=1e-6)
    assert s["misplaced_mm"] == pytest.approx(3.0, abs=1e-6)
    right = head + ["M4 S255", "G1 X10 Y5 E0.5", "M3 S255", "G1 X10 Y8 E0.5", "M5"]
    assert simulate(right, prof, pmap).summary["misplaced_mm"] == pytest.approx(0.0, abs=1e-6)
