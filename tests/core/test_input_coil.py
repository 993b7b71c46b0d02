"""Coil commands already in the input (issue 11, item 3).

A slicer file that holds the profile's own coil command (``M3 S255`` in a start script written for a
spindle, a hand edit) is refused with its file:line:col; with ``keep_coil_commands`` it is passed
through and followed, and the coil is off at the end of the output whatever the input did.

The final state of every output is read back independently of the processor: line by line with a
fresh :class:`CoilMatcher` (and, on the M3/M4/M5 profile, from the text alone).
"""

from __future__ import annotations

import re

import pytest
from click.testing import CliRunner

import gcodemag
from gcodemag.cli import main
from gcodemag.coil import CoilMatcher
from gcodemag.errors import InputError
from gcodemag.process import process_lines
from gcodemag.process_options import ProcessOptions
from gcodemag.profiles import list_profiles, load_profile

from .test_golden import GOLDEN

BAR = str(GOLDEN / "bar_abs.toml")
PROFILES = list_profiles()

HEAD = "G90\nM82\n"
BODY = "G1 X0 Y0 Z0.2 F1200\nG1 X20 Y0 E2\nG1 X20 Y1\nG1 X0 Y1 E4\n"
TAIL = "G1 X0 Y10\nM104 S0\n"


def _input(where: str, cmd: list[str]) -> str:
    block = "".join(c + "\n" for c in cmd)
    if where == "start":
        return HEAD + block + BODY + TAIL
    if where == "mid":
        first, rest = BODY.split("G1 X20 Y1\n")
        return HEAD + first + "G1 X20 Y1\n" + block + rest + TAIL
    if where == "after_last":
        return HEAD + BODY + block + TAIL
    if where == "last_no_newline":
        return HEAD + BODY + TAIL + block.rstrip("\n")
    raise ValueError(where)


WHERE = ("start", "mid", "after_last", "last_no_newline")


def _run(text: str, profile: str, **opts):
    pmap = gcodemag.load_pole_map(BAR)
    it, proc = process_lines(text.splitlines(keepends=True), pmap, load_profile(profile),
                             ProcessOptions(header="x", **opts))
    return "".join(it), proc.summary


def _state_at_end(text: str, profile: str) -> str:
    """Coil state after the last line, read back line by line."""
    m = CoilMatcher(load_profile(profile))
    state = "off"
    for raw in text.splitlines():
        if m.affects_coil(raw):
            state = m.state_after(raw)
        elif m.is_candidate(raw):
            m.note(raw)
    return state


def _extrusion_lines(text: str) -> list[int]:
    return [i for i, ln in enumerate(text.splitlines()) if re.match(r"G1 .*E\d", ln)]


@pytest.mark.parametrize("profile", PROFILES)
@pytest.mark.parametrize("where", WHERE)
def test_refused_by_default_with_its_place(profile, where):
    cmd = list(load_profile(profile).coil_commands("N"))
    text = _input(where, cmd)
    with pytest.raises(InputError) as info:
        _run(text, profile)
    err = info.value
    m = CoilMatcher(load_profile(profile))
    first = next(k for k, ln in enumerate(text.splitlines(), 1) if m.affects_coil(ln))
    assert (err.line, err.col) == (first, 1)
    assert "--keep-coil-commands" in str(err) and profile in str(err)


@pytest.mark.parametrize("profile", PROFILES)
@pytest.mark.parametrize("where", WHERE)
@pytest.mark.parametrize("pol", ["N", "S", "off"])
def test_kept_and_coil_off_at_the_end(profile, where, pol):
    prof = load_profile(profile)
    cmd = list(prof.coil_commands(pol))
    text = _input(where, cmd)
    out, s = _run(text, profile, keep_coil_commands=True)
    assert s.input_coil_lines == sum(CoilMatcher(prof).affects_coil(c) for c in cmd) >= 1
    assert _state_at_end(out, profile) == "off"
    lines = out.splitlines()
    # every input line is there, in order, unchanged (the moves are split, so compare the rest)
    kept = [ln for ln in lines if "gcodemag" not in ln]
    assert [ln for ln in text.splitlines() if ln in kept] == [ln for ln in kept if ln in text.splitlines()]
    for c in cmd:
        assert c in lines
    # the output ends with a newline exactly when the input does, after what was added
    assert out.endswith("\n") == text.endswith("\n")
    if pol != "off":
        # the final off comes after the input's command, which could leave the coil on
        last_cmd = max(i for i, ln in enumerate(lines) if ln == cmd[-1])
        offs = [i for i, ln in enumerate(lines) if "; gcodemag: after" in ln]
        assert offs and offs[-1] > last_cmd


