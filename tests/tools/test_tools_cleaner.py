"""ToolChangeCleaner: what a second extruder would need is removed; the part's moves are untouched."""

from __future__ import annotations

import re

import numpy as np
import pytest

from gcodemag.errors import InputError
from gcodemag.gcode.marks import is_marked
from gcodemag.toolchange.cleaner import ToolChangeCleaner

from tools_toolpath import TWO_TOOL, Kind, read_moves, sample_lines

_MOVE_COLUMNS = ("x0", "y0", "z0", "x1", "y1", "z1", "e_mm", "feed_mm_s", "tool")
_TEMP_FOR_TOOL = re.compile(r"^M10[49] .*T(\d)")


def clean(lines, tools=(0, 1)):
    c = ToolChangeCleaner(file="<test>", tools=set(tools))
    return list(c.run(lines)), c.report


def extrusions(lines):
    moves, _ = read_moves(lines)
    return moves[moves["kind"] == Kind.EXTRUDE]


def unbalanced_gaps(lines):
    """(line, net E) of every stretch between two extrusions whose filament moves do not cancel."""
    moves, _ = read_moves(lines)
    ext = np.nonzero(moves["kind"] == Kind.EXTRUDE)[0]
    out = []
    for a, b in zip(ext[:-1], ext[1:]):
        net = float(moves["e_mm"][a + 1:b].sum())
        if abs(net) > 1e-4:
            out.append((int(moves["line"][a]), round(net, 4)))
    return out


@pytest.fixture(scope="module", params=TWO_TOOL)
def cleaned(request):
    lines = sample_lines(request.param)
    out, report = clean(lines)
    return request.param, lines, out, report


def test_part_geometry_e_and_feed_intact(cleaned):
    _, lines, out, _ = cleaned
    before, after = extrusions(lines), extrusions(out)
    assert len(before) == len(after) > 500
    for col in _MOVE_COLUMNS:
        np.testing.assert_allclose(after[col], before[col], rtol=0, atol=1e-9, err_msg=col)


def test_filament_balances_at_every_change(cleaned):
    # On one extruder the filament moves between two extrusions cancel; the slicer's far retraction
    # at the first change to a new tool does not (net -10 mm PrusaSlicer, -20 mm Cura).
    _, lines, out, _ = cleaned
    assert len(unbalanced_gaps(lines)) == 1
    assert unbalanced_gaps(out) == []


def test_tool_lines_kept_and_foreign_temperatures_gone(cleaned):
    _, lines, out, report = cleaned
    t_lines = [raw for raw in lines if re.match(r"T\d\s*$", raw)]
    assert [raw for raw in out if re.match(r"T\d\s*$", raw)] == t_lines
    assert report.tool_changes == len(t_lines) - 1
    # T1 never prints on its own nozzle, and T0's standby (Cura's M104 T0 S0) never reaches it.
    assert [raw for raw in out if _TEMP_FOR_TOOL.match(raw)] == []


def test_inserted_lines_are_marked(cleaned):
    _, lines, out, report = cleaned
    original = set(lines)
    new = [raw for raw in out if raw not in original]
    assert len(new) == report.lines_inserted
    assert all(is_marked(raw) and "; gcodemag: " in raw for raw in new)
    assert len(out) == len(lines) - report.lines_removed + report.lines_inserted


def test_blocks_name_their_lines(cleaned):
    _, lines, _, report = cleaned
    assert report.blocks
    for b in report.blocks:
        assert 1 <= b.first_line <= b.last_line <= len(lines)
        assert lines[b.first_line - 1].strip().startswith(b.excerpt.split(" | ")[0][:20])
        assert b.action in ("removed", "shortened", "rewritten")


def test_cleaning_is_stable(cleaned):
    _, _, out, _ = cleaned
    again, report = clean(out)
    assert again == out
    assert report.blocks == []


# What was removed from each real sample (seen in the files, see samples/README.md).
EXPECTED = {
    "prusaslicer_bar_2tool": {"tool-change retraction": 10, "tool-change prime": 9,
                              "tool-change comment": 20},
    "prusaslicer_capsule_2tool": {"tool-change retraction": 1, "tool-change comment": 2},
    "cura_bar_2tool": {"temperature for T1, a tool this one-nozzle printer does not have": 4,
                       "tool-change retraction": 10, "tool-change prime": 9},
    "cura_capsule_2tool": {"temperature for T1, a tool this one-nozzle printer does not have": 3,
                           "temperature of T0 while T1 prints": 1,
                           "tool-change retraction": 2},
}


