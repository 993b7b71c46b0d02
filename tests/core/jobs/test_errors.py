"""Errors with ``jobs=2`` are raised at the same place with the same message as with ``jobs=1``:
a malformed line deep in a file, an error from the analysis in the worker, an already-processed
file."""

from __future__ import annotations

import pytest

import gcodemag
from gcodemag.api import resolve_profile
from gcodemag.errors import InputError, ParseError
from gcodemag.files.inputs import open_gcode_lines
from gcodemag.polemap import parse_pole_map
from gcodemag.process import Processor
from gcodemag.process_options import ProcessOptions

from .support import (BAR, LINUX_FORK, SAMPLES, STRIPES_TOML, _FORKS, _cli, _file_lines,
                      _processor, _run, _running_mentioning, _workers, _zigzag_program)

pytestmark = LINUX_FORK


# == 3. a malformed line deep in a file ============================================================
def test_parse_error_deep_same_as_one_process(tmp_path):
    src = tmp_path / "deep.gcode"
    src.write_text(_zigzag_program(4000, bad_at=3000))
    errors, emitted = {}, {}
    for jobs in (1, 2):
        pmap = parse_pole_map(STRIPES_TOML, source="stripes.toml")
        proc = Processor(pmap, resolve_profile(None), ProcessOptions(jobs=jobs, chunk_lines=256),
                         file=str(src))
        got = []
        forks = _FORKS[0]
        with open_gcode_lines(str(src)) as lines:
            with pytest.raises(ParseError) as ei:
                for text in proc.run(lines, reopen=_file_lines(src) if jobs == 2 else None):
                    got.append(text)
        assert _FORKS[0] - forks == (1 if jobs == 2 else 0)
        errors[jobs] = ei.value
        emitted[jobs] = got
        assert not _workers()
    e1, e2 = errors[1], errors[2]
    assert type(e2) is ParseError
    assert (e2.file, e2.line, e2.col) == (e1.file, e1.line, e1.col) == (str(src), 3000, 4)
    assert str(e2) == str(e1)
    assert f"{src}:3000:4: " in str(e2) and "1..2" in str(e2) and "^" in str(e2)
    # the error is several chunks in, and the same chunks were written before it
    assert len(emitted[1]) == 2999 // 256 >= 10
    assert emitted[2] == emitted[1]


def test_parse_error_through_api(tmp_path):
    src = tmp_path / "deep.gcode"
    src.write_text(_zigzag_program(40000, bad_at=35001))
    errs = {}
    for jobs in (1, 2):
        out = tmp_path / f"out{jobs}.gcode"
        with pytest.raises(ParseError) as ei:
            gcodemag.process(str(src), parse_pole_map(STRIPES_TOML, source="s.toml"),
                             output=str(out), jobs=jobs)
        errs[jobs] = ei.value
        assert not out.exists()
    assert str(errs[2]) == str(errs[1])
    assert (errs[2].line, errs[2].col) == (errs[1].line, errs[1].col) == (35001, 4)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["deep.gcode"]


@pytest.mark.parametrize("in_place", [False, True], ids=["-o", "--in-place"])
def test_parse_error_cli_jobs_2(tmp_path, in_place):
    """60k lines, the bad one at 50001: several default (16384-line) chunks in."""
    src = tmp_path / "deep-cli.gcode"
    src.write_text(_zigzag_program(60000, bad_at=50001))
    before = src.read_bytes()
    mp = tmp_path / "stripes.toml"
    mp.write_text(STRIPES_TOML)
    out = tmp_path / "out.gcode"
    args = ["process", src, "--pole-map", mp, "--jobs", "2"]
    args += ["--in-place"] if in_place else ["-o", out]
    r = _cli(*args)
    err = r.stderr.decode()
    assert r.returncode == 2, err
    assert f"{src}:50001:4: " in err and "malformed number '1..2'" in err
    assert "G1 X1..2 Y3 E4" in err and "^" in err
    assert "Traceback" not in err and "Traceback" not in r.stdout.decode()
    assert not out.exists()
    assert src.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["deep-cli.gcode", "stripes.toml"]
    assert _running_mentioning(str(src)) == []  # no worker left behind by the CLI process


def test_worker_side_input_error_same_as_one_process(tmp_path):
    """An InputError raised by the analysis itself (a tool with no painted polarity) comes back
    from the worker with its place in the file."""
    src = SAMPLES / "cura_capsule_2tool.gcode"
    errs = {}
    for jobs in (1, 2):
        out = tmp_path / f"o{jobs}.gcode"
        with pytest.raises(InputError) as ei:
            gcodemag.process(str(src), None, poles_from_tools="T0=N", output=str(out), jobs=jobs)
        errs[jobs] = ei.value
        assert not out.exists()
    assert type(errs[2]) is InputError
    assert str(errs[2]) == str(errs[1])
    assert errs[2].line == errs[1].line is not None
    assert "T1" in str(errs[2])




# == 4. an already-processed file ==================================================================
def test_already_processed_refused(tmp_path):
    src = SAMPLES / "prusaslicer_bar.gcode"
    processed = tmp_path / "bar.mag.gcode"
    gcodemag.process(str(src), str(BAR), output=str(processed), jobs=1)
    before = processed.read_bytes()
    errs = {}
    for jobs in (1, 2):
        out = tmp_path / f"again{jobs}.gcode"
        with pytest.raises(InputError) as ei:
            gcodemag.process(str(processed), str(BAR), output=str(out), jobs=jobs)
        errs[jobs] = ei.value
        assert not out.exists()
        assert not _workers()
    assert type(errs[2]) is InputError
    assert str(errs[2]) == str(errs[1])
    assert "already processed" in str(errs[2]) and errs[2].line == errs[1].line
    # in place too: refused, file untouched
    with pytest.raises(InputError):
        gcodemag.process(str(processed), str(BAR), in_place=True, jobs=2)
    assert processed.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bar.mag.gcode"]


def test_already_processed_refused_many_chunks():
    """Processor level, small chunks: this process refuses at its first chunk; the worker (which
    refuses too) is stopped."""
    src = SAMPLES / "prusaslicer_bar.gcode"
    first = "".join(_run(_processor(src, BAR), src, two=False)).splitlines(keepends=True)
    for jobs in (1, 2):
        proc = _processor(src, BAR, chunk_lines=7, jobs=jobs)
        with pytest.raises(InputError, match="already processed"):
            list(proc.run(iter(first), reopen=lambda: iter(first)))
        assert not _workers()
