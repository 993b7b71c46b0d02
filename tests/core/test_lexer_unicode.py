"""Unicode digits are not G-code digits: ``str.isdigit()`` accepts "²", ``int()`` does not (issue 11)."""

import pytest

from gcodemag.errors import ParseError
from gcodemag.gcode.lexer import lex


@pytest.mark.parametrize("line, col", [("G1 X²", 4), ("G1 X1 Y٣", 7), ("G²", 1), ("N² G1 X1", 1),
                                       ("G1 X1 E½", 7)])
def test_unicode_digits_are_a_parse_error_with_a_column(line, col):
    with pytest.raises(ParseError) as err:
        lex(line, file="f.gcode", line_no=3)
    assert err.value.line == 3
    assert err.value.col == col, str(err.value)


def test_ascii_digits_still_lex():
    assert lex("G1 X10 Y-.5 E0.1234").words == {"X": "10", "Y": "-.5", "E": "0.1234"}
    assert lex("N12 G1 X1").words == {"X": "1"}
