"""Coil commands at any duty: recognised by the streamer and the emulator through coil.CoilMatcher,
and restored after a pause at the duty they had (issue 12, first bullet)."""

from __future__ import annotations

import pytest

from gcodemag.coil import CoilMatcher
from gcodemag.profiles import list_profiles, load_profile
from gcodemag.coil import CoilTracker
from gcodemag.stream.profile import stream_profile_from

from .conftest import commands, delivered, executed_count, stream_to, when

PROFILES = list_profiles()
DUTIES = [1.0, 0.6, 0.25, 0.5, 0.1]


def test_all_four_shipped_profiles_are_covered():
    assert {"sandraw-s180", "marlin-m42", "klipper", "reprapfirmware"} <= set(PROFILES)


@pytest.mark.parametrize("name", PROFILES)
@pytest.mark.parametrize("duty_r", DUTIES)
@pytest.mark.parametrize("polarity", ["N", "S"])
def test_round_trip_render_then_recognise(name, duty_r, polarity):
    prof = load_profile(name)
    sp = stream_profile_from(prof)
    rendered = prof.coil_commands(polarity, duty_r=duty_r)
    tracker = CoilTracker(sp.coil_commands, sp.coil_variables)
    states = [tracker.feed(line) for line in ["G1 X1 E1", *rendered, "G1 X2 E1"]]
    assert [s for s in states if s is not None] == [polarity], (name, rendered)
    step = 1 / 255 if any("{duty}" in t for t in sp.coil_commands[polarity]) else 0.001
    assert tracker.duty_r == pytest.approx(duty_r, abs=step / 2 + 1e-9)
    # the lines the streamer would send to restore it are the profile's own
    assert tracker.commands_for(polarity, tracker.duty_r) == rendered
    # and coil.CoilMatcher, which the sim and check use, agrees
    matcher = CoilMatcher(prof)
    events = [e for e in (matcher.feed(line) for line in rendered) if e is not None]
    assert [(e.polarity, round(e.duty_r, 3)) for e in events] == [(polarity, round(tracker.duty_r, 3))]
    off = [tracker.feed(line) for line in prof.coil_commands("off")]
    assert off[-1] == "off" and tracker.state == "off" and tracker.duty_r == 0.0


def test_old_exact_text_tracker_missed_these():
    # the regression itself: with the duty rendered as 153, the exact text "M3 S255" never matched
    tracker = CoilTracker({"N": ["M3 S{duty}"], "S": ["M4 S{duty}"], "off": ["M5"]})
    assert tracker.feed("M3 S153 ; gcodemag: N") == "N" and tracker.duty_r == pytest.approx(0.6)


def test_mid_sequence_of_a_multi_line_command():
    sp = stream_profile_from(load_profile("marlin-m42"))
    tracker = CoilTracker(sp.coil_commands, sp.coil_variables)
    seen = []
    for line in ["M400", "M42 P5 S255", "M42 P4 S153", "G1 X1"]:
        tracker.feed(line)
        seen.append(tracker.mid_sequence)
    assert seen == [True, True, False, False]


SANDRAW = stream_profile_from(load_profile("sandraw-s180"))


def thermal_guard_job(layers: int = 3, segments: int = 60) -> list[str]:
    """What ``process --thermal-guard`` writes on a PWM profile: coil-on at a lowered duty (M3 S153)."""
    lines = ["G28", "G90", "M83"]
    for layer in range(layers):
        lines += [";LAYER_CHANGE", f";Z:{0.2 * (layer + 1):.1f}", f"G1 Z{0.2 * (layer + 1):.2f} F600"]
        lines.append("M3 S153 ; gcodemag: N" if layer % 2 == 0 else "M4 S102 ; gcodemag: S")
        lines += [f"G1 X{10 + (i % 20) * 0.5:.2f} Y10 E0.0123 F1800" for i in range(segments)]
        lines.append("M5 ; gcodemag: off")
    return lines


@pytest.mark.parametrize("advanced_ok", [False, True])
def test_pause_and_resume_restore_the_coil_at_the_duty_it_had(make_printer, advanced_ok):
    printer = make_printer(coil_commands=SANDRAW.coil_commands, coil_variables=SANDRAW.coil_variables,
                           advanced_ok=advanced_ok)
    lines = thermal_guard_job()

    def control(streamer):
        def act():
            streamer.pause()
            printer.wait_for(lambda p: p.coil_log()[-1].state == "off", 5.0)
            streamer.resume()

        when(printer, executed_count(30), act)

    run = stream_to(printer, lines, on_start=control, coil=SANDRAW.coil_commands,
                    streamer_options=dict(coil_variables=SANDRAW.coil_variables))
    assert run.result.completed, run.result.aborted
    assert any(m.startswith("paused after line") and m.endswith("(was N)") for m in run.messages), run.messages
    assert any(m.startswith("resumed; coil N restored at duty 0.6") for m in run.messages), run.messages
    taken = delivered(printer)
    paused = taken.index("M5")
    assert taken[paused + 1] == "M3 S153", "restored at the duty it had, not at full duty"
    assert taken[:paused] + taken[paused + 2:] == commands(lines)
    log = [(e.state, round(e.duty_r, 3)) for e in printer.coil_log() if e.reason == "command"]
    # N at 0.6, off (pause), N at 0.6 (resume), off (end of layer 0), S at 0.4, ...
    assert log[:4] == [("N", 0.6), ("off", 0.0), ("N", 0.6), ("off", 0.0)]
    assert ("S", 0.4) in log and log[-1] == ("off", 0.0)


