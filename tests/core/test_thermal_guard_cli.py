"""`process --thermal-guard` makes a file that `check` passes, where the plain file fails."""

from __future__ import annotations

from click.testing import CliRunner

from gcodemag.cli import main

from .oracle import SAMPLES

HOT = """[profile]
name = "hot"
extends = "sandraw-s180"
[thermal]
r_th_fan_k_w = 12.0
"""


def test_guard_then_check_passes(tmp_path):
    prof = tmp_path / "hot.toml"
    prof.write_text(HOT)
    src = str(SAMPLES / "prusaslicer_capsule.gcode")
    pmap = str(SAMPLES / "capsule-nssn-snns.toml")
    plain, guarded = tmp_path / "plain.gcode", tmp_path / "guarded.gcode"
    run = CliRunner().invoke
    assert run(main, ["process", src, "--pole-map", pmap, "--profile", str(prof), "-o",
                      str(plain)]).exit_code == 0
    r = run(main, ["check", str(plain), "--pole-map", pmap, "--profile", str(prof)])
    assert r.exit_code == 1 and "[FAIL] coil peak" in r.output
    r = run(main, ["process", src, "--pole-map", pmap, "--profile", str(prof), "-o", str(guarded),
                   "--thermal-guard", "--report", str(tmp_path / "r.json")])
    assert r.exit_code == 0 and "cool-down dwells" in r.output
    r = run(main, ["check", str(guarded), "--pole-map", pmap, "--profile", str(prof)])
    assert r.exit_code == 0, r.output
    import json
    rep = json.loads((tmp_path / "r.json").read_text())
    assert rep["thermal_guard"]["changed"] and rep["thermal_guard"]["time_added_s"] > 0
