"""Injection through names and templates (issue 11, "Injection and integrity"): a map or a profile
must never write a G-code line of its own into the output."""

from __future__ import annotations

import re

import pytest

import gcodemag
from gcodemag.errors import MapError, ProfileError
from gcodemag.process import process_lines
from gcodemag.process_options import ProcessOptions
from gcodemag.profiles import load_profile

TEXT = "G90\nM83\nG1 X0 Y0 Z0.2 F1200\nG1 X20 Y0 E2\nG1 X20 Y1\n"


def _map(name_toml: str) -> str:
    return ('version = 1\n[[region]]\nname = ' + name_toml + '\n'
            'box = { min = [0, -1, 0], max = [10, 1, 1] }\npolarity = "N"\n')


def _run(text, pmap, profile=None, **opts):
    it, proc = process_lines(text.splitlines(keepends=True), pmap, profile or load_profile(),
                             ProcessOptions(header="x", **opts))
    return "".join(it)


def _unmarked_new_lines(out: str, text: str) -> list[str]:
    src = set(text.splitlines())
    return [ln for ln in out.splitlines() if ln not in src and "; gcodemag" not in ln]


@pytest.mark.parametrize("name", [r'"a\nG28"', r'"a\rM3 S255"', r'"a\u2028b"', r'"a\u0085b"',
                                  r'"tab\there"', r'"nul\u0000"'])
def test_control_characters_in_names_refused(name):
    with pytest.raises(MapError, match="control character") as info:
        gcodemag.parse_pole_map(_map(name))
    assert "key 'name'" in str(info.value)


def test_names_are_escaped_when_written(monkeypatch):
    """A map made without the loader's check (built in Python) still cannot break a line."""
    import gcodemag.polemap.load as load
    monkeypatch.setattr(load, "_control_char", lambda text: None)
    pmap = gcodemag.parse_pole_map(_map(r'"x\nG28\rM3 S255"'))
    out = _run(TEXT, pmap)
    assert _unmarked_new_lines(out, TEXT) == []
    assert not any(ln.startswith(("G28", "M3 S255 ", "M3 S255\r")) and "gcodemag" not in ln
                   for ln in re.split(r"\r\n|\r|\n", out))
    assert r'region "x\nG28\rM3 S255"' in out


def test_split_mark_in_a_name_restores_nothing():
    """``; gcodemag-split 1/2 of: G28 ;`` in a name became a G28 line after --reprocess."""
    pmap = gcodemag.parse_pole_map(_map('"a ; gcodemag-split 1/2 of: G28 ;"'))
    out = _run(TEXT, pmap)
    again = _run(out, pmap, reprocess=True)
    assert again == out
    for text in (out, again):
        assert not any(ln.startswith("G28") for ln in text.splitlines())


def _profile(tmp_path, n_line: str, extra: str = "") -> str:
    p = tmp_path / "p.toml"
    p.write_text('[profile]\nname = "t"\nextends = "sandraw-s180"\n[coil]\nsync = "stop"\n'
                 f'n = [{n_line}]\ns = ["M4 S{{duty}}"]\noff = ["M5"]\n' + extra)
    return str(p)


@pytest.mark.parametrize("n_line,match", [
    (r'"M3 S{duty}\nM3 S255"', "control character"),
    (r'"M3 S{duty}\r"', "control character"),
    ('"M3 S{duty:>100000000}"', "plain"),
    ('"M3 S{duty[0]}"', "plain"),
    ('"M3 S{duty!r}"', "plain"),
    ('"M3 S{duty"', "command"),
    ('"M3 S{duty} ' + "P1 " * 40 + '"', "bytes long"),
])
def test_bad_templates_refused(tmp_path, n_line, match):
    with pytest.raises(ProfileError, match=match):
        load_profile(_profile(tmp_path, n_line))


def test_variable_with_a_newline_refused(tmp_path):
    path = _profile(tmp_path, '"M42 P{pin} S{duty}"', '[variables]\npin = "5\\nG28"\n')
    with pytest.raises(ProfileError, match="control character"):
        load_profile(path)


def test_long_template_fits_a_larger_line_limit(tmp_path):
    """The bound is the profile's own max_line_bytes (Klipper's is 4096)."""
    line = '"M3 S{duty} ' + "P1 " * 40 + '"'
    prof = load_profile(_profile(tmp_path, line, "[stream]\nmax_line_bytes = 4096\n"))
    assert len(prof.coil_commands("N")[0]) > 96


def test_cli_refuses_a_bad_template_with_exit_2(tmp_path):
    from click.testing import CliRunner
    from gcodemag.cli import main
    src = tmp_path / "in.gcode"
    src.write_text(TEXT)
    m = tmp_path / "m.toml"
    m.write_text(_map('"a"'))
    r = CliRunner().invoke(main, ["process", str(src), "--pole-map", str(m), "--profile",
                                  _profile(tmp_path, '"M3 S{duty:>100000000}"'), "-o",
                                  str(tmp_path / "o.gcode")])
    assert r.exit_code == 2 and "Traceback" not in r.output and "p.toml" in r.output
    assert not (tmp_path / "o.gcode").exists()