def test_removed_blocks_per_sample(cleaned):
    name, lines, _, report = cleaned
    assert report.counts() == EXPECTED[name]
    assert report.warnings == []
    assert not report.wipe_tower


def test_prusaslicer_change_back_is_cut_to_an_ordinary_retraction():
    lines = sample_lines("prusaslicer_bar_2tool")
    out, report = clean(lines)
    first, second = report.blocks[0], report.blocks[3]
    # First change, to a tool never used: the far retraction goes; the new tool's own 1 mm
    # retract/unretract stay.
    assert (first.first_line, first.action, first.e_mm) == (150, "removed", -10.0)
    assert lines[149].startswith("G1 E-6.33115")
    # Change back to T0, parked 10 mm retracted: -10 / +10 become -1 / +1 (a G92 before each).
    assert (second.first_line, second.action, second.e_mm) == (301, "shortened", -9.0)
    k = out.index(lines[300])
    assert out[k - 1].startswith("G92 E-5.509 ; gcodemag: tool-change retraction")


def test_cura_standby_of_the_real_nozzle_removed():
    lines = sample_lines("cura_capsule_2tool")
    _, report = clean(lines)
    standby = [b for b in report.blocks if b.excerpt == "M104 T0 S0"]
    assert [b.first_line for b in standby] == [14123]
    assert "T0 is the printing nozzle; this would switch it off" in standby[0].reason


def test_temperature_for_the_printing_tool_is_rewritten():
    lines = ["M83\n", "T1\n", "M104 T1 S210\n", "M109 T0 S200\n", "G1 X1 E1\n"]
    out, report = clean(lines)
    assert out == ["M83\n", "T1\n", "M104 S210 ; gcodemag: was 'M104 T1 S210'\n", "G1 X1 E1\n"]
    assert [b.action for b in report.blocks] == ["rewritten", "removed"]


def test_before_the_first_tool_line_the_first_tool_prints():
    # PrusaSlicer starting on extruder 2 heats T1 before selecting it: that is the nozzle's heat.
    lines = ["M104 T1 S200\n", "M104 T0 S0\n", "T1\n", "G1 X1 E1\n"]
    out, _ = clean(lines)
    assert out[0].startswith("M104 S200 ; gcodemag:")
    assert out[1:] == ["T1\n", "G1 X1 E1\n"]


RELATIVE_E = """G90
M83
T0
;TYPE:Perimeter
G1 X10 Y0 E1 F1200
G1 E-1 F2100
G1 X10 Y10 F9000
G1 E1 F2100
G1 X20 Y10 E1 F1200
G1 E-10 F2100
T1
G1 E-1
G1 X30 Y10 F9000
G1 E1
G1 X40 Y10 E1 F1200
G1 E-10 F2100
T0
G1 X50 Y10 F9000
G1 E10 F2100
G1 X60 Y10 E1 F1200
"""


def test_relative_e_change_back_is_rewritten():
    lines = RELATIVE_E.splitlines(keepends=True)
    out, report = clean(lines)
    assert "G1 E-1 F2100 ; gcodemag: tool-change retraction (-10 mm cut to -1 mm)\n" in out
    assert "G1 E1 F2100 ; gcodemag: tool-change prime (+10 mm cut to +1 mm)\n" in out
    assert "G1 E-10 F2100\n" not in out
    assert unbalanced_gaps(out) == []
    for col in _MOVE_COLUMNS:
        np.testing.assert_allclose(extrusions(out)[col], extrusions(lines)[col], atol=1e-9)


def test_processed_file_is_refused():
    with pytest.raises(InputError) as exc:
        clean(["; gcodemag-processed by gcodemag 0.1.0\n", "G1 X1 E1\n"])
    assert "slicer's original" in str(exc.value)


def test_change_after_the_last_extrusion_leaves_the_end_code_alone():
    # ... and every heater switched off at the end stays switched off (T0 is the nozzle; T1's S0 is
    # sent to it too), while a standby temperature there still goes.
    lines = ["M83\n", "T0\n", "G1 X10 E1 F1200\n", "G1 E-10 F2100\n", "T1\n", "M104 T0 S150\n",
             "G1 E-2 ; end code\n", "M104 T0 S0\n", "M104 T1 S0\n"]
    out, report = clean(lines)
    assert out == lines[:5] + [lines[6], lines[7], "M104 S0 ; gcodemag: was 'M104 T1 S0'\n"]
    assert report.tool_changes == 1


