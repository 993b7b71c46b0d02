"""gcodemag.coil over every shipped profile: render -> recognise gives the state and duty back, and
rescale -> recognise gives the new duty (the thermal guard's PWM mode), at several duties."""

from __future__ import annotations

import pytest

from gcodemag.coil import CoilMatcher, CoilTracker, profile_templates, render_coil, rescale_duty
from gcodemag.profiles import list_profiles, load_profile

PROFILES = list_profiles()
DUTIES = [1.0, 0.6, 0.25, 0.5, 0.1, 0.004]

#: Written out by hand from profiles/*.toml: each profile's N and S commands at duty 0.6.
AT_0_6 = {
    "sandraw-s180": {"N": ("M3 S153",), "S": ("M4 S153",), "off": ("M5",)},
    "marlin-m42": {"N": ("M400", "M42 P5 S255", "M42 P4 S153"), "S": ("M400", "M42 P5 S0", "M42 P4 S153"),
                   "off": ("M400", "M42 P4 S0")},
    "klipper": {"N": ("SET_PIN PIN=coil_dir VALUE=1", "SET_PIN PIN=coil_enable VALUE=0.6"),
                "S": ("SET_PIN PIN=coil_dir VALUE=0", "SET_PIN PIN=coil_enable VALUE=0.6"),
                "off": ("SET_PIN PIN=coil_enable VALUE=0",)},
    "reprapfirmware": {"N": ("M42 P0 S1", "M42 P1 S0.6"), "S": ("M42 P0 S0", "M42 P1 S0.6"),
                       "off": ("M42 P1 S0",)},
}


def _step(prof) -> float:
    """The duty resolution of the profile's on commands: 1/255 for {duty}, 0.001 for {duty_r}."""
    return 1 / 255 if any("{duty}" in t for t in prof["coil"]["n"]) else 0.001


def _events(prof, lines):
    m = CoilMatcher(prof)
    return [e for e in (m.feed(line) for line in lines) if e is not None]


def test_every_shipped_profile_has_a_hand_written_rendering():
    assert set(PROFILES) == set(AT_0_6)


@pytest.mark.parametrize("name", PROFILES)
def test_rendering_is_the_profiles_own_text(name):
    prof = load_profile(name)
    for state, lines in AT_0_6[name].items():
        assert prof.coil_commands(state, 0.6) == lines
        assert render_coil(profile_templates(prof)[state], prof["variables"], 0.6) == lines


@pytest.mark.parametrize("name", PROFILES)
@pytest.mark.parametrize("duty_r", DUTIES)
@pytest.mark.parametrize("polarity", ["N", "S"])
def test_render_then_recognise(name, duty_r, polarity):
    prof = load_profile(name)
    on = prof.coil_commands(polarity, duty_r)
    off = prof.coil_commands("off")
    events = _events(prof, ["G1 X1 E1 ; before", *on, "G1 X2 E1", *off])
    assert [e.polarity for e in events] == [polarity, "off"]
    assert events[0].duty_r == pytest.approx(duty_r, abs=_step(prof) / 2 + 1e-9)
    assert events[1].duty_r == 0.0
    # the same through the tracker the streamer and the emulator keep, with comments and odd case
    tracker = CoilTracker(profile_templates(prof), prof["variables"])
    states = [tracker.feed(line.lower() + " ; gcodemag") for line in on]
    assert [s for s in states if s is not None] == [polarity]
    assert tracker.duty_r == events[0].duty_r
    assert tracker.commands_for(polarity, tracker.duty_r) == on


@pytest.mark.parametrize("name", PROFILES)
@pytest.mark.parametrize("duty_r", [1.0, 0.6, 0.25])
@pytest.mark.parametrize("scale", [0.5, 0.37, 1.0])
def test_rescale_then_recognise(name, duty_r, scale):
    prof = load_profile(name)
    lines = [f"{c} ; gcodemag: N\n" for c in prof.coil_commands("N", duty_r)]
    lines += ["G1 X1 E1\n"] + [f"{c}\n" for c in prof.coil_commands("S", duty_r)]
    out = rescale_duty(lines, prof, scale)
    assert len(out) == len(lines)
    # only the duty number changes: the words, comments and line endings stay
    for a, b in zip(lines, out):
        assert a.split(" ")[0] == b.split(" ")[0] and a.endswith("\n") and b.endswith("\n")
        assert a.partition(";")[2] == b.partition(";")[2]
    if _step(prof) == 0.001:
        want = round(min(round(duty_r, 3) * scale, 1.0), 3)
    else:
        want = min(round(round(255 * duty_r) * scale), 255) / 255
    events = _events(prof, out)
    assert [e.polarity for e in events] == ["N", "S"]
    assert [e.duty_r for e in events] == [pytest.approx(want, abs=1e-9)] * 2


def test_rescale_leaves_other_lines_alone():
    prof = load_profile("sandraw-s180")
    lines = ["M5\n", "G1 X1 S153 E1\n", "M104 S200\n", "; M3 S255 in a comment\n"]
    assert rescale_duty(lines, prof, 0.5) == lines
    assert rescale_duty(["m3s200;x\n"], prof, 0.5) == ["m3s100;x\n"]
