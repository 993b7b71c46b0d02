"""The `preview` click command and the error paths of the API."""

from __future__ import annotations

import pytest
from click.testing import CliRunner

from gcodemag.errors import GcodemagError, InputError
from gcodemag.preview import parse_layers, preview
from gcodemag.cli.preview import preview_command

from .conftest import BAR_MAP


@pytest.fixture()
def cli():
    from gcodemag.cli.group import MainGroup
    # the main group's class (GcodemagError -> message, exit 2), holding only this command
    return MainGroup(name="gcodemag", commands=[preview_command])


def test_cli_writes_png_and_reports(cli, processed, tmp_path):
    out = tmp_path / "bar.png"
    r = CliRunner().invoke(cli, ["preview", str(processed["bar"]), "--pole-map", str(BAR_MAP), "-o",
                                 str(out), "--layer", "2", "--palette", "colorblind", "--travel"])
    assert r.exit_code == 0, r.output
    assert out.stat().st_size > 10_000
    assert "layer map" in r.output and "layer 2 (Z 0.40) of 10" in r.output and "fidelity" in r.output


@pytest.mark.parametrize("ext", ["svg", "glb", "html"])
def test_cli_other_formats(cli, processed, tmp_path, ext):
    out = tmp_path / f"bar.{ext}"
    r = CliRunner().invoke(cli, ["preview", str(processed["bar"]), "-o", str(out)])
    assert r.exit_code == 0, r.output
    assert out.exists()


@pytest.mark.parametrize("args, message", [
    (["-o", "{tmp}/x.txt"], "must end in .png, .svg, .html or .glb"),
    (["-o", "{tmp}/x.png", "--layer", "40"], "layers 1..10"),
    (["-o", "{tmp}/x.png", "--layer", "0"], "numbered from 1"),
    (["-o", "{tmp}/x.png", "--layer", "1", "--z", "1"], "not both"),
    (["-o", "{tmp}/x.png", "--layers", "0,x"], "--layers"),
    (["-o", "{tmp}/nope/x.png"], "folder does not exist"),
    (["-o", "{tmp}/x.png", "--profile", "no-such-profile"], "no-such-profile"),
])
def test_cli_errors_exit_2_with_a_message(cli, processed, tmp_path, args, message):
    argv = ["preview", str(processed["bar"])] + [a.replace("{tmp}", str(tmp_path)) for a in args]
    r = CliRunner().invoke(cli, argv)
    assert r.exit_code == 2, r.output
    assert message in r.output
    assert "Traceback" not in r.output
    assert not list(tmp_path.glob("*.png")) and not list(tmp_path.glob(".*"))


def test_missing_input_is_an_input_error(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        preview(str(tmp_path / "missing.gcode"), str(tmp_path / "x.png"))


def test_stdin_is_refused(tmp_path):
    with pytest.raises(InputError, match="not stdin"):
        preview("-", str(tmp_path / "x.png"))


def test_file_without_extrusions(tmp_path):
    src = tmp_path / "empty.gcode"
    src.write_text("G28\nG1 X10 Y10 F3000\n")
    with pytest.raises(InputError, match="no E axis"):
        preview(str(src), str(tmp_path / "x.png"))


def test_bad_palette_and_side_axis(processed, tmp_path):
    with pytest.raises(GcodemagError, match="palette"):
        preview(str(processed["bar"]), str(tmp_path / "x.png"), palette="rainbow")
    with pytest.raises(GcodemagError, match="side-axis"):
        preview(str(processed["bar"]), str(tmp_path / "x.png"), side_axis="z")


def test_parse_layers_numbers_from_one_like_the_slicers():
    assert parse_layers("1,5,10", 10) == [1, 5, 10]
    assert parse_layers("1:10:3", 10) == [1, 4, 7, 10]       # inclusive, as a slider's range
    assert parse_layers("5:5", 10) == [5]
    assert parse_layers("-1", 10) == [10]
    assert parse_layers("-3:", 10) == [8, 9, 10]
    assert parse_layers(":3", 10) == [1, 2, 3]
    assert parse_layers("all", 3) == [1, 2, 3]
    auto = parse_layers("auto", 95)
    assert auto[0] == 1 and auto[-1] == 95 and len(auto) == 9
    assert parse_layers("auto", 95, domain_changes=[12, 13]) == sorted(set(auto) | {12, 13})
    for bad in ("11", "0", "0:5", "6:5", "1:5:0", "x"):
        with pytest.raises(InputError):
            parse_layers(bad, 10)
    with pytest.raises(InputError, match="numbered from 1"):
        parse_layers("0", 10)


def test_command_is_a_click_command():
    from gcodemag.cli import main
    assert main.commands["preview"] is preview_command
    params = {p.name for p in preview_command.params}
    assert {"file", "pole_map", "profile", "output", "layer", "z_mm", "layers", "side_axis", "section",
            "palette", "travel"} <= params


def test_without_matplotlib_png_says_what_to_install_and_html_still_works(processed, tmp_path,
                                                                          monkeypatch):
    import sys
    for name in [m for m in sys.modules if m == "matplotlib" or m.startswith("matplotlib.")]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import matplotlib -> ImportError
    with pytest.raises(GcodemagError, match="pip install matplotlib"):
        preview(str(processed["bar"]), str(tmp_path / "x.png"))
    res = preview(str(processed["bar"]), str(tmp_path / "x.html"), pole_map=str(BAR_MAP))
    assert res.bytes > 10_000
