"""Generated G-code through ``process``, ``check`` and ``--reprocess``: the README's promises as
invariants (see :mod:`tests.fuzz.harness`)."""

from __future__ import annotations

import pathlib
import tempfile

from hypothesis import event, example, given, strategies as st

from .conftest import FUZZ
from .harness import SHIPPED, assert_clean_exit, check_process_output, leftovers, run_cli
from .strategies import BED_MAP, program

# A map that receives no extrusion is refused unless the user allows it; random programs often miss it.
ALLOW_EMPTY = ["--allow-unmagnetised"] if "--allow-unmagnetised" in run_cli(["process", "--help"]).output else []


def _process_and_check(text: str, profile: str, extra=(), must_pass: bool = False):
    with tempfile.TemporaryDirectory() as d:
        d = pathlib.Path(d)
        src, out, mp = d / "in.gcode", d / "out.gcode", d / "map.toml"
        data = text.encode("utf-8", "surrogateescape")
        src.write_bytes(data)
        mp.write_text(BED_MAP)
        run = run_cli(["process", src, "--pole-map", mp, "--profile", profile, "-o", out,
                       *ALLOW_EMPTY, *extra])
        assert_clean_exit(run)
        _event(f"process exit {run.code}")
        if must_pass:
            assert run.code == 0, run.describe()
        assert src.read_bytes() == data, "the input changed"
        assert mp.read_text() == BED_MAP, "the map changed"
        if run.code != 0:
            assert not out.exists(), f"exit {run.code} but an output was written\n{run.describe()}"
            assert leftovers(d) == [], leftovers(d)
            return
        check_process_output(src, out, profile, data)
        assert leftovers(d) == [], leftovers(d)
        # check reads what process wrote: 0 pass, 1 a limit failed, 2 bad input; no traceback
        chk = run_cli(["check", out, "--pole-map", mp, "--profile", profile])
        assert_clean_exit(chk, allowed=(0, 1, 2))
        # --reprocess of the output gives the same output
        again = d / "again.gcode"
        rep = run_cli(["process", out, "--pole-map", mp, "--profile", profile, "-o", again,
                       "--reprocess", *ALLOW_EMPTY, *extra])
        assert_clean_exit(rep)
        assert rep.code == 0, rep.describe()
        assert again.read_bytes() == out.read_bytes(), "--reprocess is not idempotent"


@FUZZ
@given(program(), st.sampled_from(SHIPPED))
# Found by this test (issue 11): a zero I/J arc (ZeroDivisionError in check's planner), and a
# 400-digit X (an infinite time, OverflowError in format_time).
@example("G21\nG90\nM83\nG1 Z0.2 F600\nG1 X85 Y90 F3000\nG1 Z0.000 F60\nG2 Z0.000 I0.000 J0.000 P0",
         "sandraw-s180")
@example("G21\nG90\nM83\nG1 Z0.2 F600\nG1 X85 Y90 F3000\nG1 Z0.000 F60\nG1 X" + "9" * 400,
         "sandraw-s180")
def test_generated_programs_keep_every_invariant(text, profile):
    _process_and_check(text, profile)


@FUZZ
@given(program(hostile_share=False), st.sampled_from(SHIPPED),
       st.sampled_from([(), ("--coil-off-on-travel", "2"), ("--thermal-guard",)]))
# Found by this test: the strategy's "well-formed" arc ended off its circle (fixed in the strategy;
# this full circle is what it now draws).
@example("G21\nG90\nM83\nG1 Z0.2 F600\nG1 X85 Y90 F3000\nG2 I1.000 J0.000 F60", "sandraw-s180", ())
def test_wellformed_programs_with_options(text, profile, extra):
    _process_and_check(text, profile, extra, must_pass=True)


def test_the_harness_reaches_its_invariants():
    """The bar sample itself goes through every invariant (so the fuzz tests are not vacuous)."""
    from .harness import ROOT
    text = (ROOT / "samples" / "prusaslicer_bar.gcode").read_text()
    for profile in SHIPPED:
        _process_and_check(text, profile, must_pass=True)


def _event(text: str) -> None:
    try:
        event(text)
    except Exception:  # outside a hypothesis test (the plain harness test)
        pass
