"""--poles-from-tools: the tool map, and its errors through the API and the CLI (exit code 2)."""

from __future__ import annotations

import pytest
from click.testing import CliRunner

from gcodemag.api import process
from gcodemag.cli import main
from gcodemag.errors import InputError
from gcodemag.toolchange.painting import parse_tool_poles

from tools_toolpath import SAMPLES


@pytest.mark.parametrize("text, expected", [
    ("T0=N,T1=S", ((0, "N"), (1, "S"))),
    (" t1 = s , T0=n ", ((0, "N"), (1, "S"))),
    ("T0=N,T1=S,T2=off", ((0, "N"), (1, "S"), (2, "off"))),
    ("T0=-", ((0, "off"),)),
    ("T12=OFF", ((12, "off"),)),
])
def test_parse_tool_poles(text, expected):
    assert parse_tool_poles(text) == expected


@pytest.mark.parametrize("text, message", [
    ("T0=N,T1=", "T1 has no polarity"),
    ("T0=N,T1=X", "T1=X: polarity must be N, S or off"),
    ("T0=N,T1=north", "T1=north: polarity must be N, S or off"),
    ("T0=N,X1=S", "cannot read 'X1=S'"),
    ("T0:N", "cannot read 'T0:N'"),
    ("T=N", "cannot read 'T=N'"),
    ("T0=N S", "cannot read 'T0=N S'"),
    ("T0=N,T0=S", "T0 is given twice"),
    ("T0=N,", "item 2 is empty"),
    ("", "needs a mapping"),
    ("   ", "needs a mapping"),
])
def test_bad_tool_maps(text, message):
    with pytest.raises(InputError) as exc:
        parse_tool_poles(text)
    assert message in str(exc.value)


def test_tool_without_polarity_in_the_file(tmp_path):
    # The bar's right half is printed with T1; a map that names only T0 cannot colour it.
    with pytest.raises(InputError) as exc:
        process(str(SAMPLES / "prusaslicer_bar_2tool.gcode"), poles_from_tools="T0=N",
                output=str(tmp_path / "out.gcode"))
    assert "tool T1, which --poles-from-tools gives no polarity" in str(exc.value)
    assert not (tmp_path / "out.gcode").exists()


@pytest.mark.parametrize("mapping, message", [
    ("T0=N,T1=Q", "T1=Q: polarity must be N, S or off"),
    ("T0=N,T0=S", "T0 is given twice"),
    ("T0=N,T1", "cannot read 'T1'"),
    ("T0=N", "gives no polarity (add e.g. T1=off)"),
])
def test_cli_bad_tool_map_exits_2(tmp_path, mapping, message):
    out = tmp_path / "out.gcode"
    result = CliRunner().invoke(main, ["process", str(SAMPLES / "cura_bar_2tool.gcode"),
                                       "--poles-from-tools", mapping, "-o", str(out)])
    assert result.exit_code == 2, result.output
    assert "gcodemag: error:" in result.output and message in result.output
    assert "Traceback" not in result.output
    assert not out.exists()
