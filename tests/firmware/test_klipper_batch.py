"""check against Klipper's own host: files processed for the ``klipper`` profile, run through klippy
in batch mode on a printer.cfg whose limits are the profile's. Every coil pin change Klipper makes is
a switch check predicts, one for one, within 0.05 mm of where check says (the head's position read
from Klipper's step stream), and the print takes check's time within 0.5 %."""

from __future__ import annotations

import pathlib
import subprocess
import sys

import numpy as np
import pytest

from gcodemag.polemap import resolve_map
from gcodemag.profiles import load_profile
from gcodemag.sim import simulate
from gcodemag.sim.trapezoid import distance_at
from tests.firmware import klipper_batch as kb

ROOT = pathlib.Path(__file__).resolve().parents[2]
SAMPLES = ROOT / "samples"
WHY_NOT = kb.why_not()
pytestmark = pytest.mark.skipif(WHY_NOT is not None, reason=f"Klipper batch mode: {WHY_NOT}")


@pytest.fixture(scope="session")
def klipper_tree(tmp_path_factory):
    return kb.build(tmp_path_factory.mktemp("klipper-build"))


def _cfg(profile) -> str:
    p = profile["planner"]
    f, a = p["max_feedrate_mm_s"], p["max_accel_mm_s2"]
    return kb.printer_cfg(max_velocity=min(f["x"], f["y"]), max_accel=p["print_accel_mm_s2"],
                          max_z_velocity=f["z"], max_z_accel=a["z"], e_velocity=f["e"],
                          e_accel=a["e"], scv=p["square_corner_velocity_mm_s"],
                          mcr=p["minimum_cruise_ratio_r"], retract_mm=p["retract_length_mm"],
                          retract_mm_s=p["retract_speed_mm_s"])


def _states(changes):
    """Klipper's pin changes as coil states (0 off, 1 N, 2 S), one per clock, repeats dropped."""
    pins = {"coil_dir": 0, "coil_enable": 0}
    out = []
    for i, (pin, t, v) in enumerate(changes):
        pins[pin] = v
        if i + 1 < len(changes) and changes[i + 1][1] == t:
            continue              # both pins at one clock: one state change
        st = 0 if not pins["coil_enable"] else (1 if pins["coil_dir"] else 2)
        if not out or out[-1][1] != st:
            out.append((t, st))
    return out


def _predicted(res):
    """check's switches (state changes) with the head's XY position at each."""
    mv = res.moves
    sw = res.switches
    out, prev = [], 0
    for t, p in zip(sw.t_s.tolist(), sw.pol.tolist()):
        if p == prev:
            continue
        prev = p
        k = min(int(np.searchsorted(mv["t1_s"], t - 1e-9)), len(mv) - 1)
        r = mv[k]
        L = float(r["length_mm"])
        s = distance_at(t - float(r["t0_s"]), L, float(r["accel_mm_s2"]), float(r["v_in_mm_s"]),
                        float(r["v_out_mm_s"]), float(r["v_nom_mm_s"])) if L > 0 else 0.0
        f = s / L if L > 0 else 1.0
        out.append((t, p, float(r["x0"] + (r["x1"] - r["x0"]) * f), float(r["y0"] + (r["y1"] - r["y0"]) * f)))
    return out


def _motion_span_s(res) -> float:
    mv = res.moves
    moving = mv["length_mm"] > 0
    return float(mv["t1_s"][moving][-1] - mv["t0_s"][moving][0])


def _compare(tree, tmp_path, gcode: str, map_path: pathlib.Path):
    profile = load_profile("klipper")
    pmap = resolve_map(map_path)
    out = tmp_path / "in.mag.gcode"
    subprocess.run([sys.executable, "-c", "from gcodemag._entry import main; main()", "process", str(gcode), "--pole-map", str(map_path),
                    "--profile", "klipper", "-o", str(out)], check=True, capture_output=True)
    text = out.read_text()
    res = simulate(text.splitlines(keepends=True), profile, pmap)
    run = kb.run(tree, tmp_path / "klipper", text, _cfg(profile))
    got, want = _states(run.pin_changes), _predicted(res)
    assert [s for _, s in got] == [p for _, p, _, _ in want]
    for (t, _), (_, _, x, y) in zip(got, want):
        kx, ky = run.position_at(t)
        assert abs(kx - x) <= 0.05 and abs(ky - y) <= 0.05, (t, (kx, ky), (x, y))
    span = _motion_span_s(res)
    k_span = run.last_step_s - run.first_step_s
    assert abs(span - k_span) <= 0.005 * k_span, (span, k_span)
    return res, run


def test_straight_moves_with_retraction_and_the_gate(klipper_tree, tmp_path):
    res, _ = _compare(klipper_tree, tmp_path, SAMPLES / "prusaslicer_bar.gcode", SAMPLES / "bar-snns.toml")
    assert res.summary["delayed_switches"] > 0      # short domains met the 0.1 s output_pin gate


def _racetrack_with_arcs(layers: int = 4) -> str:
    """Loops around the bar's footprint (x 90..110, y 97.5..102.5): straight sides, G3 ends."""
    out = ["G21", "G90", "M83", "G28", "G1 Z0.2 F600", "G1 X92 Y98 F6000"]
    for k in range(layers):
        z = 0.2 * (k + 1)
        out += [f"G1 Z{z:.1f} F600", "G1 E0.8 F2100",
                "G1 X108 Y98 E0.6 F1800", "G3 X108 Y102 I0 J2 E0.25",
                "G1 X92 Y102 E0.6", "G3 X92 Y98 I0 J-2 E0.25",
                "G1 X108 Y98.5 E0.6", "G2 X108 Y101.5 I0 J1.5 E0.2",
                "G1 E-0.8 F2100", "G1 X92 Y98 F6000"]
    return "\n".join(out) + "\n"


def test_arcs_through_gcode_arcs(klipper_tree, tmp_path):
    src = tmp_path / "arcs.gcode"
    src.write_text(_racetrack_with_arcs())
    res, _ = _compare(klipper_tree, tmp_path, src, SAMPLES / "bar-snns.toml")
    assert res.summary["toggles"] > 4


def test_vase(klipper_tree, tmp_path):
    _compare(klipper_tree, tmp_path, SAMPLES / "prusaslicer_capsule_vase.gcode",
             SAMPLES / "capsule-nssn-snns.toml")


FINE_STRIPES = """version = 1
frame = "part"
default = "off"
extent = { min = [0, 0, 0], max = [20, 5, 2] }
[[region]]
name = "bar"
box = { min = [0, 0, 0], max = [20, 5, 2] }
stripes = { axis = "x", from = 0.0, to = 20.0, pattern = "NSNSNSNSNS" }
"""


@pytest.mark.xfail(strict=True, reason="2 mm domains: check drops 104 superseded requests, Klipper fewer (693 "
                   "changes, not 679). GCodeRequestQueue (output_pin.py) drops a waiting request only if "
                   "the newer one is already queued when the older falls due, which depends on "
                   "motion_queuing's flush timing; not modelled yet")
def test_domains_shorter_than_the_gate_drop_as_in_klipper(klipper_tree, tmp_path):
    m = tmp_path / "fine.toml"
    m.write_text(FINE_STRIPES)
    res, _ = _compare(klipper_tree, tmp_path, SAMPLES / "cura_bar.gcode", m)
    assert res.summary["dropped_switches"] > 0
