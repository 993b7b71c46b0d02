"""The Klipper firmware model against hand-computed answers: M204 and SET_VELOCITY_LIMIT as
klippy/toolhead.py reads them, one max_accel and max_velocity along the path (no per-axis XY
limits), minimum_cruise_ratio, the output_pin request queue before and after 2024-08, and the
file's limits that exceed the profile's."""

import math

import pytest

from gcodemag.sim import check, simulate
from gcodemag.sim.motion_limits import apply_limit_command, limits_from_profile

KLIPPER = """
[planner]
max_feedrate_mm_s = { x = 200, y = 200, z = 12, e = 50 }
max_accel_mm_s2 = { x = 1000, y = 1000, z = 100, e = 5000 }
print_accel_mm_s2 = 1000
travel_accel_mm_s2 = 1000
retract_accel_mm_s2 = 1000
square_corner_velocity_mm_s = 5
"""


def _lim(make_profile, extra=""):
    return limits_from_profile(make_profile(KLIPPER + extra, extends="klipper"))


def _cmd(lim, raw):
    code = raw.split()[0]
    words = {w[0]: w[1:] for w in raw.split()[1:] if "=" not in w}
    return apply_limit_command(lim, code, words, raw, "klipper")


def test_m204_is_one_max_accel(make_profile):
    lim = _lim(make_profile)
    assert _cmd(lim, "M204 S2500").print_accel_mm_s2 == 2500
    both = _cmd(lim, "M204 P1800 T1200")            # min(P, T)
    assert both.print_accel_mm_s2 == both.travel_accel_mm_s2 == 1200
    assert _cmd(lim, "M204 P1800") == lim           # "Invalid M204 command": nothing changes
    assert _cmd(lim, "M201 X9000 Y9000") == lim     # not a Klipper command
    assert _cmd(lim, "M205 X20") == lim


def test_set_velocity_limit(make_profile):
    lim = _lim(make_profile)
    new = _cmd(lim, "SET_VELOCITY_LIMIT VELOCITY=300 ACCEL=4000 SQUARE_CORNER_VELOCITY=8 "
                    "MINIMUM_CRUISE_RATIO=0.25")
    assert new.max_feed_mm_s[:2] == (300, 300)
    assert new.print_accel_mm_s2 == new.travel_accel_mm_s2 == 4000
    assert new.square_corner_velocity_mm_s == 8 and new.min_cruise_ratio_r == 0.25
    # one parameter out of range rejects the whole command (get_float raises first)
    assert _cmd(lim, "SET_VELOCITY_LIMIT ACCEL=4000 MINIMUM_CRUISE_RATIO=1") == lim
    # ACCEL_TO_DECEL: ignored today; before 2025-08 mcr = 1 - ACCEL_TO_DECEL / ACCEL = 1 - 1000/4000
    assert _cmd(lim, "SET_VELOCITY_LIMIT ACCEL=4000 ACCEL_TO_DECEL=1000").min_cruise_ratio_r == 0.5
    old = _lim(make_profile, "accel_to_decel = true\n")
    assert _cmd(old, "SET_VELOCITY_LIMIT ACCEL=4000 ACCEL_TO_DECEL=1000").min_cruise_ratio_r == 0.75


def _time(profile, lines):
    return simulate(["G21\n", "G90\n", "M83\n", "G92 X0 Y0 E0\n", *lines], profile).total_time_s


def test_minimum_cruise_ratio(make_profile):
    # 10 mm from rest to rest at F6000 (100 mm/s), a = 1000. Without the ratio: a triangle up to
    # sqrt(a L) = 100 mm/s, 0.2 s. With 0.5: the cruise speed is the peak of the profile at half the
    # acceleration, v^2 = 500 * 10 = 5000: 2.5 mm up, 5 mm cruise, 2.5 mm down
    # = 2 * sqrt(5000) / 1000 + 5 / sqrt(5000) s.
    p = make_profile(KLIPPER + "minimum_cruise_ratio_r = 0.5\n", extends="klipper")
    v = math.sqrt(5000)
    assert _time(p, ["G1 X10 F6000\n"]) == pytest.approx(2 * v / 1000 + 5 / v, rel=1e-9)
    assert _time(p, ["SET_VELOCITY_LIMIT MINIMUM_CRUISE_RATIO=0\n", "G1 X10 F6000\n"]) == pytest.approx(0.2)


def test_no_per_axis_xy_limit(make_profile):
    # 30, 40 mm (50 mm) at F60000: Klipper caps the path speed at max_velocity 200 (per-axis limits
    # would allow 200 / 0.8 = 250 along the path); a = 1000 along the path, no ratio: 20 mm up, 10 mm
    # cruise, 20 mm down = 0.2 + 0.05 + 0.2 s.
    p = make_profile(KLIPPER + "minimum_cruise_ratio_r = 0\n", extends="klipper")
    assert _time(p, ["G1 X30 Y40 F60000\n"]) == pytest.approx(0.45, rel=1e-9)