def test_reproducer_cli(tmp_path):
    """The issue's case: ``M3 S255`` in the start script gave exit 0, "coil toggles 0", no warning."""
    src = tmp_path / "spindle.gcode"
    src.write_text(HEAD + "M3 S255 ; spindle on\n" + BODY + TAIL)
    out = tmp_path / "o.gcode"
    r = CliRunner().invoke(main, ["process", str(src), "--pole-map", BAR, "-o", str(out)])
    assert r.exit_code == 2
    assert f"{src}:3:1: the input already switches the coil" in r.output
    assert "Traceback" not in r.output and not out.exists()
    r = CliRunner().invoke(main, ["process", str(src), "--pole-map", BAR, "-o", str(out),
                                  "--keep-coil-commands"])
    assert r.exit_code == 0, r.output
    assert "coil command lines kept from the input 1" in r.output
    assert f"{src}:3: the input's own coil command" in r.output
    text = out.read_text()
    assert _state_at_end(text, "sandraw-s180") == "off"
    assert [ln for ln in text.splitlines() if re.match(r"M[345]\b", ln)][-1].startswith("M5")


def test_processor_follows_the_input_state():
    """After an input M5 the coil is off: the next N extrusion switches it on again; after an
    input M3 S255 it is N already (no second M3); after M3 at another duty it is unknown."""
    pmap = gcodemag.parse_pole_map('version = 1\n[[region]]\nname = "all"\neverywhere = true\n'
                                   'polarity = "N"\n')
    prof = load_profile("sandraw-s180")

    def run(middle):
        text = "G90\nM83\nG1 X0 Y0 Z0.2\nG1 X1 E1\n" + middle + "G1 X2 E1\n"
        it, proc = process_lines(text.splitlines(keepends=True), pmap, prof,
                                 ProcessOptions(header="x", keep_coil_commands=True))
        lines = "".join(it).splitlines()
        return lines[lines.index(middle.strip()) + 1]

    assert run("M5\n").startswith("M3 S255 ; gcodemag: N")     # switched on again
    assert run("M3 S255\n") == "G1 X2 E1"                      # already N
    assert run("M4 S255\n").startswith("M3 S255 ; gcodemag: N")
    assert run("M3 S100\n").startswith("M3 S255 ; gcodemag: N")  # another duty: switched again
    assert run("M3\n").startswith("M3 S255 ; gcodemag: N")       # bare M3 drives the coil too


def test_partial_and_loose_commands_are_coil_commands():
    """marlin-m42: one M42 on the enable pin without the M400 is a coil command; M400 alone and an
    M42 on another pin are not."""
    text = HEAD + BODY + "M400\nM42 P9 S255\n" + TAIL
    _run(text, "marlin-m42")  # accepted
    with pytest.raises(InputError) as info:
        _run(HEAD + BODY + "M42 P4 S255\n" + TAIL, "marlin-m42")
    assert info.value.line == 7
    with pytest.raises(InputError) as info:
        _run(HEAD + "N12 M3 S255*99\n" + BODY, "sandraw-s180")
    assert (info.value.line, info.value.col) == (3, 5)  # the command, past its line number


@pytest.mark.parametrize("size", [1, 2, 3, 5])
@pytest.mark.parametrize("where", WHERE)
def test_chunks_do_not_change_it(where, size):
    text = _input(where, ["M3 S255"])
    whole, _ = _run(text, "sandraw-s180", keep_coil_commands=True)
    parts, _ = _run(text, "sandraw-s180", keep_coil_commands=True, chunk_lines=size)
    assert parts == whole


def test_two_processes_refuse_the_same(tmp_path):
    src = tmp_path / "in.gcode"
    src.write_text(HEAD + BODY * 2000 + "M4 S255\n" + BODY + TAIL)
    errs = []
    for jobs in (1, 2):
        with pytest.raises(InputError) as info:
            gcodemag.process(str(src), BAR, output=str(tmp_path / "o.gcode"), jobs=jobs)
        errs.append(info.value)
    assert (errs[0].line, errs[0].col, str(errs[0])) == (errs[1].line, errs[1].col, str(errs[1]))
    assert errs[0].line == 3 + 4 * 2000
    outs = []
    for jobs in (1, 2):
        o = tmp_path / f"o{jobs}.gcode"
        gcodemag.process(str(src), BAR, output=str(o), jobs=jobs, keep_coil_commands=True)
        outs.append(o.read_bytes())
    assert outs[0] == outs[1]


# -- already processed: marks anywhere (issue 11, "Already-processed detection") ----------------------

