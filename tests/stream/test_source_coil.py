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


LAYER_STYLES = [";LAYER_CHANGE", ";LAYER:7", "; CHANGE_LAYER", ";LAYER 3", "; layer 1, Z = 0.3",
                ";LAYER_COUNT:25", ";Layer height: 0.2", "; LAYER:2", ";TYPE:Skirt", ";Z:0.2"]


@pytest.mark.parametrize("comment", LAYER_STYLES)
def test_the_streamer_sees_a_new_layer_where_the_move_reader_does(comment):
    # one table of layer comments: the streamer's layer advances exactly where the move reader
    # (which the simulator counts layers with) reports a layer event
    from gcodemag.gcode.reader import GcodeReader
    lines = ["G1 X1", comment, "G1 X2"]
    chunk = GcodeReader().read_chunk([line + "\n" for line in lines])
    reader_sees_layer = any(code == ";LAYER" for _, code, _ in chunk.events)
    layers = [s.layer for s in iter_commands(lines)]
    assert (layers[1] is not None) == reader_sees_layer, (comment, layers, chunk.events)


def test_numbered_layers_keep_their_number():
    lines = [";LAYER:-2", "G1 X1", ";LAYER 5", "G1 X2", ";LAYER_CHANGE", "G1 X3"]
    assert [s.layer for s in iter_commands(lines)] == [-2, 5, 6]


def test_parenthesis_comments_are_not_sent():
    # ( ) is a G-code comment as ; is (the lexer reads both): a line holding only one is not a
    # command, and a command keeps its words, not the comment's
    lines = ["(start of the part)", "G1 X1 (edge) Y2", "M3 S255 (coil N)", "  ( indented )  ", "M5(off)",
             "G1 X3 ; (not a paren comment, after ;)", "G1 X4 (unclosed"]
    got = [(s.index, s.command) for s in iter_commands(lines)]
    assert got == [(1, "G1 X1 Y2"), (2, "M3 S255"), (4, "M5"), (5, "G1 X3"), (6, "G1 X4")]


def test_a_coil_command_with_a_parenthesis_comment_counts():
    coil = CoilTracker({"N": ["M3 S{duty}"], "S": ["M4 S{duty}"], "off": ["M5"]})
    scan(["(processed)", "M3 S255 (coil N)", "G1 X1", "M5 (off)"], coil=coil)
    assert coil.on_events == 1 and coil.state == "off"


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
