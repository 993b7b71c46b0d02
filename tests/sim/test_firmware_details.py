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
