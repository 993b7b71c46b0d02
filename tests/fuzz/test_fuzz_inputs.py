"""Generated pole maps and profiles: every one is accepted or refused with exit 2 and a message,
never a traceback, and nothing is written on refusal."""

from __future__ import annotations

import pathlib
import tempfile

from hypothesis import given

from .conftest import FUZZ
from .harness import ROOT, assert_clean_exit, leftovers, run_cli
from .strategies import BED_MAP, pole_map_toml, profile_toml

BAR = ROOT / "samples" / "prusaslicer_bar.gcode"


@FUZZ
@given(pole_map_toml())
def test_generated_maps(text):
    with tempfile.TemporaryDirectory() as d:
        d = pathlib.Path(d)
        mp, out = d / "map.toml", d / "out.gcode"
        mp.write_text(text, encoding="utf-8")
        run = run_cli(["process", BAR, "--pole-map", mp, "-o", out])
        assert_clean_exit(run)
        if run.code == 2:
            assert not out.exists(), run.describe()
        assert leftovers(d) == []
        assert mp.read_text(encoding="utf-8") == text
        prev = run_cli(["check", BAR, "--pole-map", mp])
        assert_clean_exit(prev, allowed=(0, 1, 2))


@FUZZ
@given(profile_toml())
def test_generated_profiles(text):
    with tempfile.TemporaryDirectory() as d:
        d = pathlib.Path(d)
        prof, mp, out = d / "fuzz.toml", d / "map.toml", d / "out.gcode"
        prof.write_text(text, encoding="utf-8")
        mp.write_text(BED_MAP)
        run = run_cli(["process", BAR, "--pole-map", mp, "--profile", prof, "-o", out])
        assert_clean_exit(run)
        if run.code == 2:
            assert not out.exists(), run.describe()
        else:
            assert out.stat().st_size < 50 * BAR.stat().st_size, "output blew up"
        assert leftovers(d) == []
        for args in (["profiles", prof], ["check", out if out.exists() else BAR, "--profile", prof]):
            assert_clean_exit(run_cli(args), allowed=(0, 1, 2))
