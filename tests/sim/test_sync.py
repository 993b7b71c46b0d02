"""Each sync model on small files whose answer is known by hand."""

import pytest

from gcodemag.polemap import parse_pole_map
from gcodemag.sim import simulate

from .conftest import JD_PLANNER, line_moves

HEAD = ["G21\n", "G90\n", "M83\n", "G92 X0 Y100 E0\n"]
IMMEDIATE = """
[coil]
sync = "immediate"
n = ["M42 P5 S255", "M42 P4 S{duty}"]
s = ["M42 P5 S0", "M42 P4 S{duty}"]
off = ["M42 P4 S0"]
"""


def _file(moves, coil_at):
    """Moves with coil commands inserted before the given move indices: {index: [lines]}."""
    out = list(HEAD)
    for i, m in enumerate(moves):
        out.extend(coil_at.get(i, []))
        out.append(m)
    out.extend(coil_at.get(len(moves), []))
    return out


def test_immediate_switches_fifteen_moves_early(make_profile):
    prof = make_profile(IMMEDIATE + JD_PLANNER)
    moves = line_moves(40)
    lines = _file(moves, {0: ["M42 P5 S255\n", "M42 P4 S255\n"], 30: ["M42 P5 S0\n", "M42 P4 S255\n"]})
    r = simulate(lines, prof)
    real = r.moves["realised"].tolist()
    # S was written before move 30. Marlin's 16-block ring holds at most 15 moves (one slot is
    # kept empty: planner.h moves_free()), moves 15..29, so the S lands at the end of move 14.
    assert real[:15] == [1] * 15
    assert real[15:] == [2] * 25
    assert r.switches.t_s[-1] == r.moves["t1_s"][14]


def test_immediate_after_a_drain_is_exact(make_profile):
    prof = make_profile(IMMEDIATE + JD_PLANNER)
    lines = _file(line_moves(40), {0: ["M42 P5 S255\n", "M42 P4 S255\n"],
                                   30: ["M400\n", "M42 P5 S0\n", "M42 P4 S255\n"]})
    real = simulate(lines, prof).moves["realised"].tolist()
    assert real[:30] == [1] * 30 and real[30:] == [2] * 10


def test_stop_is_exact_and_reports_the_time_the_stops_add(make_profile):
    # Classic jerk 8 mm/s: at a stop the head slows from 100 mm/s to a standstill (Marlin's
    # MINIMUM_PLANNER_SPEED, 0.05 mm/s) and starts again at the 8 mm/s safe speed; each ramp costs
    # its time minus the time the same distance takes at 100 mm/s.
    body = JD_PLANNER.replace("junction_deviation_mm = 0.05", "jerk_mm_s = { x = 8, y = 8, z = 0.4, e = 5 }")
    prof = make_profile(body)
    lines = _file(line_moves(20), {0: ["M3 S255\n"], 10: ["M4 S255\n"], 20: ["M5\n"]})
    r = simulate(lines, prof)
    assert r.moves["realised"].tolist() == [1] * 10 + [2] * 10
    assert r.summary["stops"] == 3

    def ramp(v0):
        return (100 - v0) / 1000 - (100 ** 2 - v0 ** 2) / 2000 / 100

    # The first (at rest) and last (at the end) stops cost nothing; the middle one does.
    assert r.summary["stops_time_added_s"] == pytest.approx(ramp(0.05) + ramp(8.0), rel=1e-6)


def test_inline_exact_without_stops(make_profile):
    prof = make_profile(JD_PLANNER, extends="reprapfirmware")
    lines = _file(line_moves(20), {0: ["M42 P0 S1\n", "M42 P1 S1\n"], 10: ["M42 P0 S0\n", "M42 P1 S1\n"]})
    r = simulate(lines, prof)
    assert r.moves["realised"].tolist() == [1] * 10 + [2] * 10
    assert r.summary["stops"] == 0 and r.summary["stops_time_added_s"] == 0


