"""The ``--jobs`` option of ``gcodemag process``: usage errors, the same file and report with 1 and
2, and stdin."""

from __future__ import annotations

import pytest
from click.testing import CliRunner

import gcodemag
from gcodemag.cli import main as cli_main

from .support import (BAR, CAPSULE, LINUX_FORK, SAMPLES, STRIPES_TOML, _cli)

pytestmark = LINUX_FORK


# == 8. the CLI option ============================================================================
@pytest.mark.parametrize("value", ["0", "-1", "two"])
def test_cli_bad_jobs_is_usage_error(tmp_path, value):
    out = tmp_path / "o.gcode"
    r = CliRunner().invoke(cli_main, ["process", str(SAMPLES / "prusaslicer_bar.gcode"),
                                      "--pole-map", str(BAR), "-o", str(out), "--jobs", value])
    assert r.exit_code == 2
    assert "Invalid value for '--jobs'" in r.output
    assert "Traceback" not in r.output
    assert not out.exists()


def test_cli_jobs_1_and_2_same_file(tmp_path):
    src = SAMPLES / "cura_capsule.gcode"
    outs = []
    for jobs in (1, 2):
        out = tmp_path / f"o{jobs}.gcode"
        rep = tmp_path / f"r{jobs}.json"
        r = _cli("process", src, "--pole-map", CAPSULE, "-o", out, "--report", rep,
                 "--jobs", jobs)
        assert r.returncode == 0, r.stderr.decode()
        assert f"wrote {out}" in r.stdout.decode()
        report = rep.read_text().replace(str(out), "OUT")
        outs.append((out.read_bytes(), r.stdout.decode().replace(str(out), "OUT"), report))
    assert outs[0] == outs[1]


@pytest.mark.parametrize("map_path", [BAR, "stripes"], ids=["part-frame", "bed-frame"])
def test_cli_jobs_2_from_stdin(tmp_path, map_path):
    """Stdin: a part-frame map spools it to a temporary file (which the worker reads again); a
    bed-frame map reads it once, in one process. Same output as from the file either way."""
    if map_path == "stripes":
        map_path = tmp_path / "stripes.toml"
        map_path.write_text(STRIPES_TOML)
    src = SAMPLES / "prusaslicer_bar.gcode"
    ref = tmp_path / "ref.gcode"
    gcodemag.process(str(src), str(map_path), output=str(ref), jobs=1)
    out = tmp_path / "stdin.gcode"
    r = _cli("process", "-", "--pole-map", map_path, "-o", out, "--jobs", "2",
             input=src.read_bytes())
    assert r.returncode == 0, r.stderr.decode()
    assert out.read_bytes() == ref.read_bytes()
