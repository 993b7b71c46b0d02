"""The planner against hand-computed trapezoids, triangles, junctions and the limit commands."""

import math

import numpy as np
import pytest

from gcodemag.sim import simulate
from gcodemag.sim.trapezoid import distance_at, trapezoid_times

from .conftest import JD_PLANNER

STOP = 0.05  # Marlin's MINIMUM_PLANNER_SPEED: what the last block before a drain slows to


def hand(L, a, v0, v1, vn):
    """Trapezoid (or triangle) time by the textbook formulas."""
    s_up, s_down = (vn ** 2 - v0 ** 2) / (2 * a), (vn ** 2 - v1 ** 2) / (2 * a)
    if s_up + s_down <= L:
        return (vn - v0) / a + (vn - v1) / a + (L - s_up - s_down) / vn
    vp = math.sqrt((2 * a * L + v0 ** 2 + v1 ** 2) / 2)
    return (vp - v0) / a + (vp - v1) / a


def _run(lines, profile):
    return simulate(["G21\n", "G90\n", "M83\n", "G92 X0 Y100 E0\n", *lines], profile)


def test_trapezoid_from_rest_to_rest(make_profile):
    # 100 mm at 100 mm/s, a = 1000: 0.1 s up (5 mm), 90 mm cruise (0.9 s), 0.1 s down.
    r = _run(["G1 X100 F6000\n"], make_profile(JD_PLANNER))
    m = r.moves[0]
    assert m["t1_s"] - m["t0_s"] == pytest.approx(hand(100, 1000, 0, STOP, 100), rel=1e-9)
    assert m["v_in_mm_s"] == 0 and m["v_out_mm_s"] == pytest.approx(STOP)
    assert r.total_time_s == pytest.approx(1.1, rel=1e-4)


def test_triangle_when_too_short_to_cruise(make_profile):
    # 4 mm at a = 1000 from rest to rest: peak sqrt(a L) = 63.2 mm/s, t = 2 sqrt(L / a).
    r = _run(["G1 X4 F6000\n"], make_profile(JD_PLANNER))
    assert r.total_time_s == pytest.approx(hand(4, 1000, 0, STOP, 100), rel=1e-9)
    assert r.total_time_s == pytest.approx(2 * math.sqrt(4 / 1000), rel=1e-3)


def test_classic_jerk_starts_at_the_safe_speed(make_profile):
    # Jerk 8 mm/s on X: the move starts at 8 mm/s (and slows to a stop at the end of the file).
    body = JD_PLANNER.replace("junction_deviation_mm = 0.05", "jerk_mm_s = { x = 8, y = 8, z = 0.4, e = 5 }")
    r = _run(["G1 X100 F6000\n"], make_profile(body))
    assert r.moves["v_in_mm_s"][0] == pytest.approx(8.0)
    assert r.total_time_s == pytest.approx(hand(100, 1000, 8, STOP, 100), rel=1e-9)


def test_collinear_moves_do_not_slow_down(make_profile):
    r = _run(["G1 X50 F6000\n", "G1 X100\n"], make_profile(JD_PLANNER))
    assert r.total_time_s == pytest.approx(hand(100, 1000, 0, STOP, 100), rel=1e-9)
    assert r.moves["v_out_mm_s"][0] == pytest.approx(100.0)


def test_right_angle_junction_deviation(make_profile):
    # v^2 = a * jd * sin(theta/2) / (1 - sin(theta/2)), theta = 90 degrees between the directions.
    r = _run(["G1 X100 F6000\n", "G1 Y200\n"], make_profile(JD_PLANNER))
    s = math.sqrt(0.5)
    v = math.sqrt(1000 * 0.05 * s / (1 - s))
    assert r.moves["v_out_mm_s"][0] == pytest.approx(v, rel=1e-6)
    assert r.moves["v_in_mm_s"][1] == pytest.approx(v, rel=1e-6)
    assert r.total_time_s == pytest.approx(hand(100, 1000, 0, v, 100) + hand(100, 1000, v, STOP, 100),
                                           rel=1e-6)


def test_file_limits_override_the_profile(make_profile):
    # M204 P500 halves the acceleration: 100 mm at 100 mm/s now takes 0.2 + 0.8 + 0.2 = 1.2 s.
    r = _run(["M204 P500 T500\n", "G1 X100 E1 F6000\n"], make_profile(JD_PLANNER))
    assert r.total_time_s == pytest.approx(hand(100, 500, 0, STOP, 100), rel=1e-9)
    # M203 caps the X feedrate at 50 mm/s: 0.05 s up (1.25 mm) twice, 97.5 mm at 50.
    r = _run(["M203 X50\n", "G1 X100 F6000\n"], make_profile(JD_PLANNER))
    assert r.total_time_s == pytest.approx(hand(100, 1000, 0, STOP, 50), rel=1e-9)
    # M201 X250 limits the acceleration along X.
    r = _run(["M201 X250\n", "G1 X100 F6000\n"], make_profile(JD_PLANNER))
    assert r.total_time_s == pytest.approx(hand(100, 250, 0, STOP, 100), rel=1e-9)