N = ["SET_PIN PIN=coil_dir VALUE=1\n", "SET_PIN PIN=coil_enable VALUE=1.0\n"]
S = ["SET_PIN PIN=coil_dir VALUE=0\n", "SET_PIN PIN=coil_enable VALUE=1.0\n"]
OFF = ["SET_PIN PIN=coil_enable VALUE=0\n"]


@pytest.mark.parametrize("mode", ["replace", "cumulative"])
def test_pin_requests_before_and_after_2024_08(make_profile, mode):
    # Collinear moves along X at 100 mm/s, a = 1e6 (up to speed in 1e-4 s and 0.005 mm): N at x = 50,
    # S at x = 51 (10 ms later), N at x = 52, off at x = 100. Requests are at move ends; the first
    # change is at t0 = 1e-4 + (50 - 0.005) / 100 s.
    body = KLIPPER.replace("print_accel_mm_s2 = 1000", "print_accel_mm_s2 = 1000000")
    p = make_profile(body + "minimum_cruise_ratio_r = 0\n[coil]\npin_requests = \"%s\"\n" % mode,
                     extends="klipper")
    lines = ["G1 X50 F6000\n", *N, "G1 X51\n", *S, "G1 X52\n", *N, "G1 X100\n", *OFF]
    sw = simulate(["G21\n", "G90\n", "G92 X0 Y0 E0\n", *lines], p).switches
    t0 = 1e-4 + (50 - 0.005) / 100
    changes = [(round(t, 6), int(q)) for t, q in zip(sw.t_s, sw.pol)]
    if mode == "replace":
        # S waits for t0 + 0.1; N (at t0 + 0.02) replaces it while it waits: no S at all
        assert [q for _, q in changes if q != 1] == [0]
        assert changes[0] == (round(t0, 6), 1)
    else:
        # each change waits 0.1 s after the one before: N t0, S t0 + 0.1, N t0 + 0.2, off t0 + 0.3
        # (the end of the last move, 0.02 + 0.47995 cruise + 1e-4 down after t0, is later: off there)
        assert changes == [(round(t0, 6), 1), (round(t0 + 0.1, 6), 2), (round(t0 + 0.2, 6), 1),
                           (round(t0 + 0.50005, 6), 0)]


def test_file_limits_over_the_profile_are_reported(make_profile, tmp_path):
    f = tmp_path / "other.gcode"
    f.write_text("M201 X9000 Y9000\nM204 P1500 T800\nM205 X4\nG1 X10 F3000\n")
    prof = make_profile("")      # sandraw-s180: Marlin, max_accel 1000, print 800, travel 1000
    rep = check(str(f), profile=prof)
    over = {r["limit"]: r for r in rep.summary["planner"]["over_profile"]}
    assert over["max_accel_mm_s2.x"] == {"limit": "max_accel_mm_s2.x", "line": 1, "file": 9000,
                                         "profile": 1000, "used": 9000}
    assert over["print_accel_mm_s2 (M204 P)"]["used"] == 1500
    assert "travel_accel_mm_s2 (M204 T)" not in over and "jerk_mm_s.x" not in over   # not above
    assert any("exceed the profile's" in w and "max_accel_mm_s2.x 9000" in w for w in rep.warnings)
    # Klipper ignores M201: asked 9000, the estimate used the profile's value
    kl = check(str(f), profile=make_profile(KLIPPER, extends="klipper"))
    row = {r["limit"]: r for r in kl.summary["planner"]["over_profile"]}["max_accel_mm_s2.x"]
    assert (row["file"], row["profile"], row["used"]) == (9000, 1000, 1000)


def test_arc_runs_at_the_mean_speed_of_klippers_chords(make_profile):
    # G3 half circle of radius 2 (6.283 mm) at F1800, a = 3000, scv 5, ratio 0.5. gcode_arcs: floor(6.283)
    # = 6 chords of 2 * 2 * sin(pi / 12) = 1.03528 mm, 30 degrees apart. Junction between chords:
    # sin(theta/2) = cos(15 deg) = 0.965926, R = 0.965926 / 0.034074 = 28.348, v^2 = R * 25 (sqrt 2 - 1)
    # = 293.55 (the centripetal term, 5796, is larger). In between a chord reaches min(30^2,
    # 293.55 + 1.03528 * 1500) = 900: 0.101075 mm up and down at 3000, 0.83313 mm at 30 mm/s.
    # Chord time 2 * 0.101075 / 23.5667 + 0.83313 / 30 = 0.036349 s; mean 6.2832 / (6 * 0.036349).
    p = make_profile(KLIPPER.replace("= 1000\n", "= 3000\n") + "minimum_cruise_ratio_r = 0.5\n",
                     extends="klipper")
    r = simulate(["G21\n", "G90\n", "M83\n", "G92 X0 Y0 E0\n", "G1 X10 Y10 F1800\n",
                  "G3 X14 Y10 I2 J0 E0.3\n"], p)
    assert float(r.moves["v_nom_mm_s"][1]) == pytest.approx(6.283185 / (6 * 0.036349), rel=2e-4)