KLIPPER_N = ["SET_PIN PIN=coil_dir VALUE=1\n", "SET_PIN PIN=coil_enable VALUE=1\n"]
KLIPPER_S = ["SET_PIN PIN=coil_dir VALUE=0\n", "SET_PIN PIN=coil_enable VALUE=1\n"]


def test_klipper_gate_delays_a_close_toggle(make_profile):
    # Moves of 1 mm at 100 mm/s (10 ms each, after the ramp): N at move 20, S requested at move 21
    # (~10 ms later) is held to 0.1 s after the N, i.e. about ten moves late.
    prof = make_profile("", extends="klipper")
    moves = line_moves(60, dx=1.0)
    lines = _file(moves, {20: KLIPPER_N, 21: KLIPPER_S})
    r = simulate(lines, prof)
    s = r.summary
    assert s["too_close_count"] == 1 and s["delayed_switches"] == 1 and s["dropped_switches"] == 0
    t_n = r.switches.t_s[0]
    assert r.switches.t_s[1] == pytest.approx(t_n + 0.1)
    real = r.moves["realised"]
    first_s = int((real == 2).argmax())
    assert first_s > 25  # landed well after move 21
    # The change lands inside a move: that move is S over most of its length, or the one before is.
    assert r.moves["t0_s"][first_s - 1] < t_n + 0.1 <= r.moves["t1_s"][first_s] + 1e-9


def test_klipper_gate_drops_a_replaced_request(make_profile):
    # N, S, N within 0.1 s: the pending S is replaced by the last N, so the S domain vanishes.
    prof = make_profile("", extends="klipper")
    pmap = parse_pole_map('version = 1\nframe = "bed"\ndefault = "N"\n[[region]]\nname = "s"\n'
                          'box = { min = [21, 0, 0], max = [22, 200, 10] }\npolarity = "S"\n')
    moves = line_moves(60, dx=1.0)
    lines = _file(moves, {20: KLIPPER_N, 21: KLIPPER_S, 22: KLIPPER_N})
    r = simulate(lines, prof, pmap)
    s = r.summary
    assert s["dropped_switches"] == 1
    real = r.moves["realised"]
    assert (real[20:] == 1).all()          # never S
    assert r.moves["target"][21] == 2 and r.moves["mismatch_mm"][21] == pytest.approx(1.0)
    assert s["boundaries"]["missing"] >= 1


@pytest.mark.parametrize("blocks", [4, 8])
def test_immediate_lands_planner_blocks_moves_early(make_profile, blocks):
    prof = make_profile(IMMEDIATE + JD_PLANNER + f"planner_blocks = {blocks}\n")
    lines = _file(line_moves(30), {0: ["M42 P5 S255\n", "M42 P4 S255\n"], 20: ["M42 P5 S0\n", "M42 P4 S255\n"]})
    real = simulate(lines, prof).moves["realised"].tolist()
    # moves 20 - (blocks - 1) .. 19 are queued when the S is parsed
    assert real.index(2) == 20 - (blocks - 1)


def test_m400_m42_stops_and_the_files_own_m400(make_profile):
    # marlin-m42: M400 + M42 is a coil stop; an M400 with no coil command after it is the file's own
    # drain and stays in the plan without coil stops, so only the coil's stop is counted as added.
    body = JD_PLANNER.replace("junction_deviation_mm = 0.05", "jerk_mm_s = { x = 8, y = 8, z = 0.4, e = 5 }")
    prof = make_profile(body, extends="marlin-m42")
    n_cmd = ["M400\n", "M42 P5 S255\n", "M42 P4 S255\n"]
    s_cmd = ["M400\n", "M42 P5 S0\n", "M42 P4 S255\n"]
    lines = _file(line_moves(30), {0: n_cmd, 10: s_cmd, 20: ["M400\n"]})
    r = simulate(lines, prof)
    assert r.moves["realised"].tolist() == [1] * 10 + [2] * 20
    assert r.summary["stops"] == 2

    def ramp(v0):
        return (100 - v0) / 1000 - (100 ** 2 - v0 ** 2) / 2000 / 100

    assert r.summary["stops_time_added_s"] == pytest.approx(ramp(0.05) + ramp(8.0), rel=1e-6)
