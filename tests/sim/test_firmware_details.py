"""Firmware details of issue 13, each on a small file whose answer is worked out by hand."""

import pytest

from gcodemag.sim import simulate

from .conftest import JD_PLANNER

HEAD = ["G21\n", "G90\n", "M83\n"]


def _trapezoid_s(length_mm, v_mm_s, a_mm_s2):
    """From rest to rest: accelerate, cruise, decelerate (the cruise exists: L >= v^2 / a)."""
    assert length_mm >= v_mm_s ** 2 / a_mm_s2
    return length_mm / v_mm_s + v_mm_s / a_mm_s2


#: The planner ends a file at Marlin's MINIMUM_PLANNER_SPEED (0.05 mm/s), not at rest: under
#: 0.05 / a = 0.05 ms less than from rest to rest.
REST_S = 1e-4


# ---------------------------------------------------------------- firmware retraction from the file
def test_marlin_m207_m208_set_what_g10_g11_move(make_profile):
    # M207 S3 F1800: retract 3 mm at 30 mm/s; M208 S0.5 F600: recover 3 + 0.5 mm at 10 mm/s
    # (Marlin fwretract.cpp). E-only moves at the 1000 mm/s^2 retract acceleration, each from rest.
    prof = make_profile(JD_PLANNER)
    r = simulate(HEAD + ["M207 S3 F1800\n", "M208 S0.5 F600\n", "G10\n", "G11\n"], prof)
    g10 = 3 / 30 + 30 / 1000          # 0.13 s
    g11 = 3.5 / 10 + 10 / 1000        # 0.36 s
    assert r.total_time_s == pytest.approx(g10 + g11, abs=REST_S)


def test_marlin_m207_speed_leaves_the_recover_speed(make_profile):
    # Marlin's recover speed is its own setting (M208 F): M207 F changes the retract only.
    prof = make_profile(JD_PLANNER + "retract_length_mm = 1.0\nretract_speed_mm_s = 20\n")
    r = simulate(HEAD + ["M207 S3 F2400\n", "G10\n", "G11\n"], prof)
    # G10: 3 mm at 40 mm/s; G11: 3 mm at the profile's 20 mm/s
    assert r.total_time_s == pytest.approx(_trapezoid_s(3, 40, 1000) + _trapezoid_s(3, 20, 1000), abs=REST_S)


def test_reprapfirmware_m207_r_and_t(make_profile):
    # RRF (Tool::SetFirmwareRetraction): S2 R0.5 F1200 T600: retract 2 mm at 20 mm/s, recover
    # 2.5 mm at 10 mm/s; Marlin's M208 means nothing there.
    prof = make_profile(JD_PLANNER, extends="reprapfirmware")
    r = simulate(HEAD + ["M207 S2 R0.5 F1200 T600\n", "M208 S9 F60\n", "G10\n", "G11\n"], prof)
    assert r.total_time_s == pytest.approx(_trapezoid_s(2, 20, 1000) + _trapezoid_s(2.5, 10, 1000), abs=REST_S)


def test_without_m207_the_profile_figures_stay(make_profile):
    prof = make_profile(JD_PLANNER + "retract_length_mm = 1.0\nretract_speed_mm_s = 20\n")
    r = simulate(HEAD + ["G10\n", "G11\n"], prof)
    assert r.total_time_s == pytest.approx(2 * _trapezoid_s(1, 20, 1000), abs=REST_S)


# ---------------------------------------------------------------------------------------- reporting
def test_g28_is_charged_by_the_axes_it_homes(make_profile):
    # home_time_s = 15 is a full homing; G28 X0 U0 homes X alone (U is no axis of an XYZ
    # printer), a third of it: 15 + 5 s.
    prof = make_profile(JD_PLANNER + "home_time_s = 15\n")
    r = simulate(HEAD + ["G28\n", "G28 X0 U0\n"], prof)
    assert r.summary["home_s"] == pytest.approx(20.0)
    assert r.total_time_s == pytest.approx(20.0)


def test_check_text_says_the_time_includes_homing(tmp_path):
    from gcodemag.sim import check
    f = tmp_path / "home.gcode"
    f.write_text("G28\nG28 Y0\nG1 X10 F6000\n")
    text = check(str(f)).text()
    assert "incl. 20 s G28 homing" in text


RRF_SLOW_COIL = JD_PLANNER + "[coil]\nswitch_time_s = 0.05\ntransition_mm = 0\n"


