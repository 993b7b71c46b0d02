"""The click commands (exit codes 0 / 1 / 2, JSON) and the thermal guard."""

import json

import click
import pytest
from click.testing import CliRunner

import gcodemag
from gcodemag.errors import CheckError, InputError
from gcodemag.files.inputs import read_text_lines
from gcodemag.polemap import load_pole_map
from gcodemag.sim import check, evaluate_limits, simulate
from gcodemag.cli.check import check_command, coil_group
from gcodemag.sim.guard import GUARD_MARK, apply_thermal_guard

from .conftest import SAMPLES

BAR = SAMPLES / "prusaslicer_bar.gcode"
BAR_MAP = SAMPLES / "bar-snns.toml"
RELAXED = "[limits]\nmax_duty_r = 1.0\n"   # the bar keeps the coil on for more than 60 s at a time


#: These assume the processed bar is exact; its top layer (z = 2, the box's max) is not, by the
#: splitter's face bug (issue 10), which check now sees.


@pytest.fixture(scope="module")
def bar_mag(tmp_path_factory):
    out = tmp_path_factory.mktemp("cli") / "bar.mag.gcode"
    gcodemag.process(str(BAR), str(BAR_MAP), output=str(out))
    return out


def _group():
    return click.Group(commands=[check_command, coil_group])


def test_check_passes_exit_0_and_writes_json(bar_mag, make_profile, tmp_path):
    prof = make_profile(RELAXED)
    out = tmp_path / "report.json"
    res = CliRunner().invoke(_group(), ["check", str(bar_mag), "--pole-map", str(BAR_MAP),
                                        "--profile", prof.source, "--json", str(out)])
    assert res.exit_code == 0, res.output
    assert "all limits pass" in res.output and "[PASS] fidelity 1.00000" in res.output
    data = json.loads(out.read_text())
    assert data["ok"] is True
    assert len(data["layers"]) == 10 and data["layers"][0]["first_line"] > 0
    assert data["line_ranges"][-1]["t_end_s"] == pytest.approx(data["summary"]["total_time_s"])
    assert {x["name"] for x in data["limits"]} >= {"max_coil_temp_c", "max_duty_r", "min_fidelity_r"}


def test_check_fails_exit_1(make_profile):
    # The slicer's own file: everything off, fidelity far below the limit.
    prof = make_profile(RELAXED)
    res = CliRunner().invoke(_group(), ["check", str(BAR), "--pole-map", str(BAR_MAP), "--profile",
                                        prof.source])
    assert res.exit_code == 1
    assert "[FAIL] fidelity" in res.output and "LIMITS FAILED" in res.output


def test_min_fidelity_option(make_profile):
    prof = make_profile(RELAXED)
    res = CliRunner().invoke(_group(), ["check", str(BAR), "--pole-map", str(BAR_MAP), "--profile",
                                        prof.source, "--min-fidelity", "0"])
    assert res.exit_code == 0, res.output


def test_bad_input_raises_the_exit_2_errors(tmp_path):
    res = CliRunner().invoke(_group(), ["check", str(tmp_path / "missing.gcode")])
    assert isinstance(res.exception, InputError) and res.exception.exit_code == 2
    bad = tmp_path / "bad.csv"
    bad.write_text("time_s,temp_c\n0,25\n1,x\n")
    res = CliRunner().invoke(_group(), ["coil", "fit", str(bad)])
    assert isinstance(res.exception, CheckError) and res.exception.line == 3
    bad.write_text("seconds,celsius\n0,25\n")
    res = CliRunner().invoke(_group(), ["coil", "fit", str(bad)])
    assert isinstance(res.exception, CheckError) and "time_s" in str(res.exception)


def test_main_group_turns_errors_into_exit_2(tmp_path):
    from gcodemag.cli.group import MainGroup
    g = MainGroup(commands=[check_command, coil_group])
    res = CliRunner().invoke(g, ["check", str(tmp_path / "missing.gcode")])
    assert res.exit_code == 2


def test_coil_fit_prints_profile_lines(tmp_path):
    import numpy as np
    from gcodemag.sim.thermal import CoilParams, step_response_c
    p = CoilParams(3.0, 0.5, 0.00393, 8.0, 25.0, 12.0, 25.0, False)
    t = np.arange(0, 600, 1.0)
    temp = step_response_c(p, 1.0, 8.0, 25.0, t)
    f = tmp_path / "h.csv"
    f.write_text("time_s,temp_c\n" + "".join(f"{a},{b}\n" for a, b in zip(t, temp)))
    res = CliRunner().invoke(_group(), ["coil", "fit", str(f), "--fan", "off"])
    assert res.exit_code == 0, res.output
    assert "[thermal]" in res.output
    value = float(res.output.split("r_th_nofan_k_w = ", 1)[1].split()[0])
    assert value == pytest.approx(8.0, rel=0.01)