def test_pause_and_resume_on_marlin_m42_restore_the_enable_duty(make_printer):
    prof = load_profile("marlin-m42")
    sp = stream_profile_from(prof)
    on = list(prof.coil_commands("S", duty_r=0.6))
    lines = ["G28", "M83", *on] + [f"G1 X{i % 9} E0.01 F1800" for i in range(80)] + list(prof.coil_commands("off"))
    printer = make_printer(coil_commands=sp.coil_commands, coil_variables=sp.coil_variables)

    def control(streamer):
        def act():
            streamer.pause()
            printer.wait_for(lambda p: p.coil_log()[-1].state == "off", 5.0)
            streamer.resume()

        when(printer, executed_count(20), act)

    run = stream_to(printer, lines, on_start=control, coil=sp.coil_commands, cancel_script=sp.cancel_script,
                    streamer_options=dict(coil_variables=sp.coil_variables))
    assert run.result.completed, run.result.aborted
    taken = delivered(printer)
    resumed = [i for i in range(len(taken) - 2) if taken[i:i + 3] == on]
    assert len(resumed) == 2, "the S command at S153 went out once from the file and once on resume"
    log = [(e.state, round(e.duty_r, 3)) for e in printer.coil_log() if e.reason == "command"]
    assert log == [("S", 0.6), ("off", 0.0), ("S", 0.6), ("off", 0.0)]


PWM_PROFILE = """
[profile]
name = "sandraw-pwm"
description = "sandraw-s180 with a PWM coil driver"
extends = "sandraw-s180"

[coil]
pwm = true

[limits]
max_coil_temp_c = 40.0
"""


def test_thermal_guard_output_paused_and_resumed_restores_its_duty(make_printer, tmp_path):
    # the reproducer end to end: `process --thermal-guard` on a PWM profile lowers the duty
    # (M3 S152 here); pausing and resuming must restore that, not nothing and not S255
    from pathlib import Path

    from gcodemag.api import process

    samples = Path(__file__).resolve().parents[2] / "samples"
    profile_path = tmp_path / "pwm.toml"
    profile_path.write_text(PWM_PROFILE)
    out = tmp_path / "guard.mag.gcode"
    process(str(samples / "prusaslicer_bar.gcode"), str(samples / "bar-snns.toml"), profile=str(profile_path),
            output=str(out), thermal_guard=True)
    lines = out.read_text().splitlines()
    sp = stream_profile_from(load_profile(str(profile_path)))
    on_lines = [c for c in commands(lines) if c.startswith(("M3 ", "M4 "))]
    assert on_lines and all(c not in ("M3 S255", "M4 S255") for c in on_lines), "the guard lowered no duty"
    printer = make_printer(coil_commands=sp.coil_commands, coil_variables=sp.coil_variables)

    def control(streamer):
        def act():
            streamer.pause()
            printer.wait_for(lambda p: p.coil_log()[-1].state == "off", 5.0)
            streamer.resume()

        # pause while the coil is on: the first coil-on has been run
        when(printer, lambda p: any(e.state in ("N", "S") for e in p.coil_log()) and len(p.executed()) > 60,
             act)

    run = stream_to(printer, lines, on_start=control, coil=sp.coil_commands, deadline_s=60.0,
                    streamer_options=dict(coil_variables=sp.coil_variables))
    assert run.result.completed, run.result.aborted
    paused = [m for m in run.messages if m.startswith("paused after")]
    assert paused and not paused[0].endswith("(was off)"), paused
    was = paused[0][-2]  # "... (was N)"
    taken = delivered(printer)
    file_cmds = commands(lines)
    # the resume line is the one extra line right after the pause's M5, and it is the file's own
    extra = [i for i in range(len(taken)) if taken[:i] == file_cmds[:i] and taken[i] != file_cmds[i]]
    assert extra, "the pause left no trace"
    k = extra[0]
    assert taken[k] == "M5" and taken[k + 1] in on_lines and taken[k + 1].startswith("M3" if was == "N" else "M4")
    assert taken[:k] + taken[k + 2:] == file_cmds
    assert printer.coil_log()[-1].state == "off"