def test_dwell_adds_its_time(make_profile):
    r = _run(["G1 X100 F6000\n", "G4 P1500\n", "G4 S2\n"], make_profile(JD_PLANNER))
    assert r.total_time_s == pytest.approx(hand(100, 1000, 0, STOP, 100) + 3.5, rel=1e-9)


def test_look_ahead_bounded_by_the_planner_buffer(make_profile):
    # 40 moves of 0.5 mm: with a 4-block buffer block i must be able to stop within 4 blocks
    # (2 mm), so the speed never exceeds sqrt(2 a 2 mm + STOP^2) = 63.2 mm/s.
    body = JD_PLANNER + "planner_blocks = 4\n"
    lines = [f"G1 X{0.5 * (i + 1):.2f} F6000\n" for i in range(40)]
    r = _run(lines, make_profile(body))
    assert r.moves["v_in_mm_s"].max() <= math.sqrt(2 * 1000 * 2.0 + STOP ** 2) + 1e-6
    big = _run(lines, make_profile(JD_PLANNER + "planner_blocks = 64\n"))
    assert big.total_time_s < r.total_time_s


def test_distance_at_inverts_the_trapezoid():
    L, a, v0, v1, vn = 30.0, 800.0, 5.0, 12.0, 60.0
    t = float(trapezoid_times([L], [a], [v0], [v1], [vn])[0])
    ts = np.linspace(0, t, 50)
    s = [distance_at(x, L, a, v0, v1, vn) for x in ts]
    assert s[0] == 0 and s[-1] == pytest.approx(L, abs=1e-9)
    assert all(b >= a_ - 1e-12 for a_, b in zip(s, s[1:]))


def test_reprapfirmware_and_klipper_limit_commands(make_profile):
    # RepRapFirmware: M203 in mm/min (X 3000 = 50 mm/s), M566 jerk in mm/min.
    rrf = make_profile(JD_PLANNER.replace("junction_deviation_mm = 0.05",
                                          "jerk_mm_s = { x = 8, y = 8, z = 0.4, e = 5 }"),
                       extends="reprapfirmware")
    r = _run(["M203 X3000\n", "M566 X600 Y600\n", "G1 X100 F6000\n"], rrf)
    # 50 mm/s cap, jerk 10 mm/s: starts at 10 mm/s, cruises at 50, stops at the end.
    assert r.moves["v_in_mm_s"][0] == pytest.approx(10.0)
    assert r.total_time_s == pytest.approx(hand(100, 1000, 10, STOP, 50), rel=1e-9)
    # Klipper: SET_VELOCITY_LIMIT ACCEL=500 halves the acceleration; its look-ahead plans to a full
    # stop (toolhead.py LookAheadQueue.flush), and at minimum_cruise_ratio 0.5 the peak at a = 250,
    # sqrt(250 * 100) = 158 mm/s, is above the feed: no effect here.
    kl = make_profile(JD_PLANNER.replace("junction_deviation_mm = 0.05", ""), extends="klipper")
    r = _run(["SET_VELOCITY_LIMIT ACCEL=500\n", "G1 X100 F6000\n"], kl)
    assert r.total_time_s == pytest.approx(hand(100, 500, 0, 0, 100), rel=1e-9)


def test_min_segment_time_slows_the_blocks_queued_after_a_drain(make_profile):
    # Marlin SLOWDOWN: with q blocks queued (1 < q < blocks / 2) a block shorter than
    # MIN_SEGMENT_TIME gets t = t_seg + 2 (min - t_seg) / q. 1 mm at 100 mm/s: t_seg = 0.01 s.
    prof = make_profile(JD_PLANNER.replace("min_segment_time_s = 0", "min_segment_time_s = 0.02"))
    lines = ["M400\n"] + [f"G1 X{k + 1} F6000\n" for k in range(12)]
    r = _run(lines, prof)
    v = r.moves["v_nom_mm_s"]
    assert v[0] == v[1] == pytest.approx(100.0)            # q = 0, 1: not slowed
    for q in range(2, 8):
        assert v[q] == pytest.approx(1.0 / (0.01 + 2 * 0.01 / q), rel=1e-6)
    assert v[8] == pytest.approx(100.0)                     # q >= blocks / 2: buffer full enough
