"""Input preparation (comments, layers) and coil-state tracking."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from gcodemag.errors import StreamError
from gcodemag.coil import CoilTracker, check_coil_commands
from gcodemag.stream.source import iter_commands, scan


@pytest.mark.parametrize("style", [
    [";LAYER_CHANGE", ";Z:0.2", "G1 X1", ";LAYER_CHANGE", ";Z:0.4", "G1 X2"],          # PrusaSlicer
    [";LAYER:0", "G1 X1", ";LAYER:1", "G1 X2"],                                         # Cura
    ["; CHANGE_LAYER", "; Z_HEIGHT: 0.2", "G1 X1", "; CHANGE_LAYER", "; Z_HEIGHT: 0.4", "G1 X2"],  # Orca
])
def test_layers_from_each_slicer(style):
    got = [(s.command, s.layer) for s in iter_commands(style)]
    assert got == [("G1 X1", 0), ("G1 X2", 1)]


def test_heights_and_indices_are_remembered_per_line():
    lines = ["; head", ";LAYER_CHANGE", ";Z:0.2", "G1 X1 ; a", "", "G1 X2", ";LAYER_CHANGE", ";Z:0.4", "G1 X3"]
    got = [(s.index, s.command, s.layer, s.z_mm) for s in iter_commands(lines)]
    assert got == [(3, "G1 X1", 0, 0.2), (5, "G1 X2", 0, 0.2), (8, "G1 X3", 1, 0.4)]


def test_both_layer_styles_together_count_once():
    lines = [";LAYER_CHANGE", ";LAYER:0", "G1 X1", ";LAYER_CHANGE", ";LAYER:1", "G1 X2"]
    assert [s.layer for s in iter_commands(lines)] == [0, 1]


def test_no_layer_comments_means_no_layer():
    assert [s.layer for s in iter_commands(["G1 X1", "G1 X2"])] == [None, None]


def test_a_generator_is_consumed_lazily():
    seen = []

    def gen():
        for i in range(3):
            seen.append(i)
            yield f"G1 X{i}"

    it = iter_commands(gen())
    next(it)
    assert seen == [0]


def test_bytes_end_counts_every_input_byte():
    lines = ["G1 X1\n", "; c\n", "G1 X22\n"]
    assert [s.bytes_end for s in iter_commands(lines)] == [6, 17]
    assert scan(lines).total_bytes == 17


def test_scan_reports_file_and_line_of_a_too_long_command():
    with pytest.raises(StreamError) as err:
        scan(["G1 X1", "; fine", "M117 " + "x" * 90], max_line_bytes=96, file="a.gcode")
    assert (err.value.file, err.value.line) == ("a.gcode", 3)
    assert scan(["M117 " + "x" * 90], dialect="klipper", max_line_bytes=4096).commands == 1


def test_coil_tracker_single_and_multi_line_sequences():
    simple = CoilTracker({"N": ["M3 S255"], "S": ["M4 S255"], "off": ["M5"]})
    assert [simple.feed(c) for c in ["G1 X1", "m3 s255", "M4  S255 ; flip", "M5"]] == [None, "N", "S", "off"]
    m42 = CoilTracker({"N": ["M400", "M42 P5 S255", "M42 P4 S255"],
                       "S": ["M400", "M42 P5 S0", "M42 P4 S255"],
                       "off": ["M400", "M42 P4 S0"]})
    states = []
    for command in ["M400", "M42 P5 S0", "M42 P4 S255", "G1 X1", "M42 P4 S255", "M400", "M42 P4 S0"]:
        m42.feed(command)
        states.append(m42.state)
    assert states == ["off", "off", "S", "S", "S", "S", "off"]  # a lone enable line is no sequence
    m42.feed("M400")
    assert m42.mid_sequence


def test_coil_commands_are_checked():
    with pytest.raises(StreamError, match="keys"):
        check_coil_commands({"N": ["M3"], "S": ["M4"]})
    with pytest.raises(StreamError, match="list of lines"):
        check_coil_commands({"N": "M3", "S": ["M4"], "off": ["M5"]})
    with pytest.raises(StreamError, match="non-empty"):
        check_coil_commands({"N": [], "S": ["M4"], "off": ["M5"]})


@given(st.lists(st.sampled_from(["M3 S255", "M4 S255", "M5", "G1 X1", "M400", "; c"]), max_size=30))
def test_tracker_state_is_the_last_complete_coil_command(commands):
    tracker = CoilTracker({"N": ["M3 S255"], "S": ["M4 S255"], "off": ["M5"]})
    for command in commands:
        tracker.feed(command)
    last = [c for c in commands if c in ("M3 S255", "M4 S255", "M5")]
    assert tracker.state == {"M3 S255": "N", "M4 S255": "S", "M5": "off"}[last[-1]] if last else tracker.state == "off"
