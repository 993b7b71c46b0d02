"""The virtual printer's parts on their own: receive-side framing, command reading, move timing, faults.

Oracles: frames come from the host's own encoder (stream.protocol.format_numbered), times are worked
out by hand.
"""

from __future__ import annotations

import math

import pytest

from gcodemag.emulate import Faults
from gcodemag.emulate.faults import FaultInjector
from gcodemag.emulate.firmware import read_command
from gcodemag.emulate.framing import check_numbered, emergency_command, leading_n, unframe
from gcodemag.emulate.motion import MotionState
from gcodemag.emulate.records import new_counters
from gcodemag.stream.wire import format_numbered


def _wire(n: int, command: str) -> str:
    return format_numbered(n, command).decode().rstrip("\n")


@pytest.mark.parametrize("n,command", [(1, "G1 X10 Y5 E0.1"), (42, "M105"), (1000, "M3 S153"),
                                       (7, "SET_PIN PIN=coil VALUE=0.6")])
def test_a_host_frame_is_taken_with_its_number_and_command(n, command):
    framed = check_numbered(_wire(n, command), n - 1)
    assert (framed.error, framed.last_n, framed.n, framed.body) == (None, n, n, command)


def test_marlin_refuses_a_wrong_number_a_missing_checksum_and_a_changed_byte():
    wire = _wire(5, "G1 X10")
    assert check_numbered(wire, 3).error.startswith("Line Number is not Last Line Number+1")
    assert check_numbered(wire.split("*")[0], 4).error.startswith("No Checksum")
    assert check_numbered(wire.replace("X", "Y"), 4).error.startswith("checksum mismatch")


def test_m110_sets_the_number_from_its_own_n_word_whatever_came_before():
    framed = check_numbered(_wire(5, "M110 N0"), 41)
    assert (framed.error, framed.last_n, framed.n, framed.body) == (None, 0, 5, "M110 N0")


def test_unframed_text():
    assert unframe(" N3 G1 X1*12 ") == "G1 X1"
    assert unframe("G1 X1") == "G1 X1"
    assert unframe("M117 a*b") == "M117 a*b"  # no checksum after the star: text
    assert leading_n("N-1 M110") == -1 and leading_n("G1 N5") is None
    assert emergency_command(b"N12 m112*99") == "M112"


@pytest.mark.parametrize("command,expected", [
    ("g01 x1 y-.5 f600", ("G1", {"X": 1.0, "Y": -0.5, "F": 600.0})),
    ("G1 X10 (Y5 is a comment)", ("G1", {"X": 10.0})),
    ("G1 X1..2", ("G1", {})),            # the words do not read; the command does
    ("G28 X", ("G28", {})),              # an axis letter without a number
    ("M117 Hello 5", ("M117", {})),      # free text
    ("SET_PIN PIN=x VALUE=1", ("SET_PIN", {})),
    ("X10 Y5", ("", {"X": 10.0, "Y": 5.0})),
    ("55 G1 X10", ("", {})),
    ("T", ("", {})),
    ("M110 N-1", ("M110", {"N": -1.0})),
])
def test_read_command(command, expected):
    assert read_command(command) == expected


def test_moves_take_their_length_at_the_feed_rate():
    m = MotionState("marlin")
    assert m.move_time_s("G1", {"X": 30.0, "Y": 40.0, "F": 600.0}) == pytest.approx(5.0)  # 50 mm at 10 mm/s
    assert m.move_time_s("G1", {"X": 0.0, "Y": 0.0, "F": 0.0}) == pytest.approx(5.0)  # F0 ignored
    m.modes.command("G91")
    assert m.move_time_s("G1", {"Z": 2.0}) == pytest.approx(0.2)
    assert m.move_time_s("G1", {"E": -3.0}) == pytest.approx(0.3)  # E alone: the filament length


def test_arcs_take_their_swept_length():
    m = MotionState("marlin")  # from (0, 0) round the centre (10, 0) to (10, 10): a quarter clockwise
    assert m.move_time_s("G2", {"X": 10.0, "Y": 10.0, "I": 10.0, "F": 600.0}) == pytest.approx(
        2 * math.pi * 10 / 4 / 10)
    m.pos_mm.update(X=0.0, Y=0.0)
    assert m.move_time_s("G3", {"X": 10.0, "Y": 10.0, "I": 10.0}) == pytest.approx(2 * math.pi * 10 * 3 / 4 / 10)


def test_e_mode_follows_the_dialects_rule():
    # M83 then G90: Marlin's G90 makes E absolute again, Klipper keeps M83's relative E
    for dialect, second_s in (("marlin", 0.0), ("klipper", 0.5)):
        m = MotionState(dialect)
        m.modes.command("M83")
        m.modes.command("G90")
        assert m.move_time_s("G1", {"E": 5.0, "F": 600.0}) == pytest.approx(0.5)
        assert m.move_time_s("G1", {"E": 5.0}) == pytest.approx(second_s)


@pytest.mark.parametrize("leading", [False, True])
def test_corruption_changes_one_byte_and_spares_the_n_unless_asked(leading):
    counters = new_counters()
    faults = FaultInjector(Faults(corrupt_rate=1.0, corrupt_leading_n=leading), 11, counters)
    wire = _wire(123, "G1 X10 Y20 E0.5")
    hit_n = False
    for _ in range(300):
        out = faults.corrupt(wire)
        assert len(out) == len(wire) and sum(a != b for a, b in zip(out, wire)) == 1
        hit_n |= out[0] != "N"
    assert hit_n == leading
    assert counters["corrupted"] == 300


def test_listed_oks_are_lost_once_and_line_faults_named():
    faults = FaultInjector(Faults(lose_ok_lines=frozenset({4}), reset_at_line=7, hang_at_line=9,
                                  error_at_line=3), 0, new_counters())
    assert [faults.loses_ok(i) for i in (3, 4, 4, 5)] == [False, True, False, False]
    assert [faults.on_take(i) for i in (None, 6, 7, 9)] == [None, None, "reset", "hang"]
    assert faults.error_after(3, "marlin") == ("Error:Printer halted. kill() called!", True)
    assert faults.error_after(3, "klipper")[1] is False and faults.error_after(2, "marlin") is None
