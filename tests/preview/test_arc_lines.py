"""Which files the preview reads a second time to draw arcs: the lexer's G2/G3, not text that
looks like one."""

import pytest

from gcodemag.preview.load import _has_arcs


@pytest.mark.parametrize("text, arcs", [
    ("G1 X1 Y1\nG2 X2 Y2 I1 J0\n", True),
    ("G1 X1\ng03 x0 y0 i1 j1\n", True),                 # lower case, leading zero
    ("N12 G3 X1 Y1 R2*77\n", True),                     # line number and checksum
    ("(lead-in) G2 X1 Y1 I1 J0\n", True),               # after a ( ) comment
    ("G1 X1\n; G2 X1 Y1 I1 J0\n", False),              # commented out
    ("M117 G2 soon\nG28\nG21\n", False),               # free text, G28, G21
    ("; thumbnail: iVBORw0KG2goAAAANSUhEUg3AAA\nG1 X1\n", False),
    ("G1 X1 Y1", False),
    ("", False),
])
def test_arcs_are_found_by_the_lexer(tmp_path, text, arcs):
    f = tmp_path / "part.gcode"
    f.write_text(text)
    assert _has_arcs(str(f)) is arcs
