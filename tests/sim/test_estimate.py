"""Time estimates against PrusaSlicer's own (`; estimated printing time (normal mode) =`), within 1 %
(issue 13) on every PrusaSlicer sample, whose machine limits are in the file.

PrusaSlicer's estimate gives no time to G10/G11 (GCodeProcessor::process_G10/process_G11 only mark a
retraction for the viewer), while the firmware moves the extruder: on the firmware-retraction sample
the comparison leaves out the check's own G10/G11 moves (35 of them, about 2 s of 116 s)."""

import re

import pytest

from gcodemag.gcode.moves import Kind
from gcodemag.files.inputs import read_text_lines
from gcodemag.sim import simulate

from .conftest import SAMPLES

CASES = [
    ("prusaslicer_bar", "sandraw-s180"),
    ("prusaslicer_capsule", "sandraw-s180"),
    ("prusaslicer_capsule_relE", "sandraw-s180"),
    ("prusaslicer_capsule_vase", "sandraw-s180"),
    ("prusaslicer_bar_fwretract", "sandraw-s180"),
    ("prusaslicer_bar_2tool", "sandraw-s180"),
    ("prusaslicer_capsule_2tool", "sandraw-s180"),
    ("prusaslicer_bar_reprap", "reprapfirmware"),
]


def _prusa_estimate_s(lines):
    for raw in reversed(lines):
        if raw.startswith("; estimated printing time (normal mode) ="):
            text = raw.split("=", 1)[1]
            return sum(int(v) * {"d": 86400, "h": 3600, "m": 60, "s": 1}[u]
                       for v, u in re.findall(r"(\d+)([dhms])", text))
    raise AssertionError("no estimate in the file")


@pytest.mark.parametrize("name,base", CASES)
def test_within_five_percent_of_prusaslicer(name, base, make_profile):
    # PrusaSlicer times G28 as a move to the origin at the current feedrate; home_time_s = 0 asks
    # for the same convention (the shipped profiles assume 15 s per homing instead).
    prof = make_profile("[planner]\nhome_time_s = 0\n", extends=base)
    lines = read_text_lines(str(SAMPLES / f"{name}.gcode"))
    assert any(raw.startswith("M201") for raw in lines)  # the limits are in the file
    res = simulate(lines, prof, file=name)
    mv = res.moves
    fw = (mv["kind"] == Kind.FW_RETRACT) | (mv["kind"] == Kind.FW_UNRETRACT)
    assert fw.any() == (name == "prusaslicer_bar_fwretract")
    ours = res.total_time_s - float((mv["t1_s"][fw] - mv["t0_s"][fw]).sum())
    theirs = _prusa_estimate_s(lines)
    # PrusaSlicer prints whole seconds: half a second of its rounding on top of the 1 %
    assert abs(ours - theirs) <= 0.01 * theirs + 0.5, (ours, theirs)


def test_layers_and_line_ranges_cover_the_print(make_profile):
    prof = make_profile("[planner]\nhome_time_s = 0\n")
    lines = read_text_lines(str(SAMPLES / "prusaslicer_bar.gcode"))
    r = simulate(lines, prof)
    assert len(r.layers) == 10
    assert [round(z, 3) for z, *_ in r.layers] == [round(0.2 * (k + 1), 3) for k in range(10)]
    for (z, a, b, t0, t1), nxt in zip(r.layers, r.layers[1:]):
        assert b + 1 == nxt[1] and t1 == pytest.approx(nxt[3]) and t0 <= t1
    ranges = r.line_ranges(100)
    assert ranges[0][0] == 1 and ranges[-1][1] == len(lines)
    assert ranges[-1][3] == pytest.approx(r.total_time_s)
    assert all(x[2] <= x[3] for x in ranges)