@pytest.mark.parametrize("prepend", [13, 20000])
@pytest.mark.parametrize("jobs", [1, 2])
def test_processed_file_with_lines_prepended_is_refused(tmp_path, prepend, jobs):
    """It looked at the first 12 lines only: 13 prepended lines and every coil command doubled."""
    src = tmp_path / "in.gcode"
    src.write_text(HEAD + BODY + TAIL)
    done = tmp_path / "done.gcode"
    gcodemag.process(str(src), BAR, output=str(done))
    doubled = tmp_path / "doubled.gcode"
    doubled.write_text("; a comment a tool prepended\n" * prepend + done.read_text())
    out = tmp_path / "o.gcode"
    with pytest.raises(InputError, match="already processed") as info:
        gcodemag.process(str(doubled), BAR, output=str(out), jobs=jobs)
    assert info.value.line == prepend + 1  # the header
    assert not out.exists()
    # --reprocess strips the marks and gives the same coil commands, once
    gcodemag.process(str(doubled), BAR, output=str(out), reprocess=True, jobs=jobs)
    body = lambda t: [ln for ln in t.splitlines() if not ln.startswith(";")]  # noqa: E731
    assert body(out.read_text()) == body(done.read_text())


@pytest.mark.parametrize("line", ["M3 S255 ; gcodemag: N, region \"bar\"\n", "M42 P4 S0 ; gcodemag\n",
                                  "G1 X1 E1 ; gcodemag-split 2/3\n",
                                  "; gcodemag-processed by gcodemag 0.1.0\n"])
def test_one_marked_line_deep_in_the_file_is_refused(line):
    text = HEAD + BODY * 5000 + line + BODY
    with pytest.raises(InputError, match="already processed") as info:
        _run(text, "sandraw-s180", chunk_lines=1000)
    assert info.value.line == 2 + 4 * 5000 + 1


def test_a_comment_that_mentions_gcodemag_is_not_a_mark():
    text = HEAD + "; gcodemag rocks\nG1 X0 Y0 ; gcodemag is run later\n" + BODY + TAIL
    out, _ = _run(text, "sandraw-s180")
    assert "; gcodemag rocks\n" in out


# -- random programs with the input's own coil commands ----------------------------------------------

from hypothesis import given, settings, strategies as st  # noqa: E402

_STEP = st.one_of(
    st.tuples(st.just("ext"), st.floats(-2, 22), st.floats(-1, 6), st.floats(0.1, 2)),
    st.tuples(st.just("travel"), st.floats(-5, 40), st.floats(-5, 40)),
    st.tuples(st.just("other"), st.sampled_from(["M0", "M600", "M106 S255", ";LAYER_CHANGE"])),
    st.tuples(st.just("coil"), st.sampled_from(["N", "S", "off"])))


@settings(max_examples=80, deadline=None, derandomize=True)
@given(profile=st.sampled_from(PROFILES), steps=st.lists(_STEP, min_size=1, max_size=25),
       no_final_newline=st.booleans(), travel=st.sampled_from([None, 0.5, 5.0, 20.0]))
def test_random_programs_coil_off_and_chunks_agree(profile, steps, no_final_newline, travel):
    """Whatever the input's own coil commands do, wherever they are: the coil is off at the end, the
    final newline is as in the input, chunk sizes and --reprocess change nothing."""
    prof = load_profile(profile)
    lines = ["G90\n", "M83\n", "G1 X0 Y0 Z0.2 F1200\n"]
    for step in steps:
        if step[0] == "ext":
            lines.append(f"G1 X{step[1]:.3f} Y{step[2]:.3f} E{step[3]:.3f}\n")
        elif step[0] == "travel":
            lines.append(f"G1 X{step[1]:.3f} Y{step[2]:.3f}\n")
        elif step[0] == "other":
            lines.append(step[1] + "\n")
        else:
            lines += [c + "\n" for c in prof.coil_commands(step[1])]
    text = "".join(lines)
    if no_final_newline:
        text = text[:-1]
    opts = {"keep_coil_commands": True, "coil_off_on_travel_mm": travel}
    ref, _ = _run(text, profile, **opts)
    assert _state_at_end(ref, profile) == "off"
    assert ref.endswith("\n") == text.endswith("\n")
    for size in (1, 2, 3, 5):
        assert _run(text, profile, chunk_lines=size, **opts)[0] == ref
    assert _run(ref, profile, reprocess=True, **opts)[0] == ref


@pytest.mark.parametrize("size", [1, 2, 3, 5, 100])
def test_long_travel_off_goes_after_the_input_switch(size):
    """--coil-off-on-travel: an input M3 in a long travel switches the coil on for the travel; the
    travel's coil-off goes after it, in one chunk as across chunks (found by a random run: in one
    chunk the off went before the M3, which left the coil on over the travel)."""
    text = ("G90\nM83\nG1 X0 Y0 Z0.2\nG1 X-1.5 Y1 E0.5\nM5\nM3 S255\nG1 X40 Y1\nG1 X40 Y2\n"
            "G1 X41 Y2 E0.5\n")
    out, _ = _run(text, "sandraw-s180", keep_coil_commands=True, coil_off_on_travel_mm=20.0,
                  chunk_lines=size)
    lines = out.splitlines()
    k = lines.index("M3 S255")
    assert lines[k + 1].startswith("M5 ; gcodemag: travel of")
    assert lines[k + 2] == "G1 X40 Y1"