def test_undefined_follows_the_motion_profile(make_profile):
    # The coil turns N before a 10 mm move at 100 mm/s from rest (1000 mm/s^2: 0.1 s of ramp) and
    # takes 0.05 s to settle: the head is still accelerating, 1/2 a t^2 = 1.25 mm along (linear
    # in time over the 0.2 s move would say 2.5 mm).
    prof = make_profile(RRF_SLOW_COIL, extends="reprapfirmware")
    r = simulate(HEAD + ["M42 P0 S1\n", "M42 P1 S1\n", "G1 X10 E0.1 F6000\n"], prof)
    assert r.summary["undefined_mm"] == pytest.approx(0.5 * 1000 * 0.05 ** 2, rel=1e-6)


def test_realised_e_counts_each_piece_of_a_move(make_profile):
    # Klipper's 0.1 s gate: N before move 20 (x = 16 mm), S asked for before move 21 is held until
    # 0.1 s after the N: 10 mm later at 100 mm/s, x = 26 mm, the middle of move 32 (25.6..26.4).
    # E is 0.01 per mm: off 16 mm, N 10 mm, S 48 - 26 = 22 mm (by the move's majority the half
    # move would go all to N: 0.104 / 0.216).
    from .conftest import line_moves
    prof = make_profile("", extends="klipper")
    moves = line_moves(60, dx=0.8)    # absolute E
    lines = ["G21\n", "G90\n", "M82\n", "G92 E0\n"]
    for i, m in enumerate(moves):
        if i == 20:
            lines += ["SET_PIN PIN=coil_dir VALUE=1\n", "SET_PIN PIN=coil_enable VALUE=1\n"]
        if i == 21:
            lines += ["SET_PIN PIN=coil_dir VALUE=0\n", "SET_PIN PIN=coil_enable VALUE=1\n"]
        lines.append(m)
    r = simulate(lines, prof)
    e = r.summary["realised_e_mm"]
    assert e["off"] == pytest.approx(0.16, rel=1e-6)
    assert e["N"] == pytest.approx(0.10, rel=1e-6)
    assert e["S"] == pytest.approx(0.22, rel=1e-6)


def test_periodic_peak_of_a_square_wave():
    # No temperature coefficient: 10 W into 2 K/W settles 20 K up; C = 30 J/K, tau = R C = 60 s.
    # On 30 s, off 30 s: with E = exp(-30/60) the periodic peak is 20 (1 - E) / (1 - E^2) =
    # 20 / (1 + E) = 12.45 K up, where the mean is 10 K.
    import math
    from gcodemag.sim.thermal import CoilParams, periodic_peak_c, steady_state_c
    p = CoilParams(current_a=1.0, r20_ohm=10.0, alpha_per_k=0.0, r_th_fan_k_w=2.0, r_th_nofan_k_w=2.0,
                   heat_capacity_j_k=30.0, ambient_c=25.0, fan_follows_file=False)
    assert periodic_peak_c(p, 1.0, 0.5, 60.0, 2.0) == pytest.approx(25 + 20 / (1 + math.exp(-0.5)), rel=1e-12)
    assert steady_state_c(p, 0.5, 2.0) == pytest.approx(35.0)
    assert periodic_peak_c(p, 1.0, 1.0, 60.0, 2.0) == pytest.approx(45.0)
    assert periodic_peak_c(p, 1.0, 0.0, 60.0, 2.0) == pytest.approx(25.0)


def test_check_reports_the_periodic_peak_at_the_worst_duty(make_profile):
    import math
    body = JD_PLANNER + ("[coil]\ncurrent_a = 1.0\nresistance_20c_ohm = 10.0\n"
                         "[thermal]\nr_th_fan_k_w = 2.0\nheat_capacity_j_k = 30.0\nalpha_per_k = 0.0\n"
                         "ambient_c = 25.0\n")
    prof = make_profile(body)
    # on for 30 s of the worst 60 s window, then off: the window's duty is 0.5
    r = simulate(HEAD + ["G1 X1 F6000\n", "M3 S255\n", "G4 S30\n", "M5\n", "G4 S90\n"], prof)
    assert r.summary["duty_worst_r"] == pytest.approx(0.5, rel=1e-6)
    assert r.summary["coil_steady_worst_c"] == pytest.approx(25 + 20 / (1 + math.exp(-0.5)), rel=1e-5)


# --------------------------------------------------------------- Marlin M3 -> M4 direction change
DIR_BODY = JD_PLANNER.replace("junction_deviation_mm = 0.05", "jerk_mm_s = { x = 8, y = 8, z = 0.4, e = 5 }")
DIR_FILE = HEAD + ["G1 X10 F6000\n", "M3 S255\n", "G1 X20\n", "M4 S255\n", "G1 X30\n", "M5\n"]