# -- random slices: whatever is removed, the extrusions stay exactly as sliced ------------------------

from hypothesis import example, given, settings, strategies as st  # noqa: E402

_STEP = st.one_of(
    st.tuples(st.just("extrude"), st.integers(0, 40), st.integers(0, 40)),
    st.tuples(st.just("travel"), st.integers(0, 40), st.integers(0, 40)),
    st.tuples(st.just("z"), st.integers(1, 5), st.just(0)),
    st.tuples(st.just("retract"), st.integers(1, 20), st.just(0)),
    st.tuples(st.just("prime"), st.integers(1, 20), st.just(0)),
    st.tuples(st.just("tool"), st.integers(0, 2), st.just(0)),
    st.tuples(st.just("temp"), st.integers(0, 2), st.sampled_from([0, 150, 200])),
    st.tuples(st.just("tower"), st.integers(0, 2), st.integers(1, 3)),
    st.tuples(st.just("g92"), st.just(0), st.just(0)),
)


def _slice(steps, relative_e):
    lines = ["M83\n" if relative_e else "M82\n", "G90\n", "G92 E0\n", "T0\n"]
    e = 0.0

    def emove(de, extra=""):
        nonlocal e
        e += de
        return f"G1 {extra}E{de if relative_e else e:.5f}\n".replace("  ", " ")

    for kind, a, b in steps:
        if kind == "extrude":
            lines.append(emove(0.5, f"X{a} Y{b} "))
        elif kind == "travel":
            lines.append(f"G1 X{a} Y{b} F9000\n")
        elif kind == "z":
            lines.append(f"G1 Z{a * 0.2:.1f}\n")
        elif kind == "retract":
            lines.append(emove(-a * 0.5, "F2100 "))
        elif kind == "prime":
            lines.append(emove(a * 0.5))
        elif kind == "tool":
            lines.append(f"T{a}\n")
        elif kind == "temp":
            lines.append(f"M104 T{a} S{b}\n")
        elif kind == "tower":
            lines += [";TYPE:Wipe tower\n", "G1 X170 Y170 F9000\n", emove(1.0, "X180 "), f"T{a}\n",
                      emove(-b), emove(b + 1.0, "X170 Y171 "), "G1 Z3\n", ";TYPE:Perimeter\n"]
        elif kind == "g92":
            lines.append("G92 E0\n")
            e = 0.0
    return lines


@settings(max_examples=80, deadline=None)
@given(steps=st.lists(_STEP, min_size=1, max_size=40), relative_e=st.booleans())
@example(steps=[("travel", 1, 0), ("extrude", 1, 0), ("tower", 0, 1)], relative_e=False)  # an
# unretract naming the spot it is at, after a travel the cleaner removes
def test_random_slices_keep_their_extrusions(steps, relative_e):
    lines = _slice(steps, relative_e)
    out, report = clean(lines, tools=(0, 1, 2))
    orig, features = read_moves(lines)
    tower = [k for k, f in enumerate(features) if f == "Wipe tower"]
    expected = orig[(orig["kind"] == Kind.EXTRUDE) & ~np.isin(orig["feature"], tower)]
    got = extrusions(out)
    assert len(got) == len(expected)
    for col in ("x0", "y0", "z0", "x1", "y1", "z1", "e_mm", "feed_mm_s"):
        np.testing.assert_allclose(got[col], expected[col], atol=1e-6, err_msg=col)
    assert [raw for raw in out if raw[:1] == "T"] == [raw for raw in lines if raw[:1] == "T"]
    assert clean(out, tools=(0, 1, 2))[0] == out


def test_crlf_files_stay_crlf():
    lines = [raw.rstrip("\n") + "\r\n" for raw in sample_lines("cura_bar_2tool")]
    out, report = clean(lines)
    assert report.lines_inserted > 0 and all(raw.endswith("\r\n") for raw in out)
    assert unbalanced_gaps(out) == []
    rel = [raw + "\r\n" for raw in RELATIVE_E.splitlines()]
    assert all(raw.endswith("\r\n") for raw in clean(rel)[0])
