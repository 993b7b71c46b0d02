"""The thermal integrator against closed forms, duty windows, and the coil fit on a synthetic curve."""

import math

import numpy as np
import pytest

from gcodemag.sim import simulate
from gcodemag.sim.fit import fit_coil, read_heating_csv
from gcodemag.sim.thermal import CoilParams, Segment, duty_stats, integrate, steady_state_c, step_response_c

P0 = CoilParams(current_a=3.0, r20_ohm=0.5, alpha_per_k=0.0, r_th_fan_k_w=8.0, r_th_nofan_k_w=25.0,
                heat_capacity_j_k=12.0, ambient_c=25.0, fan_follows_file=False)


def test_first_order_response_without_tempco():
    # P = 4.5 W, R_th 8 K/W, C 12 J/K: T = 25 + 36 (1 - exp(-t / 96 s)).
    segs = [Segment(0.0, 300.0, 1.0, True)]
    r = integrate(P0, segs, 1e9, sample_dt_s=5.0)
    closed = 25.0 + 4.5 * 8.0 * (1 - np.exp(-r.t_s / 96.0))
    assert np.allclose(r.temp_c, closed, atol=1e-9)
    assert r.peak_c == pytest.approx(closed[-1])


def test_cooling_and_time_above_limit():
    segs = [Segment(0.0, 200.0, 1.0, True), Segment(200.0, 600.0, 0.0, True)]
    limit = 50.0
    r = integrate(P0, segs, limit, sample_dt_s=1.0)
    t_up = -96.0 * math.log(1 - (limit - 25.0) / 36.0)      # crossing on the way up
    t_top = 25.0 + 36.0 * (1 - math.exp(-200 / 96.0))
    t_down = 96.0 * math.log((t_top - 25.0) / (limit - 25.0))  # and on the way down
    assert r.first_above_t_s == pytest.approx(t_up, rel=1e-9)
    assert r.above_s == pytest.approx(200.0 - t_up + t_down, rel=1e-9)


def test_tempco_matches_a_fine_numerical_integration():
    p = CoilParams(3.0, 0.5, 0.00393, 8.0, 25.0, 12.0, 25.0, False)
    exact = float(step_response_c(p, 0.7, 8.0, 25.0, 400.0))
    # RK4 of C dT/dt = d I^2 R20 (1 + alpha (T - 20)) - (T - Ta) / R_th
    f = lambda T: (0.7 * 9.0 * 0.5 * (1 + 0.00393 * (T - 20)) - (T - 25.0) / 8.0) / 12.0  # noqa: E731
    T, h = 25.0, 0.01
    for _ in range(40000):
        k1 = f(T); k2 = f(T + h / 2 * k1); k3 = f(T + h / 2 * k2); k4 = f(T + h * k3)  # noqa: E702
        T += h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    assert exact == pytest.approx(T, abs=1e-6)
    # Splitting a segment anywhere changes nothing.
    r = integrate(p, [Segment(0, 123.4, 0.7, True), Segment(123.4, 400, 0.7, True)], 1e9)
    assert r.end_temp_c == pytest.approx(exact, abs=1e-9)
    # Steady state solves T = Ta + R_th P(T).
    ss = steady_state_c(p, 0.7, 8.0)
    assert ss == pytest.approx(25 + 8.0 * 0.7 * 9 * 0.5 * (1 + 0.00393 * (ss - 20)), abs=1e-9)


def test_duty_window():
    # On 0..30 s and 100..190 s of 200 s: overall 0.6, worst 60 s window fully on.
    overall, worst, start = duty_stats(np.array([0.0, 30.0, 100.0, 190.0]), np.array([1.0, 0, 1.0, 0]),
                                       200.0, 60.0)
    assert overall == pytest.approx(120 / 200)
    assert worst == pytest.approx(1.0)
    assert 100.0 <= start <= 130.0
    _, worst, _ = duty_stats(np.array([0.0, 30.0]), np.array([1.0, 0.0]), 200.0, 60.0)
    assert worst == pytest.approx(0.5)