def test_direction_change_direct_is_the_default(make_profile):
    r = simulate(DIR_FILE, make_profile(DIR_BODY))
    assert r.switches.pol.tolist() == [1, 2, 0]


def test_direction_change_off_first_turns_off_and_dwells(make_profile):
    # SPINDLE_STOP_ON_DIR_CHANGE with 0.2 + 0.3 s of power delays: at the M4 the output goes off
    # when move 1 ends, the head waits 0.5 s, then S; the M3 (from off) and the M5 are as before.
    # The motion is the same (both drain at each command), so the print is 0.5 s longer.
    direct = simulate(DIR_FILE, make_profile(DIR_BODY))
    prof = make_profile(DIR_BODY + '[coil]\ndirection_change = "off_first"\ndirection_change_dwell_s = 0.5\n')
    r = simulate(DIR_FILE, prof)
    assert r.switches.pol.tolist() == [1, 0, 2, 0]
    t1 = r.moves["t1_s"]
    assert r.switches.t_s.tolist()[:3] == pytest.approx([t1[0], t1[1], t1[1] + 0.5])
    assert r.moves["t0_s"][2] == pytest.approx(t1[1] + 0.5)
    assert r.total_time_s == pytest.approx(direct.total_time_s + 0.5, rel=1e-12)
    assert r.summary["toggles"] == direct.summary["toggles"] + 1 == 4
    assert r.summary["stops_time_added_s"] == pytest.approx(direct.summary["stops_time_added_s"] + 0.5)
    assert r.summary["coil_commands"] == direct.summary["coil_commands"] == 3


def test_direction_change_must_be_known(make_profile):
    from gcodemag.errors import ProfileError
    with pytest.raises(ProfileError, match="direction_change"):
        make_profile('[coil]\ndirection_change = "sometimes"\n')


# ------------------------------------------------------------ RepRapFirmware's queue of 16 codes
def _fan_pairs_file(n_moves, drain_before=None):
    from .conftest import line_moves
    lines = ["G21\n", "G90\n", "M82\n", "G92 E0\n"]
    for i, m in enumerate(line_moves(n_moves)):
        if i == drain_before:
            lines.append("M400\n")
        if i >= 1:
            lines += ["M106 S255\n", "M107\n"]   # both queued by RRF (GCodeQueue::ShouldQueueCode)
        lines.append(m)
    return lines


def test_reprapfirmware_code_queue_full(make_profile):
    # Two queued codes before each of moves 1..19: 38 codes. With the motion queue 16 moves deep, code
    # j >= 16 is read while the code 16 before it (8 moves earlier, 8 < 16) has not run: all 22 of
    # them wait, each with 8 moves still queued.
    prof = make_profile(JD_PLANNER, extends="reprapfirmware")
    q = simulate(_fan_pairs_file(20), prof).summary["code_queue"]
    assert (q["places"], q["depth_moves"]) == (16, 16)
    assert (q["codes"], q["waits"], q["fewest_moves_left"]) == (38, 22, 8)


def test_reprapfirmware_code_queue_empties_at_a_drain(make_profile):
    # An M400 before move 10: the two codes right after it run at once (nothing is moving) and the
    # queue is empty; codes before moves 1..9 (18) wait from the 17th on (2), those from move 11 on
    # (18) from their 17th on (2).
    prof = make_profile(JD_PLANNER, extends="reprapfirmware")
    q = simulate(_fan_pairs_file(20, drain_before=10), prof).summary["code_queue"]
    assert (q["codes"], q["waits"]) == (36, 4)


def test_marlin_has_no_code_queue(make_profile):
    assert "code_queue" not in simulate(_fan_pairs_file(20), make_profile(JD_PLANNER)).summary


def test_distances_at_is_the_planners_distance_at_over_arrays():
    import numpy as np
    from gcodemag.sim.trapezoid import distance_at
    from gcodemag.sim.undefined import distances_at
    rng = np.random.default_rng(13)
    n = 2000
    L = rng.uniform(0.01, 20, n)
    a = rng.uniform(100, 5000, n)
    v_nom = rng.uniform(1, 200, n)
    v_in = v_nom * rng.uniform(0, 1, n)
    v_out = v_nom * rng.uniform(0, 1, n)
    tau = rng.uniform(-0.01, 0.5, n)
    got = distances_at(tau, L, a, v_in, v_out, v_nom)
    want = [distance_at(*x) for x in zip(tau, L, a, v_in, v_out, v_nom)]
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)