HOT = "[thermal]\nr_th_fan_k_w = 25.0\nheat_capacity_j_k = 3.0\n[limits]\nmax_duty_r = 1.0\n"


def test_thermal_guard_inserts_cool_downs_and_check_passes(bar_mag, make_profile):
    prof = make_profile(HOT)
    lines = read_text_lines(str(bar_mag))
    pmap = load_pole_map(BAR_MAP)
    before = simulate(lines, prof, pmap)
    assert before.summary["coil_peak_c"] > 70
    out, rep = apply_thermal_guard(lines, prof, pmap)
    assert rep.changed and rep.ok_after and rep.dwells
    inserted = [raw for raw in out if GUARD_MARK in raw]
    assert inserted and all(raw.rstrip("\n").split(";", 1)[1].startswith(" gcodemag: thermal guard")
                            for raw in inserted)
    assert len(out) == len(lines) + len(inserted)
    after = simulate(out, prof, pmap)
    assert all(x.ok for x in evaluate_limits(after.summary, prof))
    assert after.summary["fidelity_r"] == pytest.approx(1.0)
    dwell = sum(d for _, d in rep.dwells)
    assert rep.time_added_s >= 0.99 * dwell and rep.time_added_s == pytest.approx(
        after.total_time_s - before.total_time_s)
    # Running the guard again changes nothing.
    again, rep2 = apply_thermal_guard(out, prof, pmap)
    assert again == out and not rep2.changed


def test_thermal_guard_lowers_the_duty_with_pwm(bar_mag, make_profile):
    prof = make_profile("[coil]\npwm = true\n" + HOT)
    lines = read_text_lines(str(bar_mag))
    out, rep = apply_thermal_guard(lines, prof, load_pole_map(BAR_MAP))
    assert rep.ok_after and 10 / 19 <= rep.duty_scale_r < 1.0
    duties = {raw.split()[1] for raw in out if raw.startswith(("M3 ", "M4 "))}
    assert "S255" not in duties
    assert check is not None  # the file-level API is importable from gcodemag.sim


def test_klipper_file_fails_the_toggle_interval_limit(tmp_path):
    out = tmp_path / "bar.klipper.gcode"
    gcodemag.process(str(BAR), str(BAR_MAP), profile="klipper", output=str(out))
    rep = check(str(out), str(BAR_MAP), "klipper")
    lim = {x.name: x for x in rep.limits}
    assert rep.summary["too_close_count"] > 0 and not lim["min_toggle_interval_s"].ok
    assert rep.summary["delayed_switches"] > 0 and rep.summary["fidelity_r"] < 1.0
    res = CliRunner().invoke(_group(), ["check", str(out), "--pole-map", str(BAR_MAP), "--profile",
                                        "klipper"])
    assert res.exit_code == 1 and "[FAIL] " in res.output and "toggles closer than 0.1 s" in res.output


def test_thermal_guard_on_an_inline_profile(tmp_path, make_profile):
    prof = make_profile(HOT.replace("max_duty_r = 1.0", "max_duty_r = 1.0\nmin_toggle_interval_s = 0"),
                        extends="reprapfirmware")
    out = tmp_path / "bar.rrf.gcode"
    # The RepRapFirmware-flavoured slice: its M203 is in mm/min, as RepRapFirmware reads it.
    gcodemag.process(str(SAMPLES / "prusaslicer_bar_reprap.gcode"), str(BAR_MAP), profile=prof,
                     output=str(out))
    lines = read_text_lines(str(out))
    pmap = load_pole_map(BAR_MAP)
    guarded, rep = apply_thermal_guard(lines, prof, pmap)
    assert rep.changed and rep.ok_after
    after = simulate(guarded, prof, pmap)
    assert after.summary["coil_peak_c"] <= 70 and after.summary["fidelity_r"] == pytest.approx(1.0)
    assert any(raw.startswith("M42 P1 S0 ; gcodemag: thermal guard") for raw in guarded)


def test_toggle_interval_limit_uses_the_limits_section(bar_mag, make_profile):
    # A relay limit of 2 s between switches, with a firmware that does not gate (stop sync).
    prof = make_profile("[limits]\nmin_toggle_interval_s = 2.0\n")
    rep = check(str(bar_mag), str(BAR_MAP), prof)
    lim = {x.name: x for x in rep.limits}
    gaps = rep.summary["toggle_gaps"]
    assert gaps["count"] > 0 and gaps["shortest_s"] < 2.0 and not lim["min_toggle_interval_s"].ok
    assert all(w["dt_s"] < 2.0 and w["line_a"] < w["line_b"] for w in gaps["worst"])