def test_simulated_dwell_with_coil_on_matches_the_closed_form(make_profile):
    prof = make_profile("[thermal]\nalpha_per_k = 0.0\nfan = \"always\"\n")
    r = simulate(["M3 S255\n", "G4 S300\n", "M5\n", "G4 S100\n"], prof)
    T300 = 25 + 36 * (1 - math.exp(-300 / 96))
    assert r.summary["coil_peak_c"] == pytest.approx(T300, rel=1e-9)
    assert r.summary["coil_end_c"] == pytest.approx(25 + (T300 - 25) * math.exp(-100 / 96), rel=1e-9)
    assert r.summary["duty_r"] == pytest.approx(0.75)


def test_fan_from_the_file(make_profile):
    # thermal.fan = "file": with the fan off (M107) R_th is 25 K/W.
    prof = make_profile("[thermal]\nalpha_per_k = 0.0\nfan = \"file\"\n")
    r = simulate(["M107\n", "M3 S255\n", "G4 S50\n", "M5\n"], prof)
    assert r.summary["coil_peak_c"] == pytest.approx(25 + 4.5 * 25 * (1 - math.exp(-50 / 300)), rel=1e-9)
    r = simulate(["M106 S255\n", "M3 S255\n", "G4 S50\n", "M5\n"], prof)
    assert r.summary["coil_peak_c"] == pytest.approx(25 + 36 * (1 - math.exp(-50 / 96)), rel=1e-9)


def _synthetic_csv(path, rng, *, with_voltage=True):
    p = CoilParams(3.0, 0.48, 0.00393, 6.5, 25.0, 15.0, 23.0, False)
    t = np.arange(0.0, 1800.0, 2.0)
    on = t < 900
    temp = np.where(on, step_response_c(p, 1.0, 6.5, 23.0, t), 0.0)
    t_top = float(step_response_c(p, 1.0, 6.5, 23.0, 900.0))
    temp = np.where(on, temp, step_response_c(p, 0.0, 6.5, t_top, t - 900.0))
    current = np.where(on, 3.0, 0.0)
    volt = current * 0.48 * (1 + 0.00393 * (temp - 20.0))
    temp_n = temp + rng.normal(0.0, 0.15, len(t))
    volt_n = volt * (1 + rng.normal(0.0, 0.003, len(t)))
    with open(path, "w") as f:
        f.write("time_s,temp_c,current_a" + (",voltage_v" if with_voltage else "") + "\n")
        for row in zip(t, temp_n, current, volt_n):
            vals = row if with_voltage else row[:3]
            f.write(",".join(f"{v:.5f}" for v in vals) + "\n")


def test_coil_fit_recovers_known_parameters(tmp_path, make_profile):
    rng = np.random.default_rng(1234)
    csv = tmp_path / "heating.csv"
    _synthetic_csv(csv, rng)
    fit = fit_coil(read_heating_csv(str(csv)), make_profile(""))
    assert fit.r_th_k_w == pytest.approx(6.5, rel=0.03)
    assert fit.heat_capacity_j_k == pytest.approx(15.0, rel=0.05)
    assert fit.ambient_c == pytest.approx(23.0, abs=0.5)
    assert fit.r20_ohm == pytest.approx(0.48, rel=0.01)
    text = fit.profile_lines()
    assert "r_th_fan_k_w = 6." in text and "heat_capacity_j_k = " in text and "resistance_20c_ohm" in text


def test_coil_fit_with_current_only_uses_the_profile_resistance(tmp_path, make_profile):
    rng = np.random.default_rng(99)
    csv = tmp_path / "heating.csv"
    _synthetic_csv(csv, rng, with_voltage=False)
    fit = fit_coil(read_heating_csv(str(csv)), make_profile("[coil]\nresistance_20c_ohm = 0.48\n"))
    assert fit.r20_ohm is None
    assert fit.r_th_k_w == pytest.approx(6.5, rel=0.03)
